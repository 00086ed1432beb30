//! `tricast preprocess [FILE] -o OUT`: the field written as a store (`field::store`), which
//! `render`, `view`, `compare`, `bench`, `mesh` and the Python package open without
//! preprocessing again.

use super::common::{input_path, load_input, make_field, FieldArgs, MaskArgs};
use anyhow::{anyhow, bail, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use tricast::field::chunked::ChunkPlan;
use tricast::field::memory::{self, human_bytes};
use tricast::field::store::{Overwrite, StoreWriter};
use tricast::field::FieldKind;
use tricast::volume::{self, MaskSource, ZarrMask};

#[derive(Debug, Clone, clap::Args)]
pub struct PreprocessArgs {
    /// Volume file (.nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .npy, .raw/.json, Zarr); default:
    /// the bundled bunny.
    pub file: Option<PathBuf>,
    /// The store to write: a directory (a Zarr v3 group), by convention NAME.tricast.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace OUTPUT if it is a tricast store (anything else is never replaced).
    #[arg(long)]
    pub force: bool,
    /// Preprocess in chunks of N³ voxels (rounded up to whole 8³ blocks), each from the mask
    /// within a halo of it, written as it is done: the gray and binary fields are the same bit
    /// for bit, and a Zarr input is read box by box, never whole (big masks).
    #[arg(long, value_name = "N")]
    pub chunk: Option<usize>,
    #[command(flatten)]
    pub field: FieldArgs,
    #[command(flatten)]
    pub mask: MaskArgs,
}

/// Bytes of the files under `path`.
pub fn bytes_on_disk(path: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(path) else {
        return std::fs::metadata(path).map_or(0, |m| m.len());
    };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => bytes_on_disk(&e.path()),
            _ => e.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}

pub fn run(a: PreprocessArgs) -> Result<ExitCode> {
    let t = Instant::now();
    let path = input_path(a.file.as_deref())?;
    let kind = a.field.kind()?;
    let overwrite = if a.force {
        Overwrite::Store
    } else {
        Overwrite::Never
    };
    // The destination is checked before anything is read.
    let source = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut writer = StoreWriter::create(&a.output, overwrite, &source).map_err(|e| anyhow!(e))?;
    if let Some(chunk) = a.chunk {
        return run_chunked(&a, &path, kind, chunk, writer, t);
    }
    let input = load_input(&path, &a.mask, kind, true)?;
    let bars = super::progress::Bars::stderr();
    writer.mask(&input.mask, &bars).map_err(|e| anyhow!(e))?;
    if let Some(labels) = &input.labels {
        writer.labels(labels, &bars).map_err(|e| anyhow!(e))?;
    }
    drop(bars);
    let field = make_field(input.mask, kind, &path, true)?;
    let blocks = field.values.stored_blocks();
    let bars = super::progress::Bars::stderr();
    writer.finish(&field, &bars).map_err(|e| anyhow!(e))?;
    drop(bars);
    eprintln!(
        "wrote {}: the {} field, {blocks} stored blocks, {} on disk, in {:.0} ms",
        a.output.display(),
        kind.name(),
        human_bytes(bytes_on_disk(&a.output)),
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(ExitCode::SUCCESS)
}

/// `--chunk`: a Zarr is read box by box; any other file is read and masked first.
fn run_chunked(
    a: &PreprocessArgs,
    path: &Path,
    kind: FieldKind,
    chunk: usize,
    mut writer: StoreWriter,
    t: Instant,
) -> Result<ExitCode> {
    if a.mask.labels.is_some() || a.mask.colors.is_some() {
        bail!("--chunk preprocesses one mask (--label N or --threshold T); label maps are preprocessed whole (without --chunk)");
    }
    let loaded;
    let zarr;
    let source: &dyn MaskSource = if volume::is_zarr(path) {
        zarr = ZarrMask::open(path, &a.mask.read_options(), a.mask.rule())?;
        &zarr
    } else {
        loaded = load_input(path, &a.mask, kind, true)?.mask;
        &loaded
    };
    let plan = ChunkPlan::new(source.dims(), &source.affine(), kind, chunk)
        .map_err(|e| anyhow!("--chunk: {e}"))?;
    let working = plan.box_voxels() as u64 * CHUNK_BYTES_PER_VOXEL
        + 8 * plan
            .dims
            .map(|d| d.div_ceil(8) as u64)
            .iter()
            .product::<u64>();
    memory::check_fits(
        working,
        memory::available_memory().map_err(|e| anyhow!(e))?,
        "--chunk",
    )
    .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let bars = super::progress::Bars::stderr();
    writer.mask(source, &bars).map_err(|e| anyhow!(e))?;
    writer
        .finish_chunked(source, &plan, kind, &bars)
        .map_err(|e| anyhow!(e))?;
    drop(bars);
    eprintln!(
        "wrote {}: the {} field in {} chunks of {}³ voxels (halo {}), {} on disk, in {:.0} ms",
        a.output.display(),
        kind.name(),
        plan.count(),
        plan.chunk,
        plan.halo,
        human_bytes(bytes_on_disk(&a.output)),
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(ExitCode::SUCCESS)
}

/// Memory per voxel of a chunk and its halo while it is preprocessed: the mask box, the
/// padded mask, the box counts and the field's arrays (an upper bound; BENCHMARKS.md).
const CHUNK_BYTES_PER_VOXEL: u64 = 16;
