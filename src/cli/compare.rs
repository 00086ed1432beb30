//! `tricast compare`: the same frame from the GPU and the CPU reference, and how far apart they
//! are (SPEC §7). Exits 1 past the thresholds below.

use super::common::{input_path, load_field_with_opacity, FieldRequest, OpacityArgs};
use super::render::{make_labelled_renderer, Backend, DeviceArgs, ViewArgs};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tricast::analysis::{
    frame_diff, HIT_TOLERANCE, MIN_COLOUR_AGREEMENT, MIN_HIT_AGREEMENT, MIN_HIT_POINT_AGREEMENT,
};
use tricast::render::Renderer;
use tricast::render::{write_png, Frame};

#[derive(Debug, Clone, clap::Args)]
pub struct CompareArgs {
    /// Volume file or tricast store (`tricast preprocess`); default: the bundled bunny.
    pub file: Option<PathBuf>,
    /// Write a difference image: red where only one backend hit, gray levels ×16 elsewhere.
    #[arg(long, value_name = "DIFF.png")]
    pub diff: Option<PathBuf>,
    #[command(flatten)]
    pub gpu: DeviceArgs,
    #[command(flatten)]
    pub opacity: OpacityArgs,
    #[command(flatten)]
    pub view: ViewArgs,
}

fn diff_image(a: &Frame, b: &Frame) -> Vec<[u8; 4]> {
    a.rgba
        .iter()
        .zip(&b.rgba)
        .zip(a.hits.iter().zip(&b.hits))
        .map(|((ca, cb), (ha, hb))| {
            if ha.is_some() != hb.is_some() {
                return [255, 0, 0, 255];
            }
            let d = (0..3).map(|c| ca[c].abs_diff(cb[c])).max().unwrap_or(0);
            let g = (d as u32 * 16).min(255) as u8;
            [g, g, g, 255]
        })
        .collect()
}

pub fn run(a: CompareArgs) -> Result<ExitCode> {
    let path = input_path(a.file.as_deref())?;
    let mut a = a;
    if a.file.is_none() {
        a.view.camera.preset = Some(super::render::BUNNY_VIEW);
    }
    let kind = a.view.field.kind()?;
    a.view.clip.planes()?; // bad planes fail before the preprocessing
    let (input, translucency) = load_field_with_opacity(
        &path,
        &a.view.mask,
        &a.opacity,
        FieldRequest {
            kind,
            explicit: a.view.field.explicit(),
            with_mask: false,
            verbose: true,
            what: "compare",
        },
    )?;
    let field = input.field;
    let settings = a.view.settings(&field)?;
    let to_index = field.world_to_index();
    let mut gpu =
        make_labelled_renderer(field.clone(), input.labels.clone(), Backend::Gpu, &a.gpu)?;
    let mut cpu =
        make_labelled_renderer(field, input.labels, Backend::Cpu, &DeviceArgs::default())?;
    if let Some((t, _)) = translucency {
        // The same layers over both: the GPU casts and blends them itself, the CPU reference
        // composites them.
        gpu = gpu.with_translucency(t.clone())?;
        cpu = cpu.with_translucency(t)?;
    }
    let g = gpu.render(&settings)?;
    let c = cpu.render(&settings)?;
    let d = frame_diff(&g, &c, &to_index);
    println!("input:            {}", path.display());
    println!(
        "settings:         {}x{} {} {} {} normals",
        settings.width,
        settings.height,
        settings.filter.name(),
        settings.mode.name(),
        settings.normals.name()
    );
    println!("backends:         {} vs {}", gpu.name(), cpu.name());
    let translucent = gpu.translucent_labels();
    if !translucent.is_empty() {
        println!(
            "translucent:      {} label(s), drawn by each backend (the GPU in its passes 3-4, the CPU reference by its compositor)",
            translucent.len()
        );
    }
    println!(
        "hit/miss agree:   {:.4} % of pixels (threshold {} %)",
        100.0 * d.hit_agreement,
        100.0 * MIN_HIT_AGREEMENT
    );
    println!(
        "hit point diff:   {:.4} % of common hits within {HIT_TOLERANCE} voxel (threshold {} %); mean {:.2e}, max {:.2e} voxel",
        100.0 * d.hit_point_agreement,
        100.0 * MIN_HIT_POINT_AGREEMENT,
        d.mean_hit_diff,
        d.max_hit_diff
    );
    println!(
        "colour:           {:.4} % of pixels within 2/255 (threshold {} %), max {}/255",
        100.0 * d.colour_agreement,
        100.0 * MIN_COLOUR_AGREEMENT,
        d.max_colour_diff
    );
    if let Some(l) = d.label_agreement {
        println!(
            "labels:           {:.4} % of pixels hit by both have the same label",
            100.0 * l
        );
    }
    if let Some(p) = &a.diff {
        write_png(p, g.width, g.height, &diff_image(&g, &c))?;
        println!("wrote {}", p.display());
    }
    if d.passes() {
        println!("agreement: ok");
        Ok(ExitCode::SUCCESS)
    } else {
        println!("agreement: FAILED");
        Ok(ExitCode::from(1))
    }
}
