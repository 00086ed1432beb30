use anyhow::Result;
use std::process::ExitCode;
#[derive(Debug, Clone, clap::Args)]
pub struct FiguresArgs {}
pub fn run(_a: FiguresArgs) -> Result<ExitCode> {
    Ok(ExitCode::SUCCESS)
}
