use super::work::preview_kind;
use super::*;
use crate::render::Shading;
use crate::volume;
use std::path::Path;
use std::time::Duration;

fn wait_for(jobs: &Jobs, n: usize, seconds: u64) -> Vec<Event> {
    let mut out = Vec::new();
    let t = Instant::now();
    while out.len() < n && t.elapsed() < Duration::from_secs(seconds) {
        out.extend(jobs.poll());
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}

/// The shared sphere as raw data with its sidecar in a fresh folder, `edit` applied to its
/// bytes (x fastest).
fn write_sphere(dir: &Path, edit: impl Fn(usize, usize, usize) -> Option<u8>) -> PathBuf {
    let mut bytes = std::fs::read("tests/data/analytic_sphere_64.raw").expect("raw");
    for k in 0..64 {
        for j in 0..64 {
            for i in 0..64 {
                if let Some(v) = edit(i, j, k) {
                    bytes[i + 64 * (j + 64 * k)] = v;
                }
            }
        }
    }
    std::fs::create_dir_all(dir).expect("dir");
    std::fs::copy(
        "tests/data/analytic_sphere_64.json",
        dir.join("analytic_sphere_64.json"),
    )
    .expect("sidecar");
    std::fs::write(dir.join("analytic_sphere_64.raw"), bytes).expect("raw");
    dir.join("analytic_sphere_64.json")
}

#[test]
fn a_reload_brings_the_field_up_to_date() {
    let dir = std::env::temp_dir().join(format!("tricast-reload-{}", std::process::id()));
    let path = write_sphere(&dir, |_, _, _| None);
    let jobs = Jobs::new();
    let kind = FieldKind::default();
    jobs.open(path.clone(), MaskRule::NonZero, None, kind);
    let events = wait_for(&jobs, 2, 60);
    let (Event::Opened { mask, .. }, Event::Field { prepared, .. }) = (&events[0], &events[1])
    else {
        panic!("expected the mask and the field");
    };
    let shown = Some(Shown {
        mask: mask.clone(),
        field: prepared.field.clone(),
        labels: None,
    });
    let before = prepared.field.values.to_dense();
    // Unchanged on disk: nothing to show.
    let again = shown.as_ref().map(|s| Shown {
        mask: s.mask.clone(),
        field: s.field.clone(),
        labels: None,
    });
    jobs.reload(path.clone(), MaskRule::NonZero, None, kind, again);
    assert!(wait_for(&jobs, 1, 2).is_empty());
    // A bump on the sphere's +x side.
    write_sphere(&dir, |i, j, k| {
        ((50..56).contains(&i) && (28..36).contains(&j) && (28..36).contains(&k)).then_some(1)
    });
    jobs.reload(path.clone(), MaskRule::NonZero, None, kind, shown);
    let events = wait_for(&jobs, 2, 60);
    let (Event::Opened { mask, reloaded, .. }, Event::Field { prepared, last, .. }) =
        (&events[0], &events[1])
    else {
        panic!("expected the new mask and its field");
    };
    assert!(*reloaded && *last);
    // The gray field's update is exact (`field::edit`).
    let fresh = Field::from_mask(mask, kind);
    assert_eq!(prepared.field.values.to_dense(), fresh.values.to_dense());
    assert_ne!(fresh.values.to_dense(), before, "the change shows");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_reload_of_new_labels_brings_them_with_the_field() {
    let dir = std::env::temp_dir().join(format!("tricast-relabel-{}", std::process::id()));
    let path = write_sphere(&dir, |_, _, _| None);
    let jobs = Jobs::new();
    let kind = FieldKind::default();
    jobs.open(path.clone(), MaskRule::NonZero, Some(LabelSet::All), kind);
    let events = wait_for(&jobs, 2, 60);
    let (
        Event::Opened {
            mask,
            labels: Some(labels),
            ..
        },
        Event::Field { prepared, .. },
    ) = (&events[0], &events[1])
    else {
        panic!("expected the labelled mask and the field");
    };
    assert_eq!(labels.map.values, vec![0, 1]);
    let shown = Shown {
        mask: mask.clone(),
        field: prepared.field.clone(),
        labels: Some(labels.clone()),
    };
    let field_before = prepared.field.clone();
    // The sphere's +x half relabelled 2: the same mask, new labels.
    let raw = std::fs::read("tests/data/analytic_sphere_64.raw").expect("raw");
    write_sphere(&dir, |i, j, k| {
        (i >= 32 && raw[i + 64 * (j + 64 * k)] != 0).then_some(2)
    });
    jobs.reload(
        path.clone(),
        MaskRule::NonZero,
        Some(LabelSet::All),
        kind,
        Some(shown),
    );
    let events = wait_for(&jobs, 2, 60);
    let (
        Event::Opened {
            labels: Some(labels),
            reloaded,
            ..
        },
        Event::Field { prepared, .. },
    ) = (&events[0], &events[1])
    else {
        panic!("expected the new labels and the field");
    };
    assert!(*reloaded);
    assert_eq!(labels.map.values, vec![0, 1, 2]);
    // The mask did not change: the same field.
    assert!(Arc::ptr_eq(&prepared.field, &field_before));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn open_reports_the_mask_then_the_fields() {
    let jobs = Jobs::new();
    jobs.open(
        "tests/data/analytic_sphere_64.nii.gz".into(),
        MaskRule::NonZero,
        None,
        FieldKind::default(),
    );
    let events = wait_for(&jobs, 2, 60);
    assert!(matches!(events[0], Event::Opened { .. }));
    match &events[1] {
        Event::Field { kind, last, .. } => {
            assert_eq!(*kind, FieldKind::default());
            assert!(*last);
        }
        _ => panic!("expected a field"),
    }
    let t = Instant::now();
    while jobs.busy() && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!jobs.busy());
    assert!(jobs.status().stage.is_none());
}

#[test]
fn a_small_mask_gets_its_smooth_field_without_a_gray_preview() {
    // The shared sphere's smooth field takes a fraction of a second: no preview first.
    let jobs = Jobs::new();
    let smooth = FieldKind::Smooth {
        margin: crate::field::smooth::DEFAULT_MARGIN,
    };
    jobs.open(
        "tests/data/analytic_sphere_64.nii.gz".into(),
        MaskRule::NonZero,
        None,
        smooth,
    );
    let events = wait_for(&jobs, 2, 60);
    match &events[1] {
        Event::Field { kind, last, .. } => assert!(*kind == smooth && *last),
        _ => panic!("expected the smooth field"),
    }
}

#[test]
fn the_brain_mask_gets_its_smooth_field_first_and_the_bunny_a_preview_on_two_cores() {
    // Measured on 2 cores: the brain mask's smooth field 1.4 s (within the 2 s wait), the
    // bunny's 2.3 s (beyond it; its gray field takes under a second).
    let smooth = FieldKind::Smooth {
        margin: crate::field::smooth::DEFAULT_MARGIN,
    };
    let read = |path: &str| {
        crate::volume::load(Path::new(path))
            .expect("volume")
            .mask(MaskRule::NonZero)
            .expect("mask")
    };
    let brain = read("tests/data/mni152_brain_mask_1mm.nii.gz");
    let bunny = read("assets/bunny_256.nii.gz");
    assert_eq!(preview_kind(smooth, &brain, 2), None);
    assert_eq!(preview_kind(smooth, &bunny, 2), Some(FieldKind::default()));
    // One core doubles the wait.
    assert_eq!(preview_kind(smooth, &brain, 1), Some(FieldKind::default()));
    assert_eq!(preview_kind(FieldKind::default(), &bunny, 1), None);
}

#[test]
fn labels_come_with_their_colours() {
    let jobs = Jobs::new();
    jobs.open(
        "tests/data/dk_atlas_labels_1mm.nii.gz".into(),
        MaskRule::NonZero,
        Some(LabelSet::List(vec![3, 17])),
        FieldKind::default(),
    );
    let events = wait_for(&jobs, 1, 60);
    match &events[0] {
        Event::Opened { labels, .. } => {
            let l = labels.as_ref().expect("labels");
            assert_eq!(l.map.values, vec![0, 3, 17]);
            assert_eq!(l.colours.len(), 3);
            assert_ne!(l.colours[1], l.colours[2]);
        }
        _ => panic!("expected the opened volume"),
    }
    jobs.cancel();
}

#[test]
fn a_store_opens_with_its_own_field_and_labels() {
    let dir = std::env::temp_dir().join(format!("tricast-view-store-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let vol = volume::load(Path::new("tests/data/dk_atlas_labels_1mm.nii.gz")).unwrap();
    let map = vol.label_map(&LabelSet::List(vec![3, 17])).unwrap();
    let mask = map.mask(vol.affine);
    let colours = volume::palette_for(&map, None, Shading::default().colour);
    let labels = FieldLabels::new(map, colours).unwrap();
    let field = Field::from_mask(&mask, FieldKind::Binary);
    let path = dir.join("atlas.tricast");
    let progress = crate::progress::NoProgress;
    store::write(
        &path,
        &field,
        &mask,
        Some(&labels),
        "atlas",
        store::Overwrite::Never,
        &progress,
    )
    .unwrap();
    // The smooth field is asked for; the store's binary field is what comes, at once.
    let jobs = Jobs::new();
    let smooth = FieldKind::Smooth {
        margin: crate::field::smooth::DEFAULT_MARGIN,
    };
    jobs.open(path.clone(), MaskRule::NonZero, None, smooth);
    let events = wait_for(&jobs, 2, 60);
    match &events[0] {
        Event::Opened {
            mask: m,
            labels: l,
            info,
            ..
        } => {
            assert_eq!(m.inside, mask.inside);
            assert_eq!(l.as_ref().expect("labels").map.values, vec![0, 3, 17]);
            assert_eq!(info.inside, mask.count_inside());
        }
        _ => panic!("expected the opened store"),
    }
    match &events[1] {
        Event::Field {
            kind,
            last,
            prepared,
        } => {
            assert!(*kind == FieldKind::Binary && *last);
            assert_eq!(prepared.field.values, field.values);
        }
        _ => panic!("expected the stored field"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cancelling_stops_the_smooth_field_inside_its_solver() {
    // bunny_256's smooth field takes 16 s or more here; after the gray preview arrives, a
    // cancel must end the request within a few seconds, and report a stage on the way.
    let jobs = Jobs::new();
    jobs.open(
        "assets/bunny_256.nii.gz".into(),
        MaskRule::NonZero,
        None,
        FieldKind::Smooth {
            margin: crate::field::smooth::DEFAULT_MARGIN,
        },
    );
    let events = wait_for(&jobs, 2, 120);
    assert!(
        matches!(events.get(1), Some(Event::Field { last: false, .. })),
        "expected the gray preview first"
    );
    std::thread::sleep(Duration::from_millis(300));
    let status = jobs.status();
    assert!(
        status.stage.is_some(),
        "no stage reported during the smooth field"
    );
    let t = Instant::now();
    jobs.cancel();
    while jobs.busy() && t.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!jobs.busy());
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "cancel took {:?}",
        t.elapsed()
    );
}

#[test]
fn a_bad_file_is_reported_and_a_newer_request_wins() {
    let jobs = Jobs::new();
    jobs.open(
        "tests/data/no_such_file.nii".into(),
        MaskRule::NonZero,
        None,
        FieldKind::default(),
    );
    let events = wait_for(&jobs, 1, 60);
    match &events[0] {
        Event::Failed(msg) => assert!(msg.contains("no_such_file"), "{msg}"),
        _ => panic!("expected a failure"),
    }
    // A stale request's results never arrive.
    jobs.open(
        "tests/data/analytic_sphere_64.nii.gz".into(),
        MaskRule::NonZero,
        None,
        FieldKind::default(),
    );
    jobs.cancel();
    std::thread::sleep(Duration::from_millis(300));
    assert!(wait_for(&jobs, 1, 2).is_empty());
}

#[test]
fn labels_styled_by_opacity_come_as_an_opaque_field_and_layers() {
    let dir = std::env::temp_dir().join(format!("tricast-styled-{}", std::process::id()));
    // The sphere's +x half is label 2.
    let sphere = std::fs::read("tests/data/analytic_sphere_64.raw").expect("raw");
    let path = write_sphere(&dir, |i, j, k| {
        (i >= 32 && sphere[i + 64 * (j + 64 * k)] != 0).then_some(2)
    });
    let jobs = Jobs::new();
    let kind = FieldKind::default();
    let selection = ViewSelection {
        rule: MaskRule::NonZero,
        labels: Some(LabelSet::All),
        colours: None,
        opacity: "2=0.4".parse().expect("opacity"),
    };
    jobs.open_selection(path.clone(), selection, kind);
    let events = wait_for(&jobs, 2, 60);
    let (
        Event::Opened {
            mask,
            labels: Some(labels),
            ..
        },
        Event::Styled {
            opaque: Some((prepared, opaque)),
            translucency: Some(layers),
            bounds,
            layers_made: 1,
            ..
        },
    ) = (&events[0], &events[1])
    else {
        panic!("expected the labelled mask and the styled labels");
    };
    // The panel keeps every label; the renderer gets the opaque one only.
    assert_eq!(labels.map.values, vec![0, 1, 2]);
    assert!(labels.map.counts[2] > 0);
    assert_eq!(opaque.map.counts[2], 0);
    assert_eq!(opaque.map.counts[1], labels.map.counts[1]);
    let layer = &layers.layers[..];
    assert_eq!(layer.len(), 1);
    assert_eq!(
        (layer[0].layer.label.value, layer[0].layer.label.opacity),
        (2, 0.4)
    );
    // The bounds hold both halves: wider than the opaque half alone.
    let (lo, hi) = prepared
        .field
        .inside_bounds_world()
        .expect("opaque surface");
    assert!(bounds.1.x > hi.x + 5.0 && (bounds.0 - lo).abs().max_element() < 1.0);

    // Label 1 hidden, label 2 translucent: no opaque field.
    jobs.restyle(
        labels.clone(),
        mask.affine,
        "1=0,2=0.5".parse().unwrap(),
        kind,
    );
    let events = wait_for(&jobs, 1, 60);
    let Some(Event::Styled {
        opaque: None,
        translucency: Some(layers),
        layers_made,
        ..
    }) = events.first()
    else {
        panic!("expected translucent labels only");
    };
    assert_eq!(layers.layers.len(), 1);
    assert_eq!(*layers_made, 0, "label 2's field was made before");
    // Both translucent: label 1's field is new.
    jobs.restyle(labels.clone(), mask.affine, "0.4".parse().unwrap(), kind);
    let events = wait_for(&jobs, 1, 60);
    let Some(Event::Styled {
        translucency: Some(layers),
        layers_made: 1,
        ..
    }) = events.first()
    else {
        panic!("expected two translucent labels, one of them made now");
    };
    assert_eq!(layers.layers.len(), 2);
    // Every label hidden: a clear error.
    jobs.restyle(labels.clone(), mask.affine, "0".parse().unwrap(), kind);
    let events = wait_for(&jobs, 1, 60);
    let Some(Event::Failed(msg)) = events.first() else {
        panic!("expected an error");
    };
    assert!(msg.contains("nothing to draw"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}
