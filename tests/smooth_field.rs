//! The sign-constrained smooth field (issue 6): the accuracy bars on the shared sphere and torus,
//! sign consistency, enclosed volume, thin structures, and what the solver reports.

use glam::{DMat4, DVec3};
use std::path::PathBuf;
use std::time::Instant;
use tricast::analysis::{
    close_up_views, enclosed_volume, measure, measure_thin, sign_consistency, thin_cases, voxelize,
    voxelize_spaced, Shape, ThinKind,
};
use tricast::cpu::CpuRenderer;
use tricast::field::smooth::{smooth_field_report, SmoothOptions, DEFAULT_MARGIN};
use tricast::field::{pad_mask, Field, FieldKind, PAD};
use tricast::render::{Filter, NormalMethod};
use tricast::volume::{self, Mask, MaskRule};

const SMOOTH: FieldKind = FieldKind::Smooth {
    margin: DEFAULT_MARGIN,
};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A shipped analytic volume: its mask, the shape its sidecar describes and the sidecar's exact
/// volume.
fn load(rel: &str) -> (Mask, Shape, f64) {
    let path = root().join(rel);
    let mask = volume::load(&path)
        .expect("load volume")
        .mask(MaskRule::NonZero)
        .expect("mask");
    let json = PathBuf::from(path.to_string_lossy().replace(".nii.gz", ".json"));
    let shape = Shape::from_sidecar(&json).expect("sidecar describes a shape");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("sidecar")).expect("json");
    let exact = v["exact_volume_voxels"]
        .as_f64()
        .expect("exact_volume_voxels");
    (mask, shape, exact)
}

#[test]
fn sphere_and_torus_meet_the_bars() {
    for file in [
        "tests/data/analytic_sphere_64.nii.gz",
        "tests/data/analytic_torus_64.nii.gz",
    ] {
        let (mask, shape, exact) = load(file);
        let r = CpuRenderer::new(Field::from_mask(&mask, SMOOTH));
        let m = measure(
            &r,
            &shape,
            &close_up_views(&shape),
            150,
            Filter::Tricubic,
            NormalMethod::Gradient,
        );
        let volume = enclosed_volume(&r.field, Filter::Tricubic, 6);
        let volume_error = (volume - exact) / exact;
        let signs = sign_consistency(&r.field, &mask);
        println!(
            "{file}: normal {:.3}° mean / {:.3}° p95, position {:.4} voxel mean, volume {:+.3} %, {} of {} voxels with the wrong sign",
            m.normal.mean,
            m.normal.p95,
            m.position.mean,
            100.0 * volume_error,
            signs.inconsistent,
            signs.voxels
        );
        assert!(m.normal.count > 10_000, "{file}: too few hits");
        assert!(m.normal.mean <= 0.6, "{file}: normal {:.3}°", m.normal.mean);
        assert!(
            m.position.mean <= 0.025,
            "{file}: position {:.4} voxel",
            m.position.mean
        );
        assert!(
            volume_error.abs() <= 0.005,
            "{file}: volume {:+.3} %",
            100.0 * volume_error
        );
        assert_eq!(signs.inconsistent, 0, "{file}: sign consistency");
        assert_eq!(signs.voxels, mask.inside.len());
    }
}

#[test]
fn solver_keeps_the_constraints_and_lowers_the_energy() {
    let (mask, _, _) = load("tests/data/analytic_torus_64.nii.gz");
    let padded = pad_mask(&mask, PAD);
    // The default stops the last solve after as many iterations as the earlier ones (the bars
    // of tests/smooth_bars.rs hold either way); here it runs to a tight tolerance.
    let opts = SmoothOptions {
        tolerance: 5e-5,
        max_iterations: 5000,
        ..SmoothOptions::default()
    };
    let (values, report) = smooth_field_report(&padded, &opts);
    assert_eq!(report.rounds.len(), opts.rounds + 1);
    assert!(report.band_voxels > 10_000 && report.region_voxels > report.band_voxels);
    // The first solve starts from the distance to the voxel faces (feasible) and must end far
    // below its energy; every solve keeps the constraints and converges.
    let first = report.rounds[0];
    assert!(
        first.energy < 0.2 * first.initial_energy,
        "energy {} from {}",
        first.energy,
        first.initial_energy
    );
    for (i, r) in report.rounds.iter().enumerate() {
        assert!(r.max_violation <= 0.0, "round {i}: {r:?}");
        assert!(r.energy <= r.initial_energy, "round {i}: {r:?}");
        assert!(r.active > 0, "round {i}: no constraint is active");
    }
    let last = report.rounds.last().unwrap();
    assert!(last.projected_gradient <= opts.tolerance, "{last:?}");
    assert!(last.iterations < opts.max_iterations);
    // Every voxel centre carries the mask's sign, at least the margin away from zero.
    // (Compared in single precision, the field's storage.)
    let m = opts.margin as f32;
    for (v, &inside) in values.to_dense().iter().zip(&padded.inside) {
        if inside {
            assert!(*v <= -m, "{v}");
        } else {
            assert!(*v >= m, "{v}");
        }
    }
    // Volume matching brings the volume along the grid lines to the voxel count.
    let rel = (last.volume - report.target_volume) / report.target_volume;
    assert!(rel.abs() < 0.003, "{rel}");
}

#[test]
fn one_voxel_plate_stays_closed_and_thin_structures_survive() {
    for case in thin_cases() {
        let mask = voxelize(&case.shape, case.dims);
        let r = CpuRenderer::new(Field::from_mask(&mask, SMOOTH));
        let t = measure_thin(&r, &case, Filter::Tricubic);
        let signs = sign_consistency(&r.field, &mask);
        println!(
            "{}: closed {:.1} %, size {:.3} (true {:.2})",
            case.name,
            100.0 * t.closed,
            t.size,
            t.true_size
        );
        assert_eq!(signs.inconsistent, 0, "{}", case.name);
        match case.kind {
            ThinKind::Plate => {
                assert!(t.closed >= 0.99, "{}: {t:?}", case.name);
                assert!((t.size - 1.0).abs() < 0.25, "{}: {t:?}", case.name);
            }
            ThinKind::Rod => {
                // The prototype drew the off-grid rod at radius ≈ 0.7.
                assert!(t.closed >= 0.99, "{}: {t:?}", case.name);
                assert!(t.size > 0.9 && t.size < 1.4, "{}: {t:?}", case.name);
            }
            ThinKind::Gap => assert!(t.closed >= 0.99, "{}: the spheres merge", case.name),
            ThinKind::Cube => assert!(t.closed >= 0.99, "{}: {t:?}", case.name),
        }
    }
}

#[test]
fn plate_volume_and_gray_field_comparison() {
    // The calibrated gray field lets a one-voxel plate vanish; the smooth field keeps it at
    // about its true volume.
    let case = &thin_cases()[0];
    let mask = voxelize(&case.shape, case.dims);
    let smooth = Field::from_mask(&mask, SMOOTH);
    let gray = Field::from_mask(&mask, FieldKind::default());
    let v_true = case.shape.volume();
    let v_smooth = enclosed_volume(&smooth, Filter::Tricubic, 4);
    let v_gray = enclosed_volume(&gray, Filter::Tricubic, 4);
    assert!(
        ((v_smooth - v_true) / v_true).abs() < 0.15,
        "{v_smooth} vs {v_true}"
    );
    assert!(v_gray < 0.1 * v_true, "{v_gray}");
    assert!(sign_consistency(&gray, &mask).inconsistent > 0);
}

#[test]
fn anisotropic_and_border_touching_masks() {
    // Voxels twice as long in z: the field is in units of the smallest spacing, the sphere
    // (radius 6 in x/y units) keeps its signs and roughly its volume.
    let aff = DMat4::from_scale(DVec3::new(1.0, 1.0, 2.0));
    let centre = DVec3::new(12.3, 11.8, 6.2);
    let mask = Mask::from_fn([24, 24, 13], aff, |i, j, k| {
        let d = DVec3::new(i as f64, j as f64, 2.0 * k as f64)
            - DVec3::new(centre.x, centre.y, 2.0 * centre.z);
        d.length() <= 6.0
    });
    let f = Field::from_mask(&mask, SMOOTH);
    assert_eq!(sign_consistency(&f, &mask).inconsistent, 0);
    // Index volume × the voxel's relative volume (2) against the sphere's.
    let v = 2.0 * enclosed_volume(&f, Filter::Tricubic, 4);
    let want = 4.0 / 3.0 * std::f64::consts::PI * 216.0;
    assert!(((v - want) / want).abs() < 0.03, "{v} vs {want}");

    // A mask touching the volume border closes in the padding.
    let m = Mask::from_fn([12, 12, 12], DMat4::IDENTITY, |i, j, _| {
        (i as f64 - 5.5).hypot(j as f64 - 5.5) <= 4.0
    });
    let f = Field::from_mask(&m, SMOOTH);
    assert_eq!(sign_consistency(&f, &m).inconsistent, 0);
    for j in 0..f.dims[1] {
        for i in 0..f.dims[0] {
            assert!(f.get(i, j, 0) > 0.0 && f.get(i, j, f.dims[2] - 1) > 0.0);
        }
    }
    // A single voxel and an empty interior still work.
    let one = Mask::from_fn([5, 5, 5], DMat4::IDENTITY, |i, j, k| (i, j, k) == (2, 2, 2));
    let f = Field::from_mask(&one, SMOOTH);
    // (The margin in single precision, the field's storage.)
    assert!(f.get(2 + PAD, 2 + PAD, 2 + PAD) <= -(DEFAULT_MARGIN as f32) as f64);
    assert_eq!(sign_consistency(&f, &one).inconsistent, 0);
}

/// Preprocessing time of the bundled 256³ bunny (issue 6: ≤ 30 s on the 2-core machine).
/// Timing depends on the machine: run with `--ignored --nocapture`.
#[test]
#[ignore]
fn bunny_256_preprocessing_time() {
    let mask = volume::load(&root().join("assets/bunny_256.nii.gz"))
        .expect("bunny")
        .mask(MaskRule::NonZero)
        .expect("mask");
    let t = Instant::now();
    let padded = pad_mask(&mask, PAD);
    let (_, rep) = smooth_field_report(&padded, &SmoothOptions::default());
    let secs = t.elapsed().as_secs_f64();
    println!(
        "bunny_256: {secs:.2} s on {} threads; band {} voxels, region {}; setup {:.2} s, solves {:.2} s, boundary {:.2} s",
        rayon::current_num_threads(),
        rep.band_voxels,
        rep.region_voxels,
        rep.setup_seconds,
        rep.solve_seconds,
        rep.boundary_seconds
    );
    for r in &rep.rounds {
        println!(
            "  {} iterations ({} expansions), energy {:.1} -> {:.1}, active {}, volume {:.0} (voxels {}), shift {:+.4}, {:.2} s",
            r.iterations,
            r.expansions,
            r.initial_energy,
            r.energy,
            r.active,
            r.volume,
            rep.target_volume,
            r.shift,
            r.seconds
        );
    }
    assert!(secs <= 30.0, "{secs:.1} s");
}

#[test]
fn the_same_field_whatever_the_thread_count() {
    // The solver sums in chunk order and the distance is exact arithmetic: 1 and 2 threads
    // give the same field bit for bit (the torus: expansions, proportioning and the volume
    // rounds all run).
    let (mask, _, _) = load("tests/data/analytic_torus_64.nii.gz");
    let with = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| Field::from_mask(&mask, SMOOTH).values.to_dense())
    };
    let (one, two) = (with(1), with(2));
    let differ = one
        .iter()
        .zip(&two)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(differ, 0, "{differ} voxels differ between 1 and 2 threads");
}

#[test]
fn the_sparse_path_equals_the_whole_grid_reference() {
    // Distance and band on the active blocks only, against both over the whole grid: the
    // same values wherever the field is not clamped (the band, its rim and the stencils the
    // renderers read), so the same zero set; beyond, the same sign.
    for file in [
        "tests/data/analytic_torus_64.nii.gz",
        "assets/bunny_64.nii.gz",
    ] {
        let mask = volume::load(&root().join(file))
            .expect("load volume")
            .mask(MaskRule::NonZero)
            .expect("mask");
        let padded = pad_mask(&mask, PAD);
        let sparse = smooth_field_report(&padded, &SmoothOptions::default());
        let reference = smooth_field_report(
            &padded,
            &SmoothOptions {
                whole_grid: true,
                ..SmoothOptions::default()
            },
        );
        assert_eq!(sparse.1.band_voxels, reference.1.band_voxels, "{file}");
        let cap = tricast::field::distance_cap(&padded, SmoothOptions::default().band);
        let mut compared = 0;
        for (v, (a, b)) in sparse
            .0
            .to_dense()
            .iter()
            .zip(&reference.0.to_dense())
            .enumerate()
        {
            assert_eq!(a.signum(), b.signum(), "{file}: voxel {v}");
            if f64::from(b.abs()) < cap {
                // One rounding to single precision apart at most.
                assert!((a - b).abs() <= 1e-6, "{file}: voxel {v}: {a} vs {b}");
                compared += 1;
            }
        }
        assert!(compared > sparse.1.region_voxels, "{file}: {compared}");
    }
}

#[test]
fn thin_tubes_no_longer_shrink() {
    // Off-grid tubes thinner than the band (the accuracy suite's built-in r 3.2 and r 2.2):
    // with the ridge of their inside fixed (`band::is_ridge`) they keep their volume. Before:
    // r 3.2 at 3.41° / −5.8 %, r 2.2 at 5.06° / −12.1 % (now 2.62° / +1.7 %, 3.77° / +5.0 %).
    let tubes = [
        (
            DVec3::new(11.7, 13.2, 14.9),
            DVec3::new(36.8, 31.4, 27.3),
            3.2,
            3.0,
            0.03,
        ),
        (
            DVec3::new(11.4, 13.6, 15.3),
            DVec3::new(36.2, 31.9, 26.6),
            2.2,
            4.2,
            0.07,
        ),
    ];
    for (a, b, radius, max_normal, max_volume) in tubes {
        let shape = Shape::Capsule { a, b, radius };
        let mask = voxelize(&shape, [48, 48, 48]);
        let field = Field::from_mask(&mask, SMOOTH);
        let rel = (enclosed_volume(&field, Filter::Tricubic, 6) - shape.volume()) / shape.volume();
        let r = CpuRenderer::new(field);
        let views = close_up_views(&shape);
        let m = measure(
            &r,
            &shape,
            &views,
            120,
            Filter::Tricubic,
            NormalMethod::Gradient,
        );
        println!(
            "tube r {radius}: normal {:.2}°, position {:.3} voxel, volume {:+.2} %",
            m.normal.mean,
            m.position.mean,
            100.0 * rel
        );
        assert!(
            rel.abs() <= max_volume,
            "r {radius}: volume {:+.2} %",
            100.0 * rel
        );
        assert!(
            m.normal.mean <= max_normal,
            "r {radius}: {:.2}°",
            m.normal.mean
        );
    }
}

/// Anisotropic voxels (0.8 × 0.8 × 2.0, as in clinical scans): the smooth field of a sphere of
/// radius 8 renders round. Measured 1.11° / 0.038 voxel / +0.11 % (issue 11's aim is ≤ 1.0°);
/// a renderer or field that ignored the spacing would be off by tens of degrees.
#[test]
fn anisotropic_sphere_renders_round() {
    let spacing = DVec3::new(0.8, 0.8, 2.0);
    let shape = Shape::Sphere {
        centre: DVec3::new(19.37, 18.81, 24.52),
        radius: 8.0,
    };
    let mask = voxelize_spaced(&shape, [48, 48, 24], spacing);
    let r = CpuRenderer::new(Field::from_mask(&mask, SMOOTH));
    let m = measure(
        &r,
        &shape,
        &close_up_views(&shape),
        100,
        Filter::Tricubic,
        NormalMethod::Gradient,
    );
    let exact = shape.volume() / (spacing.x * spacing.y * spacing.z);
    let volume_error = (enclosed_volume(&r.field, Filter::Tricubic, 3) - exact) / exact;
    eprintln!(
        "sphere at 0.8×0.8×2.0: normal {:.3}°, position {:.4} voxel, volume {:+.3} %",
        m.normal.mean,
        m.position.mean,
        100.0 * volume_error
    );
    assert!(m.normal.count > 10_000);
    assert!(m.normal.mean <= 1.3, "{:.3}°", m.normal.mean);
    assert!(m.position.mean <= 0.05, "{:.4}", m.position.mean);
    assert!(
        volume_error.abs() <= 0.005,
        "{:+.3} %",
        100.0 * volume_error
    );
}
