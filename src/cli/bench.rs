//! `tricast bench` (being written).
use anyhow::Result;
use std::process::ExitCode;
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {}
pub fn run(_a: BenchArgs) -> Result<ExitCode> {
    anyhow::bail!("not yet")
}
