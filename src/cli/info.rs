//! `tricast info FILE`.

use super::common::MaskArgs;
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tricast::volume::{self, VolumeInfo};

#[derive(Debug, Clone, clap::Args)]
pub struct InfoArgs {
    /// Volume file.
    pub file: PathBuf,
    #[command(flatten)]
    pub mask: MaskArgs,
}

pub fn run(a: InfoArgs) -> Result<ExitCode> {
    let vol = volume::load(&a.file)?;
    print!("{}", VolumeInfo::of(&vol, a.mask.rule()));
    Ok(ExitCode::SUCCESS)
}
