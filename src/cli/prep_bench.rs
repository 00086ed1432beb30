//! `tricast bench-preprocess [FILES] --field gray,smooth --runs N`: the preprocessing
//! benchmark of BENCHMARKS.md. Per input and field, N runs of `Field::from_mask_with` on the
//! loaded mask; prints a table of the median and fastest wall time, the peak resident memory
//! of the process during the run (the mask included; Linux: `VmHWM` after resetting it
//! through `/proc/self/clear_refs`) and the median time of each stage. `--solver` adds the
//! smooth field's solver report, `--edit N` the times of live edits of an N³ box.

use super::common::{input_path, load_input, MaskArgs};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;
use tricast::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};
use tricast::progress::Progress;

#[derive(Debug, Clone, clap::Args)]
pub struct PrepBenchArgs {
    /// Volumes to preprocess (default: the bundled bunny).
    pub files: Vec<PathBuf>,
    /// Fields to time, comma-separated: gray, smooth, binary.
    #[arg(long, default_value = "gray,smooth", value_delimiter = ',')]
    pub field: Vec<String>,
    /// Runs per input and field (the table shows the median).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Also print the smooth field's solver report (one row per solve: iterations, operator
    /// applications, time, volume and shift) for each input, from one extra run.
    #[arg(long)]
    pub solver: bool,
    /// Also time live edits: an N³ box at the centre of the mask's bounds inverted (inside ↔
    /// outside) in an editable GPU scene, per field: the field's update, the renderer's and
    /// the next 300×300 frame (median of `--runs` edits).
    #[arg(long, value_name = "N")]
    pub edit: Option<usize>,
    #[command(flatten)]
    pub mask: MaskArgs,
}

/// Records when each stage began.
struct StageClock {
    stages: Mutex<Vec<(String, Instant)>>,
}

impl Progress for StageClock {
    fn stage(&self, name: &str, _: u64) {
        if let Ok(mut s) = self.stages.lock() {
            s.push((name.to_string(), Instant::now()));
        }
    }
    fn advance(&self, _: u64) {}
}

/// One run: wall seconds, peak resident MiB (if known) and (stage, seconds) in order.
struct Run {
    seconds: f64,
    peak_mib: Option<f64>,
    stages: Vec<(String, f64)>,
}

fn run_once(mask: &tricast::volume::Mask, kind: FieldKind) -> Run {
    // Reset the peak resident set size so VmHWM shows this run's peak (Linux ≥ 4.0).
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let clock = StageClock {
        stages: Mutex::new(Vec::new()),
    };
    let t = Instant::now();
    let field = Field::from_mask_with(mask, kind, &clock);
    let end = Instant::now();
    let seconds = t.elapsed().as_secs_f64();
    drop(field);
    let peak_mib = reset.then(peak_resident_mib).flatten();
    let marks = clock.stages.into_inner().unwrap_or_default();
    let stages = marks
        .iter()
        .enumerate()
        .map(|(i, (name, start))| {
            let stop = marks.get(i + 1).map_or(end, |m| m.1);
            (name.clone(), (stop - *start).as_secs_f64())
        })
        .collect();
    Run {
        seconds,
        peak_mib,
        stages,
    }
}

/// `VmHWM` of this process in MiB.
fn peak_resident_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

pub fn run(args: PrepBenchArgs) -> Result<ExitCode> {
    let files: Vec<Option<PathBuf>> = if args.files.is_empty() {
        vec![None]
    } else {
        args.files.iter().cloned().map(Some).collect()
    };
    let kinds: Vec<FieldKind> = args
        .field
        .iter()
        .map(|f| match f.as_str() {
            "gray" => Ok(FieldKind::default()),
            "smooth" => Ok(FieldKind::Smooth {
                margin: DEFAULT_MARGIN,
            }),
            "binary" => Ok(FieldKind::Binary),
            other => Err(anyhow::anyhow!(
                "unknown field '{other}' (gray, smooth, binary)"
            )),
        })
        .collect::<Result<_>>()?;
    let runs = args.runs.max(1);
    println!(
        "| input | dims | surface voxels | field | median s | fastest s | peak RSS MiB | stages (median ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for file in &files {
        let path = input_path(file.as_deref())?;
        let strictest = FieldKind::Smooth {
            margin: DEFAULT_MARGIN,
        };
        let input = load_input(&path, &args.mask, strictest, false)?;
        let mask = &input.mask;
        let surface = tricast::field::memory::surface_voxels(mask);
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        for &kind in &kinds {
            let all: Vec<Run> = (0..runs).map(|_| run_once(mask, kind)).collect();
            let secs: Vec<f64> = all.iter().map(|r| r.seconds).collect();
            let fastest = secs.iter().copied().fold(f64::INFINITY, f64::min);
            let peak = all
                .iter()
                .filter_map(|r| r.peak_mib)
                .fold(None, |a: Option<f64>, p| Some(a.map_or(p, |a| a.max(p))));
            let stage_names: Vec<String> = all[0].stages.iter().map(|s| s.0.clone()).collect();
            let stages: Vec<String> = stage_names
                .iter()
                .enumerate()
                .map(|(i, n)| {
                    let ms = median(
                        all.iter()
                            .filter_map(|r| r.stages.get(i).map(|s| s.1 * 1e3))
                            .collect(),
                    );
                    format!("{n} {ms:.0}")
                })
                .collect();
            println!(
                "| {name} | {}×{}×{} | {surface} | {} | {:.3} | {:.3} | {} | {} |",
                mask.dims[0],
                mask.dims[1],
                mask.dims[2],
                kind.name(),
                median(secs),
                fastest,
                peak.map_or("—".to_string(), |p| format!("{p:.0}")),
                stages.join(", ")
            );
        }
        if args.solver {
            solver_report(&name, mask);
        }
        if let Some(n) = args.edit {
            edit_report(&name, mask, input.labels.as_ref(), &kinds, n, runs)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The live-edit table: per field, the median times of `runs` edits of an `n`³ box: inverted
/// (inside ↔ outside), or with labels painted with the label most of the box holds (the next
/// edit puts the box back).
fn edit_report(
    name: &str,
    mask: &tricast::volume::Mask,
    labels: Option<&tricast::field::FieldLabels>,
    kinds: &[FieldKind],
    n: usize,
    runs: usize,
) -> Result<()> {
    use tricast::progress::NoProgress;
    use tricast::render::{CameraRequest, RenderSettings, Renderer};
    use tricast::scene::{Backend, Scene, SceneOptions};
    let Some((lo, hi)) = mask.inside_bounds() else {
        anyhow::bail!("{name}: the mask is empty: nothing to edit");
    };
    let size = [0, 1, 2].map(|a| n.min(mask.dims[a]));
    let origin = [0, 1, 2].map(|a| {
        ((lo[a] + hi[a]) / 2)
            .saturating_sub(size[a] / 2)
            .min(mask.dims[a] - size[a])
    });
    println!();
    // With labels: the box's label values, and the box painted with its commonest label.
    let painted = labels.map(|l| {
        let old = box_labels_of(l, origin, size);
        let mut counts = std::collections::BTreeMap::new();
        for &v in old.iter().filter(|&&v| v != 0) {
            *counts.entry(v).or_insert(0usize) += 1;
        }
        let common = counts.iter().max_by_key(|e| *e.1).map_or(0, |e| *e.0);
        (
            old.iter().map(|_| common).collect::<Vec<i64>>(),
            old,
            common,
        )
    });
    let how = match &painted {
        Some((_, _, v)) => format!("painted label {v}"),
        None => "inverted".into(),
    };
    println!(
        "{name}: live edits of the {}×{}×{} box at ({}, {}, {}), {how}, GPU scene, 300×300 frame",
        size[0], size[1], size[2], origin[0], origin[1], origin[2]
    );
    println!("| field | field update ms | renderer update ms | next frame ms | total ms | recomputed voxels |");
    println!("|---|---|---|---|---|---|");
    for &kind in kinds {
        let mut opts = SceneOptions::new(kind, Backend::Gpu);
        opts.editable = true;
        let mut scene = Scene::from_mask(mask.clone(), labels.cloned(), &opts, &NoProgress)?;
        let cam = scene
            .camera(&CameraRequest::default(), 1.0)
            .map_err(anyhow::Error::msg)?;
        let settings = RenderSettings::new(300, 300, cam);
        scene.render(&settings)?;
        let mut box_values = box_values_of(mask, origin, size);
        let (mut field_ms, mut renderer_ms, mut frame_ms, mut voxels) = (vec![], vec![], vec![], 0);
        for run in 0..runs {
            let report = match &painted {
                Some((paint, old, _)) => {
                    let values = if run % 2 == 0 { paint } else { old };
                    scene.update_labels(origin, size, values, &NoProgress)?
                }
                None => scene.update_region(origin, size, &box_values, &NoProgress)?,
            };
            let t = Instant::now();
            scene.render(&settings)?;
            frame_ms.push(t.elapsed().as_secs_f64() * 1e3);
            field_ms.push(report.field_seconds * 1e3);
            renderer_ms.push(report.renderer_seconds * 1e3);
            let r = report.recomputed;
            voxels = (0..3).map(|a| r.hi[a] - r.lo[a]).product();
            // The next edit puts the box back.
            box_values.iter_mut().for_each(|v| *v = !*v);
        }
        let total: Vec<f64> = (0..runs)
            .map(|i| field_ms[i] + renderer_ms[i] + frame_ms[i])
            .collect();
        println!(
            "| {} | {:.0} | {:.0} | {:.0} | {:.0} | {voxels} |",
            kind.name(),
            median(field_ms),
            median(renderer_ms),
            median(frame_ms),
            median(total)
        );
    }
    if let Some(&kind) = kinds.iter().find(|k| matches!(k, FieldKind::Smooth { .. })) {
        // The union of a painted box is all inside.
        let values = match &painted {
            Some((paint, _, _)) => paint.iter().map(|&v| v != 0).collect(),
            None => box_values_of(mask, origin, size),
        };
        let (window, whole) = edit_difference(mask, kind, origin, size, &values);
        println!(
            "smooth edit against the edited mask preprocessed from scratch, near the surface (|f| < 1.5): largest difference {window:.4} voxel in the window solved again, {whole:.4} everywhere"
        );
    }
    Ok(())
}

/// The label values of the box (x fastest; 0 outside the selection).
fn box_labels_of(
    labels: &tricast::field::FieldLabels,
    origin: [usize; 3],
    size: [usize; 3],
) -> Vec<i64> {
    let mut v = Vec::with_capacity(size[0] * size[1] * size[2]);
    for k in 0..size[2] {
        for j in 0..size[1] {
            for i in 0..size[0] {
                let index = labels.map.get(origin[0] + i, origin[1] + j, origin[2] + k);
                v.push(labels.map.value_of(index));
            }
        }
    }
    v
}

/// The box's values inverted.
fn box_values_of(mask: &tricast::volume::Mask, origin: [usize; 3], size: [usize; 3]) -> Vec<bool> {
    let mut v = Vec::with_capacity(size[0] * size[1] * size[2]);
    for k in 0..size[2] {
        for j in 0..size[1] {
            for i in 0..size[0] {
                v.push(!mask.get(origin[0] + i, origin[1] + j, origin[2] + k));
            }
        }
    }
    v
}

/// One live edit of the field (the box's new `values`, x fastest) against the edited mask
/// preprocessed from scratch: the largest difference near the surface in the window solved
/// again and everywhere.
fn edit_difference(
    mask: &tricast::volume::Mask,
    kind: FieldKind,
    origin: [usize; 3],
    size: [usize; 3],
    values: &[bool],
) -> (f64, f64) {
    use tricast::field::edit::VoxelBox;
    use tricast::field::{pad_mask, Field, PAD};
    let edited = tricast::volume::Mask::from_fn(mask.dims, mask.affine, |i, j, k| {
        let p = [i, j, k];
        if (0..3).all(|a| p[a] >= origin[a] && p[a] < origin[a] + size[a]) {
            let l = [0, 1, 2].map(|a| p[a] - origin[a]);
            values[l[0] + size[0] * (l[1] + size[1] * l[2])]
        } else {
            mask.get(i, j, k)
        }
    });
    let mut field = Field::from_mask(mask, kind);
    let changed = VoxelBox {
        lo: origin.map(|x| x + PAD),
        hi: [0, 1, 2].map(|a| origin[a] + size[a] + PAD),
    };
    let window = field
        .update_region(
            &pad_mask(&edited, PAD),
            changed,
            &tricast::progress::NoProgress,
        )
        .unwrap_or(changed);
    let fresh = Field::from_mask(&edited, kind);
    let whole = VoxelBox {
        lo: [0; 3],
        hi: field.dims,
    };
    (
        field.surface_difference_in(&fresh, &window),
        field.surface_difference_in(&fresh, &whole),
    )
}

/// The smooth field's solver report of one run on `mask` (padded as `Field` pads it).
fn solver_report(name: &str, mask: &tricast::volume::Mask) {
    let padded = tricast::field::pad_mask(mask, tricast::field::PAD);
    let opts = tricast::field::smooth::SmoothOptions::default();
    let (_, r) = tricast::field::smooth::smooth_field_report(&padded, &opts);
    println!();
    println!(
        "{name}: {} unknowns, {} with the rim; setup {:.0} ms, solves {:.0} ms, boundary values {:.0} ms, total {:.0} ms",
        r.band_voxels,
        r.region_voxels,
        r.setup_seconds * 1e3,
        r.solve_seconds * 1e3,
        r.boundary_seconds * 1e3,
        r.seconds * 1e3
    );
    println!("| solve | iterations | expansions | operator applications | ms | at bound | volume error % | shift |");
    println!("|---|---|---|---|---|---|---|---|");
    for (i, rr) in r.rounds.iter().enumerate() {
        println!(
            "| {} | {} | {} | {} | {:.0} | {} | {:+.3} | {:+.4} |",
            i + 1,
            rr.iterations,
            rr.expansions,
            rr.matvecs,
            rr.seconds * 1e3,
            rr.active,
            100.0 * (rr.volume - r.target_volume) / r.target_volume.max(1.0),
            rr.shift
        );
    }
    println!();
}
