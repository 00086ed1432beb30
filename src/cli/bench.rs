//! `tricast bench`: time every casting mode per backend and image size, as a Markdown table
//! like the paper's Table 1.

use super::common::{
    input_path, load_field_with_opacity, parse_size, FieldArgs, FieldRequest, MaskArgs, OpacityArgs,
};
use super::render::{
    make_labelled_renderer, Backend, CameraArgs, ClipArgs, DeviceArgs, BUNNY_VIEW,
};
use anyhow::Result;
use glam::DVec3;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use tricast::cpu::CpuRenderer;
use tricast::field::{store, Field};
use tricast::progress::NoProgress;
use tricast::render::Renderer;
use tricast::render::{Filter, Mode, NormalMethod, RenderSettings, RenderStats};

/// The backends `bench` can time.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Volume file (.nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .npy, .raw/.json, Zarr) or tricast
    /// store; default: the bundled bunny.
    pub file: Option<PathBuf>,
    /// Image size; may be given several times [default: 300x300 and 1024x768].
    #[arg(long = "size", value_name = "WxH", value_parser = parse_size)]
    pub sizes: Vec<(usize, usize)>,
    /// Timed frames per row (after 2 warm-up frames); the table shows their median.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub frames: u32,
    /// Backends to time; may be given several times.
    #[arg(long = "backend", value_enum, default_values_t = [Backend::Gpu, Backend::Cpu])]
    pub backends: Vec<Backend>,
    /// Also print the median time of each GPU pass.
    #[arg(long)]
    pub passes: bool,
    /// Modes to time; may be given several times [default: all].
    #[arg(long = "mode", value_enum)]
    pub modes: Vec<Mode>,
    #[command(flatten)]
    pub gpu: DeviceArgs,
    /// Interpolant.
    #[arg(long, value_enum, default_value_t = Filter::Tricubic)]
    pub filter: Filter,
    /// Normal method.
    #[arg(long, value_enum, default_value_t = NormalMethod::Gradient)]
    pub normals: NormalMethod,
    #[command(flatten)]
    pub camera: CameraArgs,
    #[command(flatten)]
    pub clip: ClipArgs,
    #[command(flatten)]
    pub field: FieldArgs,
    #[command(flatten)]
    pub mask: MaskArgs,
    #[command(flatten)]
    pub opacity: OpacityArgs,
}

const DEFAULT_SIZES: [(usize, usize); 2] = [(300, 300), (1024, 768)];
const WARM_UP: usize = 2;

/// The renderers for the named backends, each over its own copy of the field.
/// Median of a list of values (the mean of the two middle ones for an even count; NaN if empty).
fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Share of pixels whose RGB differs by more than 2/255 from `reference`, and the largest
/// per-channel difference.
fn image_diff(rgba: &[[u8; 4]], reference: &[[u8; 4]]) -> (f64, u8) {
    let per_pixel = rgba
        .iter()
        .zip(reference)
        .map(|(a, b)| (0..3).map(|c| a[c].abs_diff(b[c])).max().unwrap_or(0));
    let (mut over, mut max) = (0usize, 0u8);
    for d in per_pixel {
        over += usize::from(d > 2);
        max = max.max(d);
    }
    (over as f64 / rgba.len().max(1) as f64, max)
}

/// The CPU model named in /proc/cpuinfo, if there is one.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string())
}

/// One mode's timings on one backend and size.
struct Row {
    mode: Mode,
    ms: f64,
    pass_ms: f64,
    stats: RenderStats,
    rgba: Vec<[u8; 4]>,
}

fn label(b: Backend) -> &'static str {
    match b {
        Backend::Gpu => "gpu",
        Backend::Cpu => "cpu",
    }
}

pub fn run(a: BenchArgs) -> Result<ExitCode> {
    let path = input_path(a.file.as_deref())?;
    let mut a = a;
    if a.file.is_none() {
        a.camera.preset = Some(BUNNY_VIEW);
    }
    let kind = a.field.kind()?;
    let clip = a.clip.planes()?;
    let (input, translucency) = load_field_with_opacity(
        &path,
        &a.mask,
        &a.opacity,
        FieldRequest {
            kind,
            explicit: a.field.explicit(),
            with_mask: true,
            verbose: false,
            what: "bench",
        },
    )?;
    let field = input.field;
    let kind = field.kind;
    let Some(mask) = input.mask else {
        anyhow::bail!("{}: no mask came with the field", path.display());
    };
    // A store's own field is timed as it is got: opened, not preprocessed.
    let opened =
        store::is_store(&path) && store::info(&path).map_err(anyhow::Error::msg)?.kind == kind;
    let prep: Vec<f64> = (0..3)
        .map(|_| -> Result<f64> {
            let t = Instant::now();
            let f = if opened {
                store::open(&path, false, &NoProgress)
                    .map_err(anyhow::Error::msg)?
                    .field
            } else {
                Field::from_mask(&mask, kind)
            };
            drop(CpuRenderer::new(f));
            Ok(ms_since(t))
        })
        .collect::<Result<_>>()?;
    let sizes = if a.sizes.is_empty() {
        DEFAULT_SIZES.to_vec()
    } else {
        a.sizes.clone()
    };
    let mut renderers = a
        .backends
        .iter()
        .map(|&b| make_labelled_renderer(field.clone(), input.labels.clone(), b, &a.gpu))
        .collect::<Result<Vec<_>>>()?;

    let [nx, ny, nz] = mask.dims;
    println!("input: {} ({nx}×{ny}×{nz})", path.display());
    println!(
        "field: {}, filter {}, {} normals; {} (field + CPU grid) {:.1} ms (median of 3)",
        kind.name(),
        a.filter.name(),
        a.normals.name(),
        if opened {
            "opening the store"
        } else {
            "preprocessing"
        },
        median(&prep)
    );
    println!(
        "machine: {}, {} threads",
        cpu_model(),
        rayon::current_num_threads()
    );
    if let Some((layers, ms)) = translucency {
        println!(
            "translucent: {} label(s), their fields {ms:.1} ms (one run), drawn by each backend (the GPU's passes 3–4, the CPU's compositor)",
            layers.layers.len()
        );
        renderers = renderers
            .into_iter()
            .map(|r| r.with_translucency(layers.clone()))
            .collect::<Result<_, _>>()?;
    }
    for (name, r) in a.backends.iter().zip(&renderers) {
        println!("backend {}: {}", label(*name), r.name());
    }
    let mut cameras = Vec::new();
    for &(w, h) in &sizes {
        let c = a.camera.camera(&field, w as f64 / h as f64)?;
        let v = |p: DVec3| format!("{:.3},{:.3},{:.3}", p.x, p.y, p.z);
        println!(
            "camera {w}x{h}: eye {} target {} up {} fov {}°",
            v(c.eye),
            v(c.target),
            v(c.up),
            c.fov_y_deg
        );
        cameras.push(c);
    }
    println!(
        "{WARM_UP} warm-up frames, then the median of {} timed frames\n",
        a.frames
    );
    println!(
        "| backend | size | mode | ms/frame (median) | GPU passes ms | Mrays/s | pixels cast % | {} evals / pixel | image diff vs full |",
        a.filter.name()
    );
    println!("|---|---|---|---:|---:|---:|---:|---:|---|");

    let mut pass_lines = Vec::new();
    for (name, renderer) in a.backends.iter().zip(renderers.iter_mut()) {
        for (&(w, h), &camera) in sizes.iter().zip(&cameras) {
            let mut rows = Vec::new();
            let modes = if a.modes.is_empty() {
                Mode::ALL.to_vec()
            } else {
                a.modes.clone()
            };
            for &mode in &modes {
                let mut s = RenderSettings::new(w, h, camera);
                s.clip = clip.clone();
                s.filter = a.filter;
                s.normals = a.normals;
                s.mode = mode;
                for _ in 0..WARM_UP {
                    renderer.render(&s)?;
                }
                let mut times = Vec::new();
                let mut pass_times = Vec::new();
                // Per pass (GPU timestamps): name and the times of each frame.
                let mut passes: Vec<(&'static str, Vec<f64>)> = Vec::new();
                let mut frame = None;
                for _ in 0..a.frames {
                    let t = Instant::now();
                    let f = renderer.render(&s)?;
                    times.push(ms_since(t));
                    let gpu: Vec<(&'static str, f64)> = f
                        .timings
                        .iter()
                        .copied()
                        .filter(|(n, _)| *n != "frame")
                        .collect();
                    pass_times.push(gpu.iter().map(|(_, t)| t).sum::<f64>());
                    for (k, (name, t)) in gpu.into_iter().enumerate() {
                        if passes.len() <= k {
                            passes.push((name, Vec::new()));
                        }
                        passes[k].1.push(t);
                    }
                    frame = Some(f);
                }
                if a.passes && !passes.is_empty() {
                    let list: Vec<String> = passes
                        .iter()
                        .map(|(n, t)| format!("{n} {:.2}", median(t)))
                        .collect();
                    pass_lines.push(format!(
                        "{} {w}x{h} {}: {} ms (medians)",
                        label(*name),
                        mode.name(),
                        list.join(", ")
                    ));
                }
                let frame = frame.ok_or_else(|| anyhow::anyhow!("--frames must be at least 1"))?;
                if frame.stats.pool_tiles > 0 {
                    pass_lines.push(format!(
                        "{} {w}x{h} {}: drawn in {} tiles through the brick pool, {} bricks streamed per frame",
                        label(*name),
                        mode.name(),
                        frame.stats.pool_tiles,
                        frame.stats.bricks_streamed
                    ));
                }
                rows.push(Row {
                    mode,
                    ms: median(&times),
                    pass_ms: median(&pass_times),
                    stats: frame.stats,
                    rgba: frame.rgba,
                });
            }
            let full = rows.iter().find(|r| r.mode == Mode::Full).map(|r| &r.rgba);
            let pixels = (w * h) as f64;
            for r in &rows {
                let diff = match full {
                    Some(_) if r.mode == Mode::Full => "reference".to_string(),
                    Some(f) => {
                        let (share, max) = image_diff(&r.rgba, f);
                        format!("{:.2}% (max {max})", share * 100.0)
                    }
                    None => "—".to_string(),
                };
                println!(
                    "| {} | {w}x{h} | {} | {:.2} | {} | {:.2} | {:.1} | {:.1} | {diff} |",
                    label(*name),
                    r.mode.name(),
                    r.ms,
                    if r.pass_ms > 0.0 {
                        format!("{:.2}", r.pass_ms)
                    } else {
                        "—".into()
                    },
                    r.stats.rays_cast as f64 / (r.ms * 1e3),
                    100.0 * r.stats.rays_cast as f64 / pixels,
                    r.stats.evaluations as f64 / pixels,
                );
            }
        }
    }
    if !pass_lines.is_empty() {
        println!();
        for l in pass_lines {
            println!("{l}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_odd_even_empty() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[7.0]), 7.0);
        assert_eq!(median(&[5.0, f64::INFINITY, 1.0]), 5.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn diff_counts_pixels_over_two_levels() {
        let a = [
            [10, 10, 10, 255],
            [10, 10, 10, 255],
            [0, 0, 0, 255],
            [9, 9, 9, 0],
        ];
        let b = [
            [12, 10, 10, 255],
            [10, 13, 10, 255],
            [0, 0, 90, 255],
            [9, 9, 9, 255],
        ];
        let (share, max) = image_diff(&a, &b);
        assert_eq!(share, 0.5);
        assert_eq!(max, 90);
    }
}
