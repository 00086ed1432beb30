//! Masks that touch the volume's border are closed there (issue 14 item 3): a box filling the
//! volume up to two of its sides shows its border faces where the voxels end — halfway between
//! the last voxel layer and the outside the padding adds — flat and facing out, on both backends,
//! in every mode, with every field and both normal methods. GPU parts as in `tests/gpu/main.rs`
//! (validation on; ignored when built with `TRICAST_SKIP_GPU=1`).

use glam::{DMat4, DVec3};
use tricast::cpu::CpuRenderer;
use tricast::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};
use tricast::render::{Camera, Frame, Mode, NormalMethod, RenderSettings, Renderer};
use tricast::volume::Mask;

/// Voxels with x < 10 and y < 12 (the volume's x = 0 and y = 0 sides) and 2 ≤ z < 14, in a
/// 24 × 20 × 16 volume with unit spacing: its border faces lie at x = −0.5 and y = −0.5.
fn border_box() -> Mask {
    Mask::from_fn([24, 20, 16], DMat4::IDENTITY, |i, j, k| {
        i < 10 && j < 12 && (2..14).contains(&k)
    })
}

/// How far a hit on the face may be from the plane (voxels) and its normal from the face's.
#[derive(Clone, Copy)]
struct Tolerance {
    position: f64,
    normal_deg: f64,
}

const EXACT: Tolerance = Tolerance {
    position: 0.02,
    normal_deg: 2.0,
};

/// The fields with their tolerances: the gray and the binary field put a flat face exactly
/// halfway between two voxel layers. The smooth field moves the flat faces of a sharp-edged box
/// outwards and bends them a little (its curvature energy rounds the edges and the rounds let
/// the faces follow: on this box the inner face at x = 9.5 sits at 9.97, against the margin —
/// issue 11's accuracy item); at the border, where the padding holds the face, 0.06 voxel out
/// and within 2.1° of flat.
const FIELDS: [(FieldKind, Tolerance); 3] = [
    (
        FieldKind::Gray {
            h_weight: tricast::field::DEFAULT_H_WEIGHT,
            h_offset: tricast::field::DEFAULT_H_OFFSET,
        },
        EXACT,
    ),
    (FieldKind::Binary, EXACT),
    (
        FieldKind::Smooth {
            margin: DEFAULT_MARGIN,
        },
        Tolerance {
            position: 0.1,
            normal_deg: 3.0,
        },
    ),
];

/// The two border faces as (axis, the camera looking at it from outside): the camera on the
/// face's outward normal, the face's middle filling the view.
fn views() -> [(usize, Camera); 2] {
    [
        (
            0,
            Camera {
                eye: DVec3::new(-40.0, 5.5, 7.5),
                target: DVec3::new(0.0, 5.5, 7.5),
                up: DVec3::Z,
                fov_y_deg: 8.0,
            },
        ),
        (
            1,
            Camera {
                eye: DVec3::new(4.5, -40.0, 7.5),
                target: DVec3::new(4.5, 0.0, 7.5),
                up: DVec3::Z,
                fov_y_deg: 8.0,
            },
        ),
    ]
}

/// Every hit of `frame` more than 3 voxels inside the face's edges (the fields round the box's
/// edges over about two voxels) lies on the plane `p[axis] = −0.5` (to `tolerance.position`
/// voxel) with the outward normal −e_axis (to `tolerance.normal_deg`), away from the frame's
/// edge; returns how many were checked.
fn check_face(frame: &Frame, axis: usize, tolerance: Tolerance, what: &str) -> usize {
    // The face's extent along the other two axes: y −0.5..11.5 or x −0.5..9.5, z 1.5..13.5.
    let (other, lo, hi) = if axis == 0 {
        (1, -0.5, 11.5)
    } else {
        (0, -0.5, 9.5)
    };
    let mut checked = 0;
    for (px, (hit, n)) in frame.hits.iter().zip(&frame.normals).enumerate() {
        // Image-space normals need the neighbouring pixels: not at the frame's edge.
        let (x, y) = (px % frame.width, px / frame.width);
        if x < 2 || y < 2 || x + 2 >= frame.width || y + 2 >= frame.height {
            continue;
        }
        let Some(h) = hit else { continue };
        let p = h.point;
        let inner = p[other] > lo + 3.0 && p[other] < hi - 3.0 && p.z > 4.5 && p.z < 10.5;
        if !inner {
            continue;
        }
        assert!(
            (p[axis] + 0.5).abs() <= tolerance.position,
            "{what}: hit at {p} is off the border face"
        );
        let mut out = DVec3::ZERO;
        out[axis] = -1.0;
        let angle = n.normalize().dot(out).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(
            angle <= tolerance.normal_deg,
            "{what}: normal {n} at {p} is {angle:.2}° off"
        );
        checked += 1;
    }
    checked
}

/// Both border faces, in every mode with both normal methods, rendered by `render`
/// (`backend` names it in the messages).
fn check_every_view(
    backend: &str,
    kind: FieldKind,
    tolerance: Tolerance,
    mut render: impl FnMut(&RenderSettings) -> Frame,
) {
    for mode in Mode::ALL {
        for normals in [NormalMethod::Gradient, NormalMethod::Image] {
            for (axis, cam) in views() {
                let what = format!(
                    "{backend} {} {} {} face {axis}",
                    kind.name(),
                    mode.name(),
                    normals.name()
                );
                let mut s = RenderSettings::new(48, 48, cam);
                s.mode = mode;
                s.normals = normals;
                let n = check_face(&render(&s), axis, tolerance, &what);
                assert!(n > 600, "{what}: only {n} hits on the face");
            }
        }
    }
}

#[test]
fn border_faces_on_the_cpu() {
    let mask = border_box();
    for (kind, tolerance) in FIELDS {
        let cpu = CpuRenderer::new(Field::from_mask(&mask, kind));
        check_every_view("cpu", kind, tolerance, |s| cpu.render(s));
    }
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn border_faces_on_the_gpu() {
    use tricast::gpu::{GpuOptions, GpuRenderer};
    let mask = border_box();
    for (kind, tolerance) in FIELDS {
        let field = Field::from_mask(&mask, kind);
        let mut gpu = GpuRenderer::new(
            &field,
            &GpuOptions {
                validation: true,
                ..GpuOptions::default()
            },
        )
        .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)");
        check_every_view("gpu", kind, tolerance, |s| gpu.render(s).expect("frame"));
        assert_eq!(gpu.ctx.validation_errors(), 0);
    }
}
