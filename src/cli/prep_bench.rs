//! `tricast bench-preprocess [FILES] --field gray,smooth --runs N`: the preprocessing
//! benchmark of BENCHMARKS.md. Per input and field, N runs of `Field::from_mask_with` on the
//! loaded mask; prints a table of the median and fastest wall time, the peak resident memory
//! of the process during the run (the mask included; Linux: `VmHWM` after resetting it
//! through `/proc/self/clear_refs`) and the median time of each stage.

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
        let mask = input.mask;
        let surface = tricast::field::memory::surface_voxels(&mask);
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        for &kind in &kinds {
            let all: Vec<Run> = (0..runs).map(|_| run_once(&mask, kind)).collect();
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
            solver_report(&name, &mask);
        }
    }
    Ok(ExitCode::SUCCESS)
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
