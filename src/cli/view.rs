//! `tricast view`: the interactive window (see `tricast::view`).

use super::common::{
    colour_table, input_path, parse_size, refuse_mask_options, FieldChoice, MaskArgs, OpacityArgs,
};
use super::render::DeviceArgs;
use anyhow::{bail, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use tricast::field::{DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::gpu::{validation_from_env, GpuOptions};
use tricast::render::{Filter, Mode, NormalMethod};
use tricast::view::clip_panel::ViewPlane;
use tricast::view::layers::LayersOn;
use tricast::view::panel::{self, Controls, UpAxis};
use tricast::view::{self, ViewOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct ViewArgs {
    /// Volume file or tricast store (`tricast preprocess`); default: the bundled bunny.
    pub file: Option<PathBuf>,
    /// Window size in pixels.
    #[arg(long, value_parser = parse_size, default_value = "1280x800")]
    pub size: (usize, usize),
    /// Field: the smooth one is computed in the background while the gray one is shown.
    #[arg(long, value_enum, default_value_t = FieldChoice::Smooth)]
    pub field: FieldChoice,
    /// Weight of the neighbour-count term of the gray field.
    #[arg(long, default_value_t = DEFAULT_H_WEIGHT)]
    pub h_weight: f64,
    /// Neighbour share (h/26) where the h term is zero.
    #[arg(long, default_value_t = DEFAULT_H_OFFSET)]
    pub h_offset: f64,
    /// Interpolant.
    #[arg(long, value_enum, default_value_t = Filter::Tricubic)]
    pub filter: Filter,
    /// Mode of the full-quality frame drawn when the camera rests.
    #[arg(long, value_enum, default_value_t = Mode::Full)]
    pub mode: Mode,
    /// Mode while the camera moves (progressive refinement).
    #[arg(long, value_enum, default_value_t = Mode::Coarse3)]
    pub moving_mode: Mode,
    /// Normal method.
    #[arg(long, value_enum, default_value_t = NormalMethod::Gradient)]
    pub normals: NormalMethod,
    /// World axis that points up on screen (medical volumes: z; the bundled bunny: y).
    #[arg(long, value_enum)]
    pub up: Option<Up>,
    #[command(flatten)]
    pub clip: super::render::ClipArgs,
    #[command(flatten)]
    pub mask: MaskArgs,
    #[command(flatten)]
    pub opacity: OpacityArgs,
    /// Where the translucent labels (`--opacity`) are cast and blended: `gpu`, the renderer's
    /// own passes; `cpu`, a compositor thread that a camera move stops part way; `auto`, the
    /// GPU on a GPU and the CPU on a CPU device (lavapipe).
    #[arg(long, value_enum, default_value_t = TranslucentOn::Auto)]
    pub translucent_on: TranslucentOn,
    #[command(flatten)]
    pub gpu: DeviceArgs,
    /// Automated run: draw N frames once the field is ready (the last at full quality), then exit.
    #[arg(long, value_name = "N")]
    pub frames: Option<u64>,
    /// With --frames: save the window's contents (panel included) as PNG at the end (replaced if it exists).
    #[arg(long, value_name = "OUT.png", requires = "frames")]
    pub screenshot: Option<PathBuf>,
    /// With --frames: orbit the camera by this many degrees per frame.
    #[arg(
        long,
        value_name = "DEG_PER_FRAME",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub orbit: f64,
    /// With --frames: resize, shrink, minimize and restore the window while drawing.
    #[arg(long, hide = true, requires = "frames")]
    pub exercise_window: bool,
    /// Follow the file on disk: when it changes (and has stood still for 0.3 s), read it again;
    /// a mask of the same grid recomputes only the box where it changed, the camera stays.
    #[arg(long)]
    pub watch: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TranslucentOn {
    Auto,
    Gpu,
    Cpu,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Up {
    X,
    Y,
    Z,
}

pub fn run(a: ViewArgs) -> Result<ExitCode> {
    let path = input_path(a.file.as_deref())?;
    if !a.h_weight.is_finite() || !a.h_offset.is_finite() || !a.orbit.is_finite() {
        bail!("--h-weight, --h-offset and --orbit must be finite numbers");
    }
    if tricast::field::store::is_store(&path) {
        refuse_mask_options(&path, &a.mask)?;
    }
    if a.mask.level.is_some() {
        bail!("--level: the viewer opens level 0 only; `tricast render --level N` draws another");
    }
    if a.frames == Some(0) {
        bail!("--frames must be at least 1");
    }
    let opacity = a.opacity.for_input(&path, &a.mask)?.unwrap_or_default();
    if a.mask.label_set().is_none() && a.mask.colors.is_some() {
        bail!("--colors needs --labels (or --label)");
    }
    let (colours, _) = colour_table(&path, &a.mask)?;
    let controls = Controls {
        field: match a.field {
            FieldChoice::Gray => panel::FieldChoice::Gray,
            FieldChoice::Binary => panel::FieldChoice::Binary,
            FieldChoice::Smooth => panel::FieldChoice::Smooth,
        },
        h_weight: a.h_weight,
        h_offset: a.h_offset,
        filter: a.filter,
        normals: a.normals,
        resting_mode: a.mode,
        moving_mode: a.moving_mode,
        // The bundled bunny is y-up; everything else defaults to RAS, z up.
        up: match (a.up, a.file.is_none()) {
            (Some(Up::X), _) => UpAxis::X,
            (Some(Up::Y), _) | (None, true) => UpAxis::Y,
            (Some(Up::Z), _) | (None, false) => UpAxis::Z,
        },
        clip: a
            .clip
            .planes()?
            .into_iter()
            .map(|p| ViewPlane {
                normal: p.normal,
                offset: p.offset,
                flipped: false,
                enabled: true,
            })
            .collect(),
        translucent_on: match a.translucent_on {
            TranslucentOn::Auto => LayersOn::Auto,
            TranslucentOn::Gpu => LayersOn::Gpu,
            TranslucentOn::Cpu => LayersOn::Cpu,
        },
        ..Controls::default()
    };
    let layers_beside_field = !opacity.all_opaque();
    let opts = ViewOptions {
        path,
        rule: a.mask.rule(),
        labels: a.mask.label_set(),
        opacity,
        colours,
        controls,
        gpu: GpuOptions {
            device: a.gpu.device,
            gpu_memory_mib: a.gpu.gpu_memory,
            validation: validation_from_env(),
            layers_beside_field,
        },
        size: (a.size.0 as u32, a.size.1 as u32),
        frames: a.frames,
        screenshot: a.screenshot,
        orbit_per_frame: a.orbit,
        exercise_window: a.exercise_window,
        watch: a.watch,
    };
    view::run(opts)?;
    Ok(ExitCode::SUCCESS)
}
