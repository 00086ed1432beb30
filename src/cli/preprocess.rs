//! `tricast preprocess [FILE] -o OUT`: the field written as a store (`field::store`), which
//! `render`, `view`, `compare`, `bench`, `mesh` and the Python package open without
//! preprocessing again.

use super::common::{input_path, load_input, make_field, FieldArgs, MaskArgs};
use anyhow::{anyhow, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use tricast::field::memory::human_bytes;
use tricast::field::store::{Overwrite, StoreWriter};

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
