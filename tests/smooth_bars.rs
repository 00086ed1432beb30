//! The bars for (issue 6, tightened by issue 11) the sign-constrained smooth field on the shared analytic volumes:
//! tricubic + gradient normals in close-up views, enclosed volume and sign consistency.

use std::path::Path;
use tricast::analysis::{
    close_up_views, enclosed_volume, measure, sign_consistency, Measurement, Shape,
};
use tricast::cpu::CpuRenderer;
use tricast::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};
use tricast::render::{Filter, NormalMethod};
use tricast::volume::{self, Mask, MaskRule};

/// The smooth field of `mask` with the default margin.
fn smooth_field(mask: &Mask) -> Field {
    Field::from_mask(
        mask,
        FieldKind::Smooth {
            margin: DEFAULT_MARGIN,
        },
    )
}

/// The field's normal and position errors against `shape` in its close-up views at 100×100,
/// tricubic with gradient normals.
fn close_up_errors(field: Field, shape: &Shape) -> Measurement {
    let renderer = CpuRenderer::new(field);
    measure(
        &renderer,
        shape,
        &close_up_views(shape),
        100,
        Filter::Tricubic,
        NormalMethod::Gradient,
    )
}

/// The smooth field of `shape` voxelized on a 48³ grid: its close-up errors and its enclosed
/// volume's relative error.
fn voxelized_errors(shape: &Shape) -> (Measurement, f64) {
    let field = smooth_field(&tricast::analysis::voxelize(shape, [48, 48, 48]));
    let vol = enclosed_volume(&field, Filter::Tricubic, 3);
    let rel = (vol - shape.volume()) / shape.volume();
    (close_up_errors(field, shape), rel)
}

fn check(name: &str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let mask = volume::load(&dir.join(format!("{name}.nii.gz")))
        .expect("load")
        .mask(MaskRule::NonZero)
        .expect("mask");
    let json = dir.join(format!("{name}.json"));
    let shape = Shape::from_sidecar(&json).expect("shape");
    let exact: f64 =
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&json).expect("json"))
            .expect("json")["exact_volume_voxels"]
            .as_f64()
            .expect("exact volume");
    let field = smooth_field(&mask);
    // Every voxel centre keeps the mask's sign.
    let signs = sign_consistency(&field, &mask);
    assert_eq!(signs.share(), 1.0, "{name}: {signs:?}");
    // Enclosed volume of the tricubic interpolant within ±0.3 % of the true volume.
    let vol = enclosed_volume(&field, Filter::Tricubic, 3);
    let rel = (vol - exact) / exact;
    assert!(
        rel.abs() <= 0.003,
        "{name}: volume {vol:.1} vs {exact:.1} ({:+.3} %)",
        100.0 * rel
    );
    // Normals and positions in close-up views.
    let m = close_up_errors(field, &shape);
    eprintln!(
        "{name}: normal {:.3}° / p95 {:.3}°, position {:.4} voxel, volume {:+.3} %",
        m.normal.mean,
        m.normal.p95,
        m.position.mean,
        100.0 * rel
    );
    assert!(
        m.normal.mean <= 0.5,
        "{name}: mean normal error {:.3}°",
        m.normal.mean
    );
    assert!(
        m.position.mean <= 0.02,
        "{name}: mean position error {:.4} voxel",
        m.position.mean
    );
}

#[test]
fn smooth_field_bars_on_the_sphere() {
    check("analytic_sphere_64");
}

#[test]
fn smooth_field_bars_on_the_torus() {
    check("analytic_torus_64");
}

/// A thin tube (issue 11: vessels and airways are 2–5 voxels across): the off-grid capsule of
/// radius 3.2 of `tricast accuracy --builtin` keeps its volume within ±1 % and its surface within
/// 0.065 voxel on average (with the rim's shift alone on its ridge: +1.23 %, 0.074 voxel), and
/// its side and caps are not flattened (mean normal error ≤ 2.0°: 2.3° without the curvature
/// source).
#[test]
fn a_thin_tube_keeps_its_volume() {
    use glam::DVec3;
    let shape = Shape::Capsule {
        a: DVec3::new(11.7, 13.2, 14.9),
        b: DVec3::new(36.8, 31.4, 27.3),
        radius: 3.2,
    };
    let (m, rel) = voxelized_errors(&shape);
    eprintln!(
        "capsule r3.2: normal {:.3}°, position {:.4} voxel, volume {:+.3} %",
        m.normal.mean,
        m.position.mean,
        100.0 * rel
    );
    assert!(rel.abs() <= 0.01, "volume {:+.3} %", 100.0 * rel);
    assert!(
        m.position.mean <= 0.065,
        "mean position error {:.4} voxel",
        m.position.mean
    );
    assert!(
        m.normal.mean <= 2.0,
        "mean normal error {:.3}°",
        m.normal.mean
    );
}

/// Tight curvature (issue 11): the off-grid rotated ellipsoid 12 × 8 × 6 of `tricast accuracy
/// --builtin`, whose tips have a radius of curvature of 3 voxels. Without the curvature source
/// the solve pulls the tips in by 0.2 voxel against the flanks (1.7° mean normal error).
#[test]
fn an_ellipsoids_tips_are_not_pulled_in() {
    use glam::{DMat3, DVec3, EulerRot};
    let r = DMat3::from_euler(EulerRot::ZYX, 0.61, 0.37, -0.83);
    let shape = Shape::Ellipsoid {
        centre: DVec3::new(24.31, 23.77, 24.42),
        axes: [r.x_axis, r.y_axis, r.z_axis],
        radii: DVec3::new(12.0, 8.0, 6.0),
    };
    let (m, rel) = voxelized_errors(&shape);
    eprintln!(
        "ellipsoid 12×8×6: normal {:.3}° / p95 {:.3}°, position {:.4} voxel, volume {:+.3} %",
        m.normal.mean,
        m.normal.p95,
        m.position.mean,
        100.0 * rel
    );
    assert!(rel.abs() <= 0.005, "volume {:+.3} %", 100.0 * rel);
    assert!(
        m.normal.mean <= 1.5,
        "mean normal error {:.3}°",
        m.normal.mean
    );
}

/// Anisotropic voxels (issue 11's bar: ≤ 1.0° mean normal error): the sphere of radius 8 on a
/// 0.8 × 0.8 × 2.0 grid of `tricast accuracy --builtin`. It needs each voxel's nearest surface
/// sample found exactly (with closest-point propagation alone: 1.12°).
#[test]
fn an_anisotropic_sphere_meets_the_bar() {
    use glam::DVec3;
    let shape = Shape::Sphere {
        centre: DVec3::new(19.37, 18.81, 24.52),
        radius: 8.0,
    };
    let mask = tricast::analysis::voxelize_spaced(&shape, [48, 48, 24], DVec3::new(0.8, 0.8, 2.0));
    let m = close_up_errors(smooth_field(&mask), &shape);
    eprintln!(
        "sphere R8 at 0.8×0.8×2.0: normal {:.3}° / p95 {:.3}°, position {:.4}",
        m.normal.mean, m.normal.p95, m.position.mean
    );
    assert!(
        m.normal.mean <= 1.0,
        "mean normal error {:.3}°",
        m.normal.mean
    );
}
