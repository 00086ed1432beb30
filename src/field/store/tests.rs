use super::*;
use crate::field::block_grid::{BlockGrid, BLOCK_VOXELS, NO_SLOT};
use crate::field::chunked::ChunkPlan;
use crate::field::{Field, FieldLabels};
use crate::progress::testing::Recorder;
use crate::progress::NoProgress;
use crate::volume::{LabelMap, Mask};
use glam::{DMat4, DVec3};
use std::path::{Path, PathBuf};

/// Change a store's header (`attributes.tricast`) as a broken writer or a hostile file would.
fn edit_header(p: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let h = p.join("zarr.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&h).unwrap()).unwrap();
    edit(&mut json["attributes"]["tricast"]);
    std::fs::write(&h, serde_json::to_string(&json).unwrap()).unwrap();
}

/// A fresh directory for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tricast-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Two labels (3: a ball, 7: a box beside it) on an anisotropic, shifted grid.
fn labelled() -> (Mask, FieldLabels) {
    let dims = [23, 19, 17];
    let affine = DMat4::from_translation(DVec3::new(-4.0, 2.5, 10.0))
        * DMat4::from_scale(DVec3::new(0.8, 0.8, 1.5));
    let label = |i: usize, j: usize, k: usize| -> u16 {
        let d = DVec3::new(i as f64 - 8.0, j as f64 - 9.0, k as f64 - 8.0).length();
        if d < 5.5 {
            1
        } else if (14..20).contains(&i) && (5..14).contains(&j) && (3..13).contains(&k) {
            2
        } else {
            0
        }
    };
    let mut index = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                index.push(label(i, j, k));
            }
        }
    }
    let mut counts = vec![0; 3];
    for &i in &index {
        counts[i as usize] += 1;
    }
    let map = LabelMap {
        dims,
        index,
        values: vec![0, 3, 7],
        counts,
    };
    let mask = map.mask(affine);
    let labels = FieldLabels::new(map, vec![[0.5; 3], [1.0, 0.2, 0.1], [0.1, 0.3, 0.9]]).unwrap();
    (mask, labels)
}

fn same_field(a: &Field, b: &Field) {
    assert_eq!(a.dims, b.dims);
    assert_eq!(a.values, b.values);
    assert_eq!(a.affine, b.affine);
    assert_eq!(a.kind, b.kind);
    assert_eq!(a.boundary_shifts, b.boundary_shifts);
}

#[test]
fn a_store_gives_back_the_field_mask_and_labels() {
    let dir = scratch("roundtrip");
    let (mask, labels) = labelled();
    for kind in [
        FieldKind::default(),
        FieldKind::Smooth {
            margin: crate::field::smooth::DEFAULT_MARGIN,
        },
    ] {
        let field = Field::from_mask(&mask, kind);
        let path = dir.join(format!("{}.tricast", kind.name()));
        write(
            &path,
            &field,
            &mask,
            Some(&labels),
            "two labels",
            Overwrite::Never,
            &NoProgress,
        )
        .unwrap();
        assert!(is_store(&path));
        let back = open(&path, true, &NoProgress).unwrap();
        same_field(&back.field, &field);
        let m = back.mask.unwrap();
        assert_eq!(
            (m.dims, &m.inside, m.affine),
            (mask.dims, &mask.inside, mask.affine)
        );
        let l = back.labels.unwrap();
        assert_eq!(l.map.index, labels.map.index);
        assert_eq!(l.map.values, labels.map.values);
        assert_eq!(l.map.counts, labels.map.counts);
        assert_eq!(l.colours, labels.colours);
        assert_eq!(back.source, "two labels");
        let i = info(&path).unwrap();
        assert_eq!((i.kind, i.dims, i.labels), (kind, mask.dims, vec![3, 7]));
        // Without the mask when it is not asked for.
        assert!(open(&path, false, &NoProgress).unwrap().mask.is_none());
    }
    // Slots out of block order (live edits append blocks) stay exact.
    let field = Field::from_mask(&mask, FieldKind::default());
    let (slot, constant, entries) = field.values.parts();
    let n = entries.len() / BLOCK_VOXELS;
    assert!(n > 3);
    let flip = |s: u32| if s == NO_SLOT { s } else { n as u32 - 1 - s };
    let mut flipped = vec![0f32; entries.len()];
    for (s, e) in entries.chunks(BLOCK_VOXELS).enumerate() {
        flipped[(n - 1 - s) * BLOCK_VOXELS..][..BLOCK_VOXELS].copy_from_slice(e);
    }
    let values = BlockGrid::from_parts(
        field.dims,
        slot.iter().map(|&s| flip(s)).collect(),
        constant.to_vec(),
        flipped,
    )
    .unwrap();
    assert_eq!(values.to_dense(), field.values.to_dense());
    let field = Field { values, ..field };
    let path = dir.join("flipped.tricast");
    write(
        &path,
        &field,
        &mask,
        None,
        "",
        Overwrite::Never,
        &NoProgress,
    )
    .unwrap();
    let back = open(&path, false, &NoProgress).unwrap();
    same_field(&back.field, &field);
    assert!(back.labels.is_none());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_mask_opens_without_the_field() {
    let dir = scratch("mask-only");
    let (mask, labels) = labelled();
    let field = Field::from_mask(&mask, FieldKind::default());
    let path = dir.join("gray.tricast");
    write(
        &path,
        &field,
        &mask,
        Some(&labels),
        "two labels",
        Overwrite::Never,
        &NoProgress,
    )
    .unwrap();
    let whole = open(&path, true, &NoProgress).unwrap();
    let rec = Recorder::new(None);
    let back = open_mask(&path, &rec).unwrap();
    let (m, w) = (&back.mask, whole.mask.as_ref().unwrap());
    assert_eq!((m.dims, &m.inside, m.affine), (w.dims, &w.inside, w.affine));
    let (l, wl) = (
        back.labels.as_ref().unwrap(),
        whole.labels.as_ref().unwrap(),
    );
    assert_eq!(
        (&l.map.index, &l.map.values, &l.map.counts, &l.colours),
        (&wl.map.index, &wl.map.values, &wl.map.counts, &wl.colours)
    );
    assert_eq!(l.origin, wl.origin);
    assert_eq!(back.stored_kind, FieldKind::default());
    assert_eq!(back.source, "two labels");
    // Its one stage reads the mask's and the labels' chunks, and nothing else.
    let chunks = 2 * arrays::grid_chunks(mask.dims);
    assert_eq!(
        rec.stages(),
        vec![("reading the store's mask".to_string(), chunks, chunks)]
    );
    // Its field is never read: without its values and block tables the mask still opens.
    for gone in ["field/entries", "field/slot", "field/constant"] {
        std::fs::remove_dir_all(path.join(gone).join("c")).unwrap();
    }
    assert!(open(&path, true, &NoProgress).is_err());
    let again = open_mask(&path, &NoProgress).unwrap();
    assert_eq!(again.mask.inside, mask.inside);
    // A broken mask is still a one-line error.
    std::fs::write(path.join("mask/c/0/0/0"), b"not zstd").unwrap();
    let e = open_mask(&path, &NoProgress).unwrap_err().to_string();
    assert!(
        e.contains("/mask chunk [0, 0, 0]") && !e.contains('\n'),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_chunked_store_holds_the_whole_masks_field() {
    let dir = scratch("chunked");
    let (mask, _) = labelled();
    for kind in [FieldKind::default(), FieldKind::Binary] {
        let whole = Field::from_mask(&mask, kind);
        let path = dir.join(format!("{}.tricast", kind.name()));
        let plan = ChunkPlan::new(mask.dims, &mask.affine, kind, 8).unwrap();
        assert_eq!(plan.count(), 4 * 3 * 3);
        let mut w = StoreWriter::create(&path, Overwrite::Never, "chunks").unwrap();
        w.mask(&mask, &NoProgress).unwrap();
        w.finish_chunked(&mask, &plan, kind, &NoProgress).unwrap();
        let back = open(&path, true, &NoProgress).unwrap();
        assert_eq!(back.field.values.to_dense(), whole.values.to_dense());
        assert_eq!((back.field.affine, back.field.kind), (whole.affine, kind));
        assert_eq!(back.mask.unwrap().inside, mask.inside);
    }
    // An empty mask is refused, and leaves no store.
    let empty = Mask::from_fn([20, 20, 20], DMat4::IDENTITY, |_, _, _| false);
    let plan = ChunkPlan::new(empty.dims, &empty.affine, FieldKind::Binary, 16).unwrap();
    let path = dir.join("empty.tricast");
    let mut w = StoreWriter::create(&path, Overwrite::Never, "").unwrap();
    w.mask(&empty, &NoProgress).unwrap();
    let e = w
        .finish_chunked(&empty, &plan, FieldKind::Binary, &NoProgress)
        .unwrap_err();
    assert!(e.to_string().contains("empty mask"), "{e}");
    assert!(!path.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn nothing_is_replaced_without_being_asked_and_nothing_but_a_store_ever() {
    let dir = scratch("overwrite");
    let (mask, _) = labelled();
    let gray = Field::from_mask(&mask, FieldKind::default());
    let binary = Field::from_mask(&mask, FieldKind::Binary);
    let path = dir.join("out.tricast");
    let put = |f: &Field, o: Overwrite| write(&path, f, &mask, None, "", o, &NoProgress);
    put(&gray, Overwrite::Never).unwrap();
    let e = put(&binary, Overwrite::Never).unwrap_err();
    assert!(
        matches!(&e, StoreError::Exists(m) if m.contains("already exists")),
        "{e}"
    );
    assert_eq!(info(&path).unwrap().kind, gray.kind);
    put(&binary, Overwrite::Store).unwrap();
    assert_eq!(info(&path).unwrap().kind, FieldKind::Binary);
    // A directory of other things, or a file, is never replaced.
    let other = dir.join("photos");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("a.jpg"), b"x").unwrap();
    let file = dir.join("notes.txt");
    std::fs::write(&file, b"keep").unwrap();
    for p in [&other, &file] {
        let e = write(p, &gray, &mask, None, "", Overwrite::Store, &NoProgress).unwrap_err();
        assert!(e.to_string().contains("is not a tricast store"), "{e}");
    }
    assert_eq!(std::fs::read(other.join("a.jpg")).unwrap(), b"x");
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
    // No temporary directories are left behind.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_interrupted_write_leaves_nothing_that_looks_like_a_store() {
    let dir = scratch("cancel");
    let (mask, labels) = labelled();
    let field = Field::from_mask(&mask, FieldKind::default());
    let path = dir.join("out.tricast");
    let cancel = Recorder::new(Some(2));
    let e = write(
        &path,
        &field,
        &mask,
        Some(&labels),
        "",
        Overwrite::Never,
        &cancel,
    )
    .unwrap_err();
    assert_eq!(e, StoreError::Cancelled);
    assert!(!path.exists());
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    // A writer dropped before its field is written leaves nothing either; an incomplete
    // store found on disk is refused.
    let mut w = StoreWriter::create(&path, Overwrite::Never, "").unwrap();
    w.mask(&mask, &NoProgress).unwrap();
    drop(w);
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    write(
        &path,
        &field,
        &mask,
        None,
        "",
        Overwrite::Never,
        &NoProgress,
    )
    .unwrap();
    edit_header(&path, |t| t["complete"] = false.into());
    let Err(e) = open(&path, false, &NoProgress) else {
        panic!("an incomplete store opened");
    };
    assert!(e.to_string().contains("incomplete"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_broken_store_is_a_one_line_error() {
    let dir = scratch("broken");
    let (mask, labels) = labelled();
    let field = Field::from_mask(&mask, FieldKind::default());
    let fresh = |name: &str| {
        let p = dir.join(name);
        write(
            &p,
            &field,
            &mask,
            Some(&labels),
            "",
            Overwrite::Never,
            &NoProgress,
        )
        .unwrap();
        p
    };
    let expect = |p: &PathBuf, with_mask: bool, what: &str| {
        let Err(e) = open(p, with_mask, &NoProgress) else {
            panic!("{} opened", p.display());
        };
        let e = e.to_string();
        assert!(e.contains(what) && !e.contains('\n'), "{what}: {e}");
        // A share's blocks only: the same one-line error.
        if !with_mask {
            let Err(e) = open_share(p, 0, 2, &NoProgress) else {
                panic!("a share of {} opened", p.display());
            };
            let e = e.to_string();
            assert!(e.contains(what) && !e.contains('\n'), "share, {what}: {e}");
        }
    };

    let p = fresh("chunk.tricast");
    std::fs::remove_file(p.join("field/entries/c/0/0/0/0")).unwrap();
    expect(&p, false, "is missing");

    let p = fresh("garbage.tricast");
    std::fs::write(p.join("mask/c/0/0/0"), b"not zstd").unwrap();
    expect(&p, true, "/mask chunk [0, 0, 0]");

    let p = fresh("version.tricast");
    edit_header(&p, |t| t["version"] = 7.into());
    expect(&p, false, "version 7");

    let p = fresh("blocks.tricast");
    let n = field.values.stored_blocks();
    edit_header(&p, |t| t["stored_blocks"] = (n + 1).into());
    expect(&p, false, "shape");

    let p = fresh("palette.tricast");
    edit_header(&p, |t| t["labels"]["values"] = serde_json::json!([0, 3]));
    expect(&p, false, "palette");

    let p = fresh("huge.tricast");
    edit_header(&p, |t| {
        t["dims"] = serde_json::json!([4000000, 4000000, 4000000])
    });
    expect(&p, false, "voxels");

    expect(&dir.join("absent"), false, "no such store");
    assert!(matches!(
        open(&dir.join("absent"), false, &NoProgress),
        Err(StoreError::Missing(_))
    ));
    expect(&dir, false, "not a tricast store");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_share_reads_the_labels_of_its_box_only() {
    // A rod of two alternating labels along x, longer than two chunks of the grid: each
    // share's labels are the whole map's within its box, read across chunk borders, and
    // unselected beyond it.
    let dims = [150, 9, 8];
    let mut index = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let inside = (2..7).contains(&j) && (2..6).contains(&k) && (3..147).contains(&i);
                index.push(if inside { 1 + ((i / 10) % 2) as u16 } else { 0 });
            }
        }
    }
    let mut counts = vec![0; 3];
    for &i in &index {
        counts[i as usize] += 1;
    }
    let map = LabelMap {
        dims,
        index,
        values: vec![0, 4, 9],
        counts,
    };
    let mask = map.mask(DMat4::IDENTITY);
    let labels = FieldLabels::new(map, vec![[0.5; 3], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).unwrap();
    let field = Field::from_mask(&mask, FieldKind::default());
    let path = scratch("share-labels").join("rod.tricast");
    write(
        &path,
        &field,
        &mask,
        Some(&labels),
        "a rod",
        Overwrite::Never,
        &NoProgress,
    )
    .unwrap();
    let whole = open(&path, false, &NoProgress).unwrap().labels.unwrap();
    let mut boxes = Vec::new();
    for k in 0..3 {
        let (stored, share) = open_share(&path, k, 3, &NoProgress).unwrap();
        let l = stored.labels.unwrap();
        let (lo, hi) = share.label_box(field.dims);
        assert!(l.map.index.len() * 2 < whole.map.index.len(), "share {k}");
        assert_eq!(l.map.values, whole.map.values);
        for z in 0..field.dims[2] {
            for y in 0..field.dims[1] {
                for x in 0..field.dims[0] {
                    let v = [x, y, z];
                    let inside = (0..3).all(|a| lo[a] <= v[a] && v[a] < hi[a]);
                    let v = v.map(|c| c as i64);
                    let want = if inside { whole.at(v) } else { 0 };
                    assert_eq!(l.at(v), want, "share {k}, voxel {v:?}");
                }
            }
        }
        boxes.push((lo, hi));
    }
    // The boxes reach past their shares' bricks and together cover the rod.
    assert_eq!(boxes[0].0[0], 0);
    assert_eq!(boxes[2].1[0], field.dims[0]);
    assert!(boxes[0].1[0] > boxes[1].0[0] && boxes[1].1[0] > boxes[2].0[0]);
    // A share's labels are not a store's to write.
    let (stored, _) = open_share(&path, 1, 3, &NoProgress).unwrap();
    let other = path.with_file_name("again.tricast");
    let e = write(
        &other,
        &field,
        &mask,
        stored.labels.as_ref(),
        "a rod",
        Overwrite::Never,
        &NoProgress,
    )
    .unwrap_err();
    assert!(e.to_string().contains("a share's"), "{e}");
    assert!(!other.exists());
}
