//! Sort-last rendering (issue 13 item 5): frames drawn from shares of the bricks
//! (`SceneOptions::share`), depth-composited (`render::nearest_of`), are the frame of one
//! renderer drawing every brick, on both backends (the GPU with the Khronos validation layer
//! on). Without a Vulkan device the GPU test FAILS, unless built with `TRICAST_SKIP_GPU=1`.

use std::path::Path;
use tricast::field::share::{brick_dims, BrickShare};
use tricast::field::store::{self, Overwrite};
use tricast::field::{Field, FieldKind};
use tricast::mesh::MeshOptions;
use tricast::progress::NoProgress;
use tricast::render::{
    nearest_of, CameraRequest, ClipPlane, Frame, Mode, NormalMethod, RenderSettings, Renderer,
};
use tricast::scene::{Backend, Scene, SceneOptions, Selection};
use tricast::volume::{self, LabelSet};

const SHARES: usize = 3;

fn volume_of(path: &str) -> volume::Volume {
    volume::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).expect("load")
}

/// The whole scene and its `SHARES` share scenes of `path` (`labels`: a label map, all), each
/// share opened from a store of the whole scene's field, with the values of the blocks it
/// reads only ([`store::open_share`]).
fn scenes(path: &str, labels: bool, backend: Backend) -> (Scene, Vec<Scene>, [usize; 3]) {
    let vol = volume_of(path);
    let selection = Selection {
        labels: labels.then_some(LabelSet::All),
        ..Selection::default()
    };
    let mut opts = SceneOptions::new(FieldKind::default(), backend);
    opts.validation = backend == Backend::Gpu;
    let whole = Scene::from_volume(&vol, &selection, &opts, &NoProgress).expect("scene");
    let selected = selection.apply(&vol).expect("selection");
    let field = Field::from_mask(&selected.mask, FieldKind::default());
    let dims = brick_dims(&field);
    let name = Path::new(path)
        .file_name()
        .and_then(|n| n.to_str())
        .expect("name");
    let dir = std::env::temp_dir().join(format!(
        "tricast_shares_{}_{name}_{}",
        std::process::id(),
        backend.name()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let (labels, mask) = (selected.labels.as_ref(), &selected.mask);
    store::write(
        &dir,
        &field,
        mask,
        labels,
        path,
        Overwrite::Never,
        &NoProgress,
    )
    .expect("store");
    let shares = (0..SHARES)
        .map(|k| {
            let (stored, share) = store::open_share(&dir, k, SHARES, &NoProgress).expect("open");
            assert_eq!(share, BrickShare::slab(dims, k, SHARES).expect("share"));
            let (kept, all) = (
                stored.field.values.stored_blocks(),
                field.values.stored_blocks(),
            );
            assert!(
                kept < all * 3 / 4,
                "share {k} of {path}: {kept} of {all} blocks"
            );
            // Its labels are those of the box its renderer reads, not the whole map's.
            if let (Some(l), Some(all)) = (&stored.labels, labels) {
                let (kept, all) = (l.map.index.len(), all.map.index.len());
                assert!(
                    kept < all * 3 / 4,
                    "share {k} of {path}: the labels of {kept} of {all} voxels"
                );
            }
            let mut o = opts.clone();
            o.share = Some(share);
            Scene::from_stored(stored, &o, &NoProgress).expect("share scene")
        })
        .collect();
    std::fs::remove_dir_all(&dir).expect("remove the store");
    (whole, shares, dims)
}

/// The views: the default framing, an oblique one, and a close-up (the eye outside the box).
fn views(scene: &Scene) -> Vec<RenderSettings> {
    let (lo, hi) = scene.bounds_world();
    let c = (lo + hi) * 0.5;
    let requests = [
        CameraRequest::default(),
        CameraRequest {
            eye: Some(c + (hi - lo) * glam::DVec3::new(1.4, -0.9, 1.1)),
            ..CameraRequest::default()
        },
        CameraRequest {
            eye: Some(c + (hi - lo) * glam::DVec3::new(0.0, 0.0, 0.75)),
            target: Some(c + (hi - lo) * glam::DVec3::new(0.1, 0.1, 0.3)),
            fov_y_deg: 20.0,
            ..CameraRequest::default()
        },
    ];
    requests
        .iter()
        .map(|r| RenderSettings::new(120, 96, scene.camera(r, 120.0 / 96.0).expect("camera")))
        .collect()
}

/// Every share draws part of the frame, and their composite is the whole frame: the same
/// pixels hit, at the same points, with the same normals, colours and labels.
fn composites_are_the_whole_frame(path: &str, labels: bool, backend: Backend) {
    let (mut whole, mut shares, dims) = scenes(path, labels, backend);
    assert!(dims.iter().all(|&d| d >= SHARES), "{dims:?}");
    for (v, s) in views(&whole).iter().enumerate() {
        let reference = whole.render(s).expect("frame");
        let parts: Vec<Frame> = shares
            .iter_mut()
            .map(|sc| sc.render(s).expect("frame"))
            .collect();
        let what = format!("{path} {} view {v}", backend.name());
        let hits = reference.hit_count();
        assert!(hits > 1000, "{what}: {hits} hits");
        let drawing = parts.iter().filter(|p| p.hit_count() > 0).count();
        assert!(drawing >= 2, "{what}: {drawing} shares draw");
        assert!(parts.iter().all(|p| p.hit_count() < hits), "{what}");
        let merged = nearest_of(parts).expect("composite");
        assert_eq!(merged.labels, reference.labels, "{what}");
        // Each pixel's root is found in the same cell; the root finder's start (a neighbouring
        // pixel's root in the same cell, when there is one) may differ, within its tolerance
        // (1e-6 voxel; the GPU's single precision).
        for (i, (a, b)) in merged.hits.iter().zip(&reference.hits).enumerate() {
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert!(
                        (a.t - b.t).abs() <= 1e-5 * b.t,
                        "{what}: pixel {i} at {a:?}, {b:?}"
                    );
                    let cos = merged.normals[i].dot(reference.normals[i]);
                    assert!(cos >= 1.0 - 1e-6, "{what}: pixel {i}'s normal ({cos})");
                }
                (None, None) => {}
                _ => panic!("{what}: pixel {i} {a:?} against {b:?}"),
            }
            let step = (0..4)
                .map(|c| merged.rgba[i][c].abs_diff(reference.rgba[i][c]))
                .max();
            assert!(step <= Some(1), "{what}: pixel {i}'s colour");
        }
    }
}

#[test]
fn cpu_shares_composite_to_the_whole_frame() {
    composites_are_the_whole_frame("assets/bunny_256.nii.gz", false, Backend::Cpu);
    composites_are_the_whole_frame("tests/data/dk_atlas_labels_1mm.nii.gz", true, Backend::Cpu);
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_shares_composite_to_the_whole_frame_and_hold_fewer_bricks() {
    composites_are_the_whole_frame("assets/bunny_256.nii.gz", false, Backend::Gpu);
    composites_are_the_whole_frame("tests/data/dk_atlas_labels_1mm.nii.gz", true, Backend::Gpu);
    let (whole, shares, _) = scenes("assets/bunny_256.nii.gz", false, Backend::Gpu);
    let bytes = |s: &Scene| s.device.as_ref().expect("device").field_bytes;
    let parts: usize = shares.iter().map(bytes).sum();
    // Each share's device holds its bricks and their neighbours, not the whole field.
    for s in &shares {
        assert!(
            bytes(s) < bytes(&whole) * 2 / 3,
            "{} of {}",
            bytes(s),
            bytes(&whole)
        );
    }
    assert!(
        parts < bytes(&whole) * 3 / 2,
        "{parts} of {}",
        bytes(&whole)
    );
}

/// What a share cannot draw exactly is refused with a one-line reason; a share scene cannot
/// be made editable, nor meshed.
#[test]
fn shares_refuse_what_they_cannot_draw_exactly() {
    let vol = volume_of("assets/bunny_64.nii.gz");
    let selected = Selection::default().apply(&vol).expect("selection");
    let field = Field::from_mask(&selected.mask, FieldKind::Binary);
    let mut opts = SceneOptions::new(FieldKind::Binary, Backend::Cpu);
    opts.share = Some(BrickShare::slab(brick_dims(&field), 0, 2).expect("share"));
    let mut scene = Scene::from_field(field.clone(), None, &opts).expect("scene");
    let good = views(&scene).remove(0);
    assert!(scene.render(&good).is_ok());
    let (lo, hi) = scene.bounds_world();
    let mut cases: Vec<(RenderSettings, &str)> = Vec::new();
    for mode in [
        Mode::Step,
        Mode::HitInterp,
        Mode::HitInterpEdges,
        Mode::Coarse3,
    ] {
        let mut s = good.clone();
        s.mode = mode;
        cases.push((s, "mode full"));
    }
    let mut s = good.clone();
    s.normals = NormalMethod::Image;
    cases.push((s, "gradient normals"));
    let mut s = good.clone();
    s.clip = vec![ClipPlane::new(glam::DVec3::X, (lo.x + hi.x) / 2.0).expect("plane")];
    cases.push((s, "clipping planes"));
    let mut s = good.clone();
    s.camera.eye = (lo + hi) * 0.5;
    cases.push((s, "inside the volume's box"));
    for (s, says) in cases {
        let e = scene.render(&s).expect_err("refused").to_string();
        assert!(e.contains(says) && !e.contains('\n'), "{e}");
    }
    let e = scene
        .mesh(&MeshOptions::refined(0), &NoProgress)
        .expect_err("no mesh")
        .to_string();
    assert!(e.contains("share") && !e.contains('\n'), "{e}");
    opts.editable = true;
    let e = Scene::from_field(field, None, &opts)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("cannot be edited"), "{e}");
}
