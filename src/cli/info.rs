//! `tricast info FILE`.

use super::common::MaskArgs;
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tricast::field::{memory, store};
use tricast::volume::{self, format_runs, VolumeInfo};

#[derive(Debug, Clone, clap::Args)]
pub struct InfoArgs {
    /// Volume file or tricast store.
    pub file: PathBuf,
    #[command(flatten)]
    pub mask: MaskArgs,
}

pub fn run(a: InfoArgs) -> Result<ExitCode> {
    if store::is_store(&a.file) {
        let i = store::info(&a.file).map_err(anyhow::Error::msg)?;
        let [nx, ny, nz] = i.dims;
        let [sx, sy, sz] = volume::spacing_of(&i.affine);
        println!("store:      tricast store, {}", i.written_by);
        println!("field:      {} ({:?})", i.kind.name(), i.kind);
        println!("made from:  {}", i.source);
        println!("dims:       {nx}×{ny}×{nz}, spacing {sx:.4}×{sy:.4}×{sz:.4}");
        println!("blocks:     {} stored (8³ voxels each)", i.stored_blocks);
        if !i.labels.is_empty() {
            println!(
                "labels:     {} ({})",
                i.labels.len(),
                format_runs(&i.labels, 8)
            );
        }
        println!(
            "on disk:    {}",
            memory::human_bytes(super::preprocess::bytes_on_disk(&a.file))
        );
        return Ok(ExitCode::SUCCESS);
    }
    if volume::is_zarr(&a.file) {
        let levels = volume::zarr_levels(&a.file)?;
        println!(
            "levels:     {} (OME-Zarr; --level N picks one)",
            levels.len()
        );
        for (i, l) in levels.iter().enumerate() {
            let [sx, sy, sz] = volume::spacing_of(&l.affine);
            println!(
                "  {i}: {:<8} {}×{}×{}, spacing {sx:.4}×{sy:.4}×{sz:.4}",
                if l.path.is_empty() {
                    "(array)"
                } else {
                    &l.path
                },
                l.dims[0],
                l.dims[1],
                l.dims[2]
            );
        }
    }
    let vol = volume::load_options_with(
        &a.file,
        &a.mask.read_options(),
        |_, _| Ok(()),
        &tricast::progress::NoProgress,
    )?;
    let info = VolumeInfo::of(&vol, a.mask.rule()).to_string();
    print!("{info}");
    if !info.ends_with('\n') {
        println!();
    }
    // With --labels: what the selection holds, in the terms of the label list above.
    if let Some(set) = &a.mask.labels {
        let map = vol.label_map(set)?;
        let selected = &map.values[1..];
        println!(
            "selection:  --labels {}: {} label{} ({}), {} voxels inside",
            match set {
                volume::LabelSet::All => "all".to_string(),
                volume::LabelSet::List(l) => l
                    .iter()
                    .map(|v| v.to_string())
                    .collect::<Vec<_>>()
                    .join(","),
            },
            selected.len(),
            if selected.len() == 1 { "" } else { "s" },
            format_runs(selected, 8),
            map.index.len() - map.counts[0]
        );
    }
    Ok(ExitCode::SUCCESS)
}
