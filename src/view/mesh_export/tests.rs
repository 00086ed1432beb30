//! The mesh save's tests: files, names, per-label interfaces, simplification, the source chosen.
use super::*;
use crate::mesh::{label_meshes, Mesh, DEFAULT_REFINE};
use crate::progress::NoProgress;
use crate::volume::{LabelMap, Mask};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tricast-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Two boxes side by side along x, labels 3 and 7, touching.
fn two_labels() -> LabelMap {
    let dims = [16, 10, 10];
    let mut index = vec![0u16; dims.iter().product()];
    for k in 2..8 {
        for j in 2..8 {
            for i in 2..14 {
                index[i + dims[0] * (j + dims[1] * k)] = if i < 8 { 1 } else { 2 };
            }
        }
    }
    let mut counts = vec![0; 3];
    for &l in &index {
        counts[l as usize] += 1;
    }
    LabelMap {
        dims,
        index,
        values: vec![0, 3, 7],
        counts,
    }
}

fn ply_counts(path: &Path) -> (usize, usize) {
    let bytes = std::fs::read(path).unwrap();
    let text = String::from_utf8_lossy(&bytes[..300.min(bytes.len())]).into_owned();
    let count = |what: &str| -> usize {
        let line = text.lines().find(|l| l.starts_with(what)).unwrap();
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    (count("element vertex"), count("element face"))
}

#[test]
fn the_field_on_screen_is_saved_as_the_mesh_command_makes_it_under_a_new_name() {
    let dir = temp_dir("view-mesh");
    let map = two_labels();
    let field = Arc::new(Field::from_mask(
        &map.mask(DMat4::IDENTITY),
        FieldKind::Binary,
    ));
    let expected = Mesh::from_field_refined(&field, DEFAULT_REFINE);
    let req = MeshRequest {
        source: MeshSource::Field(field),
        format: MeshFormat::Ply,
        options: MeshOptions::default(),
        stem: dir.join("boxes-mesh"),
    };
    let first = save_mesh(&req, &NoProgress).unwrap();
    assert_eq!(first.files, vec![dir.join("boxes-mesh-1.ply")]);
    assert_eq!(first.triangles, expected.triangles.len());
    assert_eq!(
        ply_counts(&first.files[0]),
        (expected.positions.len(), expected.triangles.len())
    );
    // Saved again: a second file, the first untouched.
    let before = std::fs::read(&first.files[0]).unwrap();
    let second = save_mesh(&req, &NoProgress).unwrap();
    assert_eq!(second.files, vec![dir.join("boxes-mesh-2.ply")]);
    assert_eq!(std::fs::read(&first.files[0]).unwrap(), before);
    assert!(second.summary().contains("boxes-mesh-2.ply"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_mesh_per_label_shares_the_interface_and_takes_no_existing_name() {
    let dir = temp_dir("view-label-mesh");
    let map = two_labels();
    // A file of the first name's label 7 exists: the save moves on to N = 2.
    std::fs::write(dir.join("atlas-mesh-1_7.stl"), b"keep").unwrap();
    let req = MeshRequest {
        source: MeshSource::EachLabel {
            map: map.clone(),
            affine: DMat4::IDENTITY,
            kind: FieldKind::Binary,
        },
        format: MeshFormat::Stl,
        options: MeshOptions::default(),
        stem: dir.join("atlas-mesh"),
    };
    let saved = save_mesh(&req, &NoProgress).unwrap();
    assert_eq!(
        saved.files,
        vec![
            dir.join("atlas-mesh-2_3.stl"),
            dir.join("atlas-mesh-2_7.stl")
        ]
    );
    assert_eq!(
        std::fs::read(dir.join("atlas-mesh-1_7.stl")).unwrap(),
        b"keep"
    );
    let expected = label_meshes(&map, DMat4::IDENTITY, FieldKind::Binary, 1, &NoProgress).unwrap();
    for (file, m) in saved.files.iter().zip(&expected) {
        // Binary STL: 80-byte header, u32 count, 50 bytes per triangle.
        let bytes = std::fs::read(file).unwrap();
        let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
        assert_eq!(n, m.mesh.triangles.len());
        assert_eq!(bytes.len(), 84 + 50 * n);
    }
    // The union of the two labels: one closed surface, smaller than the two boxes' meshes.
    let union = MeshRequest {
        source: MeshSource::Union {
            map,
            affine: DMat4::IDENTITY,
            kind: FieldKind::Binary,
        },
        format: MeshFormat::Obj,
        options: MeshOptions::default(),
        stem: dir.join("atlas-mesh"),
    };
    let u = save_mesh(&union, &NoProgress).unwrap();
    assert_eq!(u.files, vec![dir.join("atlas-mesh-1.obj")]);
    assert!(u.triangles < saved.triangles);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_simplified_save_keeps_its_vertices_on_the_surface() {
    let dir = temp_dir("view-mesh-decimated");
    let ball = Mask::from_fn(
        [24; 3],
        DMat4::from_scale(glam::DVec3::splat(0.5)),
        |i, j, k| {
            let d = glam::DVec3::new(i as f64, j as f64, k as f64) - glam::DVec3::splat(11.7);
            d.length() <= 8.3
        },
    );
    let field = Arc::new(Field::from_mask(&ball, FieldKind::default()));
    let full = Mesh::from_field_refined(&field, DEFAULT_REFINE);
    let controls = MeshControls {
        decimate: true,
        triangles: full.triangles.len() / 4,
        ..MeshControls::default()
    };
    let req = MeshRequest {
        source: MeshSource::Field(field.clone()),
        format: MeshFormat::Ply,
        options: MeshOptions {
            decimate: controls.decimation(),
            ..MeshOptions::default()
        },
        stem: dir.join("ball-mesh"),
    };
    let saved = save_mesh(&req, &NoProgress).unwrap();
    assert!(saved.triangles <= controls.triangles, "{}", saved.triangles);
    let simplified = Simplified {
        before: full.triangles.len(),
        asked: controls.triangles,
    };
    assert_eq!(saved.simplified, Some(simplified));
    assert!(
        saved.summary().contains("simplified from"),
        "{}",
        saved.summary()
    );
    assert!(!saved.summary().contains("fewer"), "{}", saved.summary());
    // Stopped by the bound short of the count asked: the panel says why.
    let stopped = MeshSaved {
        triangles: 50,
        simplified: Some(Simplified {
            asked: 10,
            ..simplified
        }),
        ..saved.clone()
    };
    assert!(
        stopped.summary().contains("fewer would move the surface"),
        "{}",
        stopped.summary()
    );
    assert!(
        saved.triangles > controls.triangles / 2,
        "{}",
        saved.triangles
    );
    let (vertices, faces) = ply_counts(&saved.files[0]);
    assert_eq!(faces, saved.triangles);
    // The vertices kept are a subset of the full mesh's, so on its zero set.
    assert!(vertices < full.positions.len() / 3, "{vertices}");
    let on_surface: std::collections::HashSet<[u64; 3]> = full
        .positions
        .iter()
        .map(|p| p.to_array().map(f64::to_bits))
        .collect();
    let kept = req.source.meshes(&req.options, &NoProgress).unwrap();
    assert_eq!(kept[0].mesh.positions.len(), vertices);
    assert!(kept[0]
        .mesh
        .positions
        .iter()
        .all(|p| on_surface.contains(&p.to_array().map(f64::to_bits))));
    // Meshes per label are refused, not simplified one by one.
    let each = MeshSource::EachLabel {
        map: two_labels(),
        affine: DMat4::IDENTITY,
        kind: FieldKind::Binary,
    };
    let e = each
        .meshes(
            &MeshOptions {
                decimate: controls.decimation(),
                ..MeshOptions::refined(0)
            },
            &NoProgress,
        )
        .err()
        .unwrap();
    assert!(e.to_string().contains("not decimated"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn no_surface_is_a_one_line_error_and_writes_nothing() {
    let dir = temp_dir("view-mesh-empty");
    let mask = Mask {
        dims: [6, 6, 6],
        inside: vec![false; 216],
        affine: DMat4::IDENTITY,
    };
    let req = MeshRequest {
        source: MeshSource::Field(Arc::new(Field::from_mask(&mask, FieldKind::Binary))),
        format: MeshFormat::Ply,
        options: MeshOptions::default(),
        stem: dir.join("empty-mesh"),
    };
    let e = save_mesh(&req, &NoProgress).unwrap_err();
    assert!(e.contains("no surface"), "{e}");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_source_is_the_visible_surface() {
    let map = two_labels();
    let field = Arc::new(Field::from_mask(
        &map.mask(DMat4::IDENTITY),
        FieldKind::Binary,
    ));
    let labels = FieldLabels::new(map.clone(), vec![[1.0; 3]; 3]).unwrap();
    let mut styled = LabelOpacity::default();
    let shown = |styled: &LabelOpacity, each: bool| {
        OnScreen {
            field: Some((&field, FieldKind::Binary)),
            labels: Some(&labels),
            styled,
            affine: DMat4::IDENTITY,
        }
        .mesh_source(each, FieldKind::default())
        .unwrap()
    };
    // Every label opaque: the field on screen, or each label in a field of its kind.
    assert!(matches!(shown(&styled, false), MeshSource::Field(f) if Arc::ptr_eq(&f, &field)));
    match shown(&styled, true) {
        MeshSource::EachLabel { map: m, kind, .. } => {
            assert_eq!(m.index, map.index);
            assert_eq!(kind, FieldKind::Binary);
        }
        _ => panic!("a mesh per label"),
    }
    // Label 3 translucent, 7 hidden: the field on screen lacks 3, the save has it, not 7.
    styled.set(3, 0.5);
    styled.set(7, 0.0);
    for each in [false, true] {
        let (MeshSource::Union { map: m, .. } | MeshSource::EachLabel { map: m, .. }) =
            shown(&styled, each)
        else {
            panic!("the visible labels' map");
        };
        assert_eq!(m.counts[1], map.counts[1]);
        assert_eq!(m.counts[2], 0);
        assert_eq!(m.index.iter().filter(|&&l| l == 2).count(), 0);
    }
    // No field and no labels: nothing to save.
    let none = OnScreen {
        field: None,
        labels: None,
        styled: &styled,
        affine: DMat4::IDENTITY,
    };
    assert!(none.mesh_source(false, FieldKind::Binary).is_err());
}

#[test]
fn stems_come_from_the_input_name() {
    assert_eq!(
        stem_for(Some(Path::new("/data/brain.nii.gz"))),
        PathBuf::from("brain-mesh")
    );
    assert_eq!(stem_for(None), PathBuf::from("tricast-mesh"));
}
