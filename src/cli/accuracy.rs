//! `tricast accuracy` and `tricast calibrate`: the SPEC §8 suite.

use anyhow::{Context, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tricast::analysis::{calibration_shapes, close_up_views, fit_h_term, measure, voxelize, Shape};
use tricast::cpu::CpuRenderer;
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
    /// Also run the built-in shapes (capsule, rounded box, small sphere).
    #[arg(long)]
    pub builtin: bool,
    /// Exit non-zero unless tricubic + gray + gradient normals reach the bar on every shape:
    /// mean normal error ≤ 6° and mean position error ≤ 0.10 voxel.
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
    ]
}

pub const FIELDS: [(&str, FieldKind); 3] = [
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
    }
    println!("| shape | field | filter | normals | normal error mean / p95 / max (°) | position error mean / p95 / max (voxel) | points |");
    println!("|---|---|---|---|---|---|---|");
    let mut ok = true;
    for (name, mask, shape) in &cases {
        let views = close_up_views(shape);
        for (fname, kind) in FIELDS {
            let renderer = CpuRenderer::new(Field::from_mask(mask, kind));
            for filter in [Filter::Tricubic, Filter::Trilinear] {
                for normals in [NormalMethod::Gradient, NormalMethod::Image] {
                    let m = measure(&renderer, shape, &views, a.size, filter, normals);
                    println!(
                        "| {name} | {fname} | {} | {} | {:.2} / {:.2} / {:.1} | {:.3} / {:.3} / {:.3} | {} |",
                        filter.name(),
                        normals.name(),
                        m.normal.mean,
                        m.normal.p95,
                        m.normal.max,
                        m.position.mean,
                        m.position.p95,
                        m.position.max,
                        m.normal.count
                    );
                    if fname == "gray"
                        && filter == Filter::Tricubic
                        && normals == NormalMethod::Gradient
                    {
                        ok &= m.normal.mean <= 6.0 && m.position.mean <= 0.10;
                    }
                }
            }
        }
    }
    if a.check && !ok {
        eprintln!("tricast: accuracy bar not met (tricubic + gray + gradient: mean normal ≤ 6°, mean position ≤ 0.10 voxel)");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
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
