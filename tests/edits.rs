//! Live edits (`Scene::update_region`): after an edit, the scene draws what a scene made from
//! the edited mask draws, pixel for pixel, on both backends (the GPU with the validation layer;
//! ignored when built with `TRICAST_SKIP_GPU=1`), and bad edits are refused with one line.

use std::path::Path;
use tricast::field::{smooth::DEFAULT_MARGIN, FieldKind};
use tricast::mesh::MeshOptions;
use tricast::progress::{NoProgress, Progress};
use tricast::render::{CameraRequest, Frame, RenderSettings, Renderer};
use tricast::scene::{Backend, Scene, SceneError, SceneOptions};
use tricast::volume::{self, LabelSet, Mask, MaskRule};

fn sphere() -> Mask {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/analytic_sphere_64.nii.gz");
    volume::load(&path)
        .expect("load")
        .mask(MaskRule::NonZero)
        .expect("mask")
}

/// The edit: a 10×8×8 box on the sphere's +x side made inside, and its far corner cut away.
const ORIGIN: [usize; 3] = [38, 28, 27];
const SIZE: [usize; 3] = [10, 8, 8];

fn edit_values() -> Vec<bool> {
    let mut v = vec![true; SIZE[0] * SIZE[1] * SIZE[2]];
    for k in 5..SIZE[2] {
        for j in 5..SIZE[1] {
            for i in 7..SIZE[0] {
                v[i + SIZE[0] * (j + SIZE[1] * k)] = false;
            }
        }
    }
    v
}

fn edited(mask: &Mask) -> Mask {
    let values = edit_values();
    Mask::from_fn(mask.dims, mask.affine, |i, j, k| {
        let p = [i, j, k];
        let in_box = (0..3).all(|a| p[a] >= ORIGIN[a] && p[a] < ORIGIN[a] + SIZE[a]);
        if in_box {
            let l = [0, 1, 2].map(|a| p[a] - ORIGIN[a]);
            values[l[0] + SIZE[0] * (l[1] + SIZE[1] * l[2])]
        } else {
            mask.get(i, j, k)
        }
    })
}

/// 64×64 frames of the edited scene and the fresh one, from the fresh one's default camera.
fn frames(scene: &mut Scene, fresh: &mut Scene) -> (Frame, Frame) {
    let cam = fresh
        .camera(&CameraRequest::default(), 1.0)
        .expect("camera");
    let s = RenderSettings::new(64, 64, cam);
    (
        scene.render(&s).expect("frame"),
        fresh.render(&s).expect("frame"),
    )
}

/// Pixels hit in one frame only, and the largest angle between the normals (degrees) where
/// both hit.
fn frame_difference(a: &Frame, b: &Frame) -> (usize, f64) {
    let mut missed = 0;
    let mut worst = 0.0f64;
    for p in 0..a.hits.len() {
        if a.hits[p].is_some() != b.hits[p].is_some() {
            missed += 1;
        } else if a.hits[p].is_some() {
            let cos = a.normals[p].normalize().dot(b.normals[p].normalize());
            let ang = cos.clamp(-1.0, 1.0).acos().to_degrees();
            worst = worst.max(ang);
        }
    }
    (missed, worst)
}

fn check(backend: Backend) {
    let smooth = FieldKind::Smooth {
        margin: DEFAULT_MARGIN,
    };
    for kind in [FieldKind::default(), FieldKind::Binary, smooth] {
        let mut opts = SceneOptions::new(kind, backend);
        opts.validation = true;
        let fresh_opts = opts.clone();
        opts.editable = true;
        let mut scene = Scene::from_mask(sphere(), None, &opts, &NoProgress).expect("scene");
        let before = {
            let cam = scene
                .camera(&CameraRequest::default(), 1.0)
                .expect("camera");
            scene
                .render(&RenderSettings::new(64, 64, cam))
                .expect("frame")
        };
        let report = scene
            .update_region(ORIGIN, SIZE, &edit_values(), &NoProgress)
            .expect("edit");
        let mut fresh =
            Scene::from_mask(edited(&sphere()), None, &fresh_opts, &NoProgress).expect("scene");
        assert_eq!(scene.bounds_world(), fresh.bounds_world(), "{kind:?}");
        let (a, b) = frames(&mut scene, &mut fresh);
        if kind == smooth {
            // Solved again near the box only, the rest kept with its boundary shifts
            // (`field::edit`): the same picture but for hundredths of a voxel (measured: two
            // silhouette pixels, normals at most 2.2° apart).
            let (missed, worst) = frame_difference(&a, &b);
            assert!(
                missed <= 4,
                "{missed} pixels hit in one frame only on {backend:?}"
            );
            assert!(worst <= 4.0, "normals {worst}° apart on {backend:?}");
        } else {
            assert_eq!(a.hits, b.hits, "{kind:?} on {backend:?}");
            assert_eq!(a.rgba, b.rgba, "{kind:?} on {backend:?}");
            // The scene keeps the edited field on the host: its mesh is the fresh one's.
            let mesh = scene
                .mesh(&MeshOptions::refined(0), &NoProgress)
                .expect("mesh");
            assert!(!mesh.triangles.is_empty());
            assert_eq!(
                mesh,
                fresh
                    .mesh(&MeshOptions::refined(0), &NoProgress)
                    .expect("mesh"),
                "{kind:?}"
            );
        }
        // The edit shows: the frame differs from the one before it.
        assert_ne!(a.rgba, before.rgba, "{kind:?}: the edit changed nothing");
        // Only a neighbourhood of the box was recomputed.
        let r = report.recomputed;
        let voxels: usize = (0..3).map(|a| r.hi[a] - r.lo[a]).product();
        assert!(voxels < 68 * 68 * 68 / 4, "{kind:?}: {r:?}");
    }
}

#[test]
fn an_edited_scene_draws_the_edited_mask_on_the_cpu() {
    check(Backend::Cpu);
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn an_edited_scene_draws_the_edited_mask_on_the_gpu() {
    check(Backend::Gpu);
}

#[test]
fn bad_edits_are_refused() {
    let mut opts = SceneOptions::new(FieldKind::default(), Backend::Cpu);
    let mut plain = Scene::from_mask(sphere(), None, &opts, &NoProgress).expect("scene");
    let e = plain
        .update_region(ORIGIN, SIZE, &edit_values(), &NoProgress)
        .expect_err("not editable");
    assert!(e.to_string().contains("not made editable"), "{e}");
    opts.editable = true;
    let mut scene = Scene::from_mask(sphere(), None, &opts, &NoProgress).expect("scene");
    let e = scene
        .update_region([60, 0, 0], [8, 1, 1], &[true; 8], &NoProgress)
        .expect_err("outside");
    assert_eq!(
        e.to_string(),
        "the edit box 8×1×1 at (60, 0, 0) is not inside the volume's 64×64×64 voxels"
    );
    let e = scene
        .update_region([0, 0, 0], [2, 2, 2], &[true; 7], &NoProgress)
        .expect_err("length");
    assert_eq!(e.to_string(), "7 values for an edit box of 2×2×2 voxels");
    // An edit that leaves no surface is refused, and says so.
    let e = scene
        .update_region(
            [0, 0, 0],
            [64, 64, 64],
            &vec![false; 64 * 64 * 64],
            &NoProgress,
        )
        .expect_err("no surface");
    assert!(matches!(e, SceneError::Input(_)), "{e}");
    assert!(e.to_string().contains("no surface"), "{e}");
}

/// Cancels at once.
struct CancelNow;

impl Progress for CancelNow {
    fn stage(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn cancelled(&self) -> bool {
        true
    }
}

#[test]
fn an_edit_is_cancelled_when_asked() {
    // Every field kind asks before it changes anything (the binary one too, whose update has
    // no long stage of its own).
    for kind in [FieldKind::default(), FieldKind::Binary] {
        let mut opts = SceneOptions::new(kind, Backend::Cpu);
        opts.editable = true;
        let mut scene = Scene::from_mask(sphere(), None, &opts, &NoProgress).expect("scene");
        let e = scene
            .update_region(ORIGIN, SIZE, &edit_values(), &CancelNow)
            .expect_err("cancelled");
        assert!(matches!(e, SceneError::Cancelled), "{kind:?}: {e}");
    }
}

/// Two balls labelled 2 and 5, with `edit` applied (x fastest) on a 40³ grid.
fn two_labels(edit: impl Fn(usize, usize, usize) -> Option<u8>) -> tricast::volume::Volume {
    use glam::{DMat4, DVec3};
    let n = 40;
    let mut v = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = DVec3::new(i as f64, j as f64, k as f64);
                let value = if (p - DVec3::new(13.2, 19.6, 19.1)).length() <= 8.5 {
                    2
                } else if (p - DVec3::new(27.4, 20.3, 19.8)).length() <= 7.0 {
                    5
                } else {
                    0
                };
                v.push(edit(i, j, k).unwrap_or(value));
            }
        }
    }
    tricast::volume::Volume::from_voxels(
        [n, n, n],
        tricast::volume::Voxels::U8(v),
        DMat4::IDENTITY,
        "two labels".into(),
    )
    .expect("volume")
}

/// The box of the labelled edit: a block of a new label 3 on top of both balls, and part of
/// label 5 painted as 2.
const LABEL_ORIGIN: [usize; 3] = [16, 14, 24];
const LABEL_SIZE: [usize; 3] = [14, 12, 6];

fn label_edit(i: usize, j: usize, k: usize) -> Option<u8> {
    let l = [i, j, k].map(|x| x as isize);
    let o = LABEL_ORIGIN.map(|x| x as isize);
    let s = LABEL_SIZE.map(|x| x as isize);
    let inside = (0..3).all(|a| l[a] >= o[a] && l[a] < o[a] + s[a]);
    inside.then_some(if k >= 26 {
        3
    } else if i >= 24 {
        2
    } else {
        0
    })
}

fn check_labels(backend: Backend, set: LabelSet) {
    use tricast::scene::Selection;
    let selection = Selection {
        rule: MaskRule::NonZero,
        labels: Some(set.clone()),
        colours: None,
        opacity: Default::default(),
    };
    let mut opts = SceneOptions::new(FieldKind::default(), backend);
    opts.validation = true;
    let fresh_opts = opts.clone();
    opts.editable = true;
    let mut scene = Scene::from_volume(&two_labels(|_, _, _| None), &selection, &opts, &NoProgress)
        .expect("scene");
    let mut values = Vec::new();
    for k in 0..LABEL_SIZE[2] {
        for j in 0..LABEL_SIZE[1] {
            for i in 0..LABEL_SIZE[0] {
                let p = [0, 1, 2].map(|a| LABEL_ORIGIN[a] + [i, j, k][a]);
                values.push(i64::from(label_edit(p[0], p[1], p[2]).expect("in the box")));
            }
        }
    }
    scene
        .update_labels(LABEL_ORIGIN, LABEL_SIZE, &values, &NoProgress)
        .expect("edit");
    // The edited volume with the list's other values left out, as the scene leaves them out.
    let keep = |v: u8| match &set {
        LabelSet::All => v,
        LabelSet::List(l) => {
            if l.contains(&i64::from(v)) {
                v
            } else {
                0
            }
        }
    };
    let edited = two_labels(|i, j, k| label_edit(i, j, k).map(keep));
    let mut fresh =
        Scene::from_volume(&edited, &selection, &fresh_opts, &NoProgress).expect("scene");
    assert_eq!(scene.bounds_world(), fresh.bounds_world());
    let (a, b) = frames(&mut scene, &mut fresh);
    assert_eq!(a.hits, b.hits, "{set:?} on {backend:?}");
    assert_eq!(a.labels, b.labels, "{set:?} on {backend:?}");
    assert_eq!(a.rgba, b.rgba, "{set:?} on {backend:?}");
    let shown: std::collections::BTreeSet<i64> = a.labels.iter().copied().collect();
    let three = matches!(set, LabelSet::All);
    assert_eq!(
        shown.contains(&3),
        three,
        "label 3 shows only with all labels: {shown:?}"
    );
}

#[test]
fn a_labelled_edit_draws_the_edited_labels_on_the_cpu() {
    check_labels(Backend::Cpu, LabelSet::All);
    check_labels(Backend::Cpu, LabelSet::List(vec![2, 5]));
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_labelled_edit_draws_the_edited_labels_on_the_gpu() {
    check_labels(Backend::Gpu, LabelSet::All);
    check_labels(Backend::Gpu, LabelSet::List(vec![2, 5]));
}
