//! `tricast accuracy` and `tricast calibrate`: the SPEC §8 suite.

use anyhow::{Context, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tricast::analysis::{
    calibration_shapes, close_up_views, displacement_by_curvature, enclosed_volume, fit_h_term,
    measure, measure_thin, sign_consistency, thin_cases, voxelize, voxelize_spaced, CurvatureBin,
    Shape, ThinKind,
};
use tricast::cpu::CpuRenderer;
use tricast::field::smooth::DEFAULT_MARGIN;
use tricast::field::{Field, FieldKind, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::render::{Filter, NormalMethod};
use tricast::volume::{self, MaskRule};

#[derive(Debug, Clone, clap::Args)]
pub struct AccuracyArgs {
    /// Analytic test volumes with a JSON sidecar describing the shape (sphere or torus);
    /// default: the sphere and torus in tests/data.
    pub files: Vec<PathBuf>,
    /// Image size of each of the six close-up views (square).
    #[arg(long, default_value_t = 200)]
    pub size: usize,
    /// Also run the built-in shapes (small sphere, capsule, rounded box, thin tubes of radius
    /// 3.2 and 2.2).
    #[arg(long)]
    pub builtin: bool,
    /// Leave out the thin-structure table (plates, rods, a sharp cube, two spheres almost
    /// touching).
    #[arg(long)]
    pub no_thin: bool,
    /// Also print, for the smooth field (tricubic) on every shape, where it puts the surface by
    /// the true mean curvature: the mean and spread of the displacement along the true normal
    /// (positive outwards) in bins of 0.1 / voxel, from 4000 points of the true surface.
    #[arg(long)]
    pub by_curvature: bool,
    /// Sign-count samples per cell along each axis for the enclosed volume.
    #[arg(long, default_value_t = 6)]
    pub volume_samples: usize,
    /// Exit non-zero unless, with tricubic + gradient normals on every shape, the gray field has
    /// mean normal error ≤ 6° and mean position error ≤ 0.10 voxel, and the smooth field
    /// ≤ 0.6°, ≤ 0.025 voxel, enclosed volume within ±0.5 % of the true one and every voxel
    /// centre with the mask's sign; and unless the smooth field keeps ≥ 99 % of the rays
    /// through the one-voxel plate crossing it twice.
    #[arg(long)]
    pub check: bool,
}

#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {}

fn default_files() -> Vec<PathBuf> {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    ["analytic_sphere_64.nii.gz", "analytic_torus_64.nii.gz"]
        .iter()
        .map(|f| base.join(f))
        .collect()
}

fn builtin_shapes() -> Vec<Shape> {
    vec![
        Shape::Sphere {
            centre: DVec3::new(20.37, 19.81, 20.52),
            radius: 5.6,
        },
        Shape::Capsule {
            a: DVec3::new(12.3, 14.7, 15.2),
            b: DVec3::new(37.6, 30.1, 26.9),
            radius: 4.35,
        },
        Shape::RoundedBox {
            centre: DVec3::new(24.4, 23.7, 24.2),
            half: DVec3::new(13.1, 9.3, 7.4),
            radius: 3.2,
        },
        // Off the grid and rotated, semi-axes 12 / 8 / 6: its smallest radius of curvature is
        // 6² / 12 = 3 voxels (issue 11).
        {
            let r = glam::DMat3::from_euler(glam::EulerRot::ZYX, 0.61, 0.37, -0.83);
            Shape::Ellipsoid {
                centre: DVec3::new(24.31, 23.77, 24.42),
                axes: [r.x_axis, r.y_axis, r.z_axis],
                radii: DVec3::new(12.0, 8.0, 6.0),
            }
        },
        // Thin tubes (vessels, airways, nerves are 2–5 voxels across), off the grid.
        Shape::Capsule {
            a: DVec3::new(11.7, 13.2, 14.9),
            b: DVec3::new(36.8, 31.4, 27.3),
            radius: 3.2,
        },
        Shape::Capsule {
            a: DVec3::new(11.4, 13.6, 15.3),
            b: DVec3::new(36.2, 31.9, 26.6),
            radius: 2.2,
        },
    ]
}

pub const FIELDS: [(&str, FieldKind); 4] = [
    (
        "smooth",
        FieldKind::Smooth {
            margin: DEFAULT_MARGIN,
        },
    ),
    (
        "gray",
        FieldKind::Gray {
            h_weight: DEFAULT_H_WEIGHT,
            h_offset: DEFAULT_H_OFFSET,
        },
    ),
    (
        "pure g",
        FieldKind::Gray {
            h_weight: 0.0,
            h_offset: 0.0,
        },
    ),
    ("binary", FieldKind::Binary),
];

pub fn run(a: AccuracyArgs) -> Result<ExitCode> {
    let files = if a.files.is_empty() {
        default_files()
    } else {
        a.files.clone()
    };
    let mut cases: Vec<(String, tricast::volume::Mask, Shape)> = Vec::new();
    for f in &files {
        let vol = volume::load(f)?;
        let json = sidecar(f);
        let shape = Shape::from_sidecar(&json).with_context(|| {
            format!(
                "{}: no analytic shape described in {}",
                f.display(),
                json.display()
            )
        })?;
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        cases.push((name, vol.mask(MaskRule::NonZero)?, shape));
    }
    if a.builtin {
        for s in builtin_shapes() {
            cases.push((s.name(), voxelize(&s, [48, 48, 48]), s));
        }
        // Anisotropic voxels, as in clinical scans (issue 11): a sphere of radius 8 (10 voxels
        // across x and y, 4 along z) on a 0.8 × 0.8 × 2.0 grid.
        let spacing = DVec3::new(0.8, 0.8, 2.0);
        let s = Shape::Sphere {
            centre: DVec3::new(19.37, 18.81, 24.52),
            radius: 8.0,
        };
        let name = format!("{} at 0.8×0.8×2.0", s.name());
        cases.push((name, voxelize_spaced(&s, [48, 48, 24], spacing), s));
    }
    println!(
        "| shape | field | filter | normals | normal error mean / p95 / max (°) | position error mean / p95 / max (voxel) | points | volume error | sign consistency |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut failures: Vec<String> = Vec::new();
    // With --by-curvature: each shape's smooth-field bins, printed after the main table.
    let mut by_curvature: Vec<(&str, Vec<CurvatureBin>)> = Vec::new();
    for (name, mask, shape) in &cases {
        let views = close_up_views(shape);
        // In index voxels, as the enclosed volume is measured.
        let voxel_volume = mask.spacing().iter().product::<f64>();
        let true_volume = exact_volume(shape, name, &files) / voxel_volume;
        for (fname, kind) in FIELDS {
            let renderer = CpuRenderer::new(Field::from_mask(mask, kind));
            if a.by_curvature && fname == "smooth" {
                let bins = displacement_by_curvature(&renderer, shape, Filter::Tricubic, 4000);
                by_curvature.push((name, bins));
            }
            let signs = sign_consistency(&renderer.field, mask);
            for filter in [Filter::Tricubic, Filter::Trilinear] {
                let volume = enclosed_volume(&renderer.field, filter, a.volume_samples);
                let volume_error = (volume - true_volume) / true_volume;
                for normals in [NormalMethod::Gradient, NormalMethod::Image] {
                    let m = measure(&renderer, shape, &views, a.size, filter, normals);
                    println!(
                        "| {name} | {fname} | {} | {} | {:.2} / {:.2} / {:.1} | {:.3} / {:.3} / {:.3} | {} | {:+.2} % | {} |",
                        filter.name(),
                        normals.name(),
                        m.normal.mean,
                        m.normal.p95,
                        m.normal.max,
                        m.position.mean,
                        m.position.p95,
                        m.position.max,
                        m.normal.count,
                        100.0 * volume_error,
                        sign_text(signs.inconsistent, signs.boundary_share()),
                    );
                    if filter != Filter::Tricubic || normals != NormalMethod::Gradient {
                        continue;
                    }
                    if fname == "gray" && !(m.normal.mean <= 6.0 && m.position.mean <= 0.10) {
                        failures.push(format!("{name}: gray"));
                    }
                    if fname == "smooth"
                        && !(m.normal.mean <= 0.6
                            && m.position.mean <= 0.025
                            && volume_error.abs() <= 0.005
                            && signs.inconsistent == 0)
                    {
                        failures.push(format!("{name}: smooth"));
                    }
                }
            }
        }
    }
    if a.by_curvature {
        curvature_table(&by_curvature);
    }
    if !a.no_thin {
        failures.extend(thin_table(a.volume_samples.min(4)));
    }
    if a.check && !failures.is_empty() {
        eprintln!(
            "tricast: accuracy bar not met ({}): tricubic + gradient normals, gray ≤ 6° / ≤ 0.10 voxel; smooth ≤ 0.6° / ≤ 0.025 voxel / volume ±0.5 % / every voxel centre signed as the mask / plate closed on ≥ 99 % of rays",
            failures.join(", ")
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The smooth field's displacement from each shape's surface by the true mean curvature.
fn curvature_table(shapes: &[(&str, Vec<CurvatureBin>)]) {
    println!();
    println!("Smooth field (tricubic): displacement of its surface along the true normal (world units, the voxels of the unit grids; positive outwards) by the true mean curvature κ₁ + κ₂ (1 / world unit).");
    println!();
    println!("| shape | mean curvature | points | displacement mean | sd |");
    println!("|---|---|---|---|---|");
    for (name, bins) in shapes {
        for b in bins {
            println!(
                "| {name} | {:.1} … {:.1} | {} | {:+.3} | {:.3} |",
                b.curvature[0], b.curvature[1], b.points, b.mean, b.sd
            );
        }
    }
}

/// `N wrong` or `100 %`-style text for the sign consistency column.
fn sign_text(inconsistent: usize, boundary_share: f64) -> String {
    if inconsistent == 0 {
        "100 %".to_string()
    } else {
        format!(
            "{:.1} % of boundary voxels ({inconsistent} wrong)",
            100.0 * boundary_share
        )
    }
}

/// The true enclosed volume: the sidecar's `exact_volume_voxels` where the shape came from a
/// file that has one, else the shape's own formula.
fn exact_volume(shape: &Shape, name: &str, files: &[PathBuf]) -> f64 {
    files
        .iter()
        .find(|f| f.file_name().is_some_and(|n| n.to_string_lossy() == name))
        .and_then(|f| std::fs::read_to_string(sidecar(f)).ok())
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("exact_volume_voxels")?.as_f64())
        .unwrap_or_else(|| shape.volume())
}

/// The thin-structure table (issue 6): for every field and filter, whether the structure
/// stays closed (plates, rods) or apart (two spheres), its rendered size, its volume and the
/// sign consistency. Returns the failed checks.
fn thin_table(volume_samples: usize) -> Vec<String> {
    println!();
    println!("Thin structures: closed = share of rays through the structure that cross its surface twice (plates, rods) or that leave one sphere and enter the other (the gap stays open); size = rendered thickness (plates), radius (rods), gap (spheres) or how far the surface stays behind the sharp edges (cube).");
    println!();
    println!(
        "| structure | field | filter | closed | size (true) | volume error | sign consistency |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for case in thin_cases() {
        let mask = voxelize(&case.shape, case.dims);
        for (fname, kind) in FIELDS {
            let renderer = CpuRenderer::new(Field::from_mask(&mask, kind));
            let signs = sign_consistency(&renderer.field, &mask);
            for filter in [Filter::Tricubic, Filter::Trilinear] {
                let t = measure_thin(&renderer, &case, filter);
                let volume = enclosed_volume(&renderer.field, filter, volume_samples);
                let true_volume = case.shape.volume();
                let what = match case.kind {
                    ThinKind::Plate => "thickness",
                    ThinKind::Rod => "radius",
                    ThinKind::Gap => "gap",
                    ThinKind::Cube => "edge retreat",
                };
                let size = if t.size.is_nan() {
                    "—".to_string()
                } else {
                    format!("{:.2}", t.size)
                };
                println!(
                    "| {} | {fname} | {} | {:.1} % | {what} {size} ({:.2}) | {:+.1} % | {} |",
                    case.name,
                    filter.name(),
                    100.0 * t.closed,
                    t.true_size,
                    100.0 * (volume - true_volume) / true_volume,
                    sign_text(signs.inconsistent, signs.boundary_share()),
                );
                if fname == "smooth"
                    && filter == Filter::Tricubic
                    && case.name == "plate 1 voxel"
                    && t.closed < 0.99
                {
                    failures.push(format!("{}: smooth not closed", case.name));
                }
            }
        }
    }
    failures
}

/// `NAME.json` beside `NAME.nii.gz` / `NAME.nii` / `NAME.raw`.
fn sidecar(f: &Path) -> PathBuf {
    let s = f.to_string_lossy();
    let stem = s
        .strip_suffix(".nii.gz")
        .or_else(|| s.strip_suffix(".nii"))
        .or_else(|| s.strip_suffix(".raw"))
        .unwrap_or(&s);
    PathBuf::from(format!("{stem}.json"))
}

pub fn calibrate(_a: CalibrateArgs) -> Result<ExitCode> {
    let shapes = calibration_shapes();
    let fit = fit_h_term(&shapes, [64, 64, 64]);
    println!(
        "shapes: {}",
        shapes
            .iter()
            .map(|s| s.name())
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("boundary voxels fitted: {}", fit.voxels);
    println!(
        "h_weight w = {:.3}, h_offset c = {:.3}",
        fit.h_weight, fit.h_offset
    );
    println!(
        "RMS of f − d: {:.4} voxel with the fit, {:.4} with pure g",
        fit.rms_fit, fit.rms_pure_g
    );
    Ok(ExitCode::SUCCESS)
}
