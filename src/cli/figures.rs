//! `tricast figures`: the paper's comparisons as PNG close-ups (shown in README.md).

use super::render::{make_renderer, Backend, DeviceArgs};
use anyhow::{Context, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tricast::field::{Field, FieldKind};
use tricast::render::Renderer;
use tricast::render::{write_png, Camera, Filter, Mode, NormalMethod, RenderSettings};
use tricast::volume::{self, MaskRule};

#[derive(Debug, Clone, clap::Args)]
pub struct FiguresArgs {
    /// Output directory (created if missing; files in it are replaced).
    #[arg(short, long, default_value = "docs/figures")]
    pub output: PathBuf,
    /// Image size (square).
    #[arg(long, default_value_t = 320)]
    pub size: usize,
    /// Which renderer draws the figures.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub backend: Backend,
}

struct Figure {
    name: &'static str,
    kind: FieldKind,
    filter: Filter,
    mode: Mode,
    normals: NormalMethod,
}

const fn fig(
    name: &'static str,
    kind: FieldKind,
    filter: Filter,
    mode: Mode,
    normals: NormalMethod,
) -> Figure {
    Figure {
        name,
        kind,
        filter,
        mode,
        normals,
    }
}

const GRAY: FieldKind = FieldKind::Gray {
    h_weight: tricast::field::DEFAULT_H_WEIGHT,
    h_offset: tricast::field::DEFAULT_H_OFFSET,
};
const SMOOTH: FieldKind = FieldKind::Smooth {
    margin: tricast::field::smooth::DEFAULT_MARGIN,
};
const PURE_G: FieldKind = FieldKind::Gray {
    h_weight: 0.0,
    h_offset: 0.0,
};

/// The close-up of the bunny's head and back (world coordinates of bunny_64 / bunny_256).
fn close_up() -> Camera {
    Camera {
        eye: DVec3::new(0.5, 7.5, 8.5),
        target: DVec3::new(-3.2, 6.0, 0.5),
        up: DVec3::Y,
        fov_y_deg: 30.0,
    }
}

fn asset(name: &str) -> PathBuf {
    let here = Path::new("assets").join(name);
    if here.exists() {
        here
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets")
            .join(name)
    }
}

pub fn run(a: FiguresArgs) -> Result<ExitCode> {
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("{}: cannot create directory", a.output.display()))?;
    use FieldKind::Binary;
    use Filter::{Tricubic, Trilinear};
    use Mode::*;
    use NormalMethod::{Gradient, Image};
    // (volume, figures): the 64-voxel bunny shows the field and filter differences up close.
    let sets: [(&str, Vec<Figure>); 2] = [
        (
            "bunny_64.nii.gz",
            vec![
                fig("bunny64_tricubic_gray", GRAY, Tricubic, Full, Gradient),
                fig("bunny64_trilinear_gray", GRAY, Trilinear, Full, Gradient),
                fig("bunny64_tricubic_binary", Binary, Tricubic, Full, Gradient),
                fig(
                    "bunny64_trilinear_binary",
                    Binary,
                    Trilinear,
                    Full,
                    Gradient,
                ),
                fig("bunny64_tricubic_pure_g", PURE_G, Tricubic, Full, Gradient),
                fig("bunny64_tricubic_smooth", SMOOTH, Tricubic, Full, Gradient),
                fig(
                    "bunny64_trilinear_smooth",
                    SMOOTH,
                    Trilinear,
                    Full,
                    Gradient,
                ),
                fig(
                    "bunny64_tricubic_gray_image_normals",
                    GRAY,
                    Tricubic,
                    Full,
                    Image,
                ),
            ],
        ),
        (
            "bunny_256.nii.gz",
            vec![
                fig("bunny256_step", GRAY, Tricubic, Step, Image),
                fig("bunny256_full", GRAY, Tricubic, Full, Image),
                fig("bunny256_hit_interp", GRAY, Tricubic, HitInterp, Image),
                fig(
                    "bunny256_hit_interp_edges",
                    GRAY,
                    Tricubic,
                    HitInterpEdges,
                    Image,
                ),
                fig("bunny256_coarse3", GRAY, Tricubic, Coarse3, Image),
            ],
        ),
    ];
    for (file, figures) in sets {
        let path = asset(file);
        let mask = volume::load(&path)?.mask(MaskRule::NonZero)?;
        let mut last_kind = None;
        let mut renderer = None;
        for f in figures {
            if last_kind != Some(f.kind) {
                renderer = Some(make_renderer(
                    Field::from_mask(&mask, f.kind),
                    a.backend,
                    &DeviceArgs::default(),
                )?);
                last_kind = Some(f.kind);
            }
            let r = renderer.as_mut().context("renderer")?;
            let mut s = RenderSettings::new(a.size, a.size, close_up());
            s.filter = f.filter;
            s.mode = f.mode;
            s.normals = f.normals;
            let frame = r.render(&s)?;
            let out = a.output.join(format!("{}.png", f.name));
            write_png(&out, frame.width, frame.height, &frame.rgba)?;
            println!("wrote {} ({} rays)", out.display(), frame.stats.rays_cast);
        }
    }
    Ok(ExitCode::SUCCESS)
}
