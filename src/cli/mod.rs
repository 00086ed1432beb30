//! The `tricast` command line: one file per command, over the library.

mod accuracy;
mod allocator;
mod bench;
mod common;
mod compare;
mod devices;
mod figures;
mod info;
mod make_blob;
mod mesh;
mod prep_bench;
mod preprocess;
mod progress;
mod render;
mod view;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "tricast",
    version,
    about = "Smooth surfaces from binary voxel volumes by tricubic ray casting"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a volume to PNG (the bundled bunny when no file is given).
    Render(render::RenderArgs),
    /// Open the interactive viewer: orbit, fly, change the field and shading live.
    View(view::ViewArgs),
    /// Print what a volume file holds: dims, spacing, affine, values, labels, mask statistics.
    Info(info::InfoArgs),
    /// Normal and position error on voxelized analytic shapes, per filter, field and normals.
    Accuracy(accuracy::AccuracyArgs),
    /// Fit the h-term weight and offset on voxelized analytic shapes.
    Calibrate(accuracy::CalibrateArgs),
    /// Write the paper's comparisons as PNG close-ups.
    Figures(figures::FiguresArgs),
    /// Render with the GPU and the CPU reference and report how far apart they are.
    Compare(compare::CompareArgs),
    /// List the Vulkan devices.
    Devices,
    /// Time every mode per backend: a table like the paper's Table 1.
    Bench(bench::BenchArgs),
    /// Time the preprocessing (median of runs, peak memory, stages): BENCHMARKS.md's table.
    BenchPreprocess(prep_bench::PrepBenchArgs),
    /// Preprocess a volume into a store that every command opens without preprocessing again.
    Preprocess(preprocess::PreprocessArgs),
    /// Write a triangle mesh (.ply, .stl, .obj) of the surface (the smooth field by default).
    Mesh(mesh::MeshArgs),
    /// Write an N³ blobby test mask (for the preprocessing benchmarks).
    #[command(hide = true)]
    MakeBlob(make_blob::MakeBlobArgs),
}

pub fn main() -> ExitCode {
    // Argument errors as one line too (help and version print as usual).
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("invalid arguments");
            eprintln!(
                "tricast: error: {}",
                first.trim_start_matches("error: ").trim()
            );
            return ExitCode::from(2);
        }
    };
    if !matches!(cli.command, Command::View(_)) {
        allocator::keep_freed_memory();
    }
    let result = match cli.command {
        Command::Render(a) => render::run(a),
        Command::View(a) => view::run(a),
        Command::Info(a) => info::run(a),
        Command::Accuracy(a) => accuracy::run(a),
        Command::Calibrate(a) => accuracy::calibrate(a),
        Command::Figures(a) => figures::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Devices => devices::run(),
        Command::BenchPreprocess(a) => prep_bench::run(a),
        Command::MakeBlob(a) => make_blob::run(a),
        Command::Mesh(a) => mesh::run(a),
        Command::Preprocess(a) => preprocess::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // One line: the chain of causes.
            let msg: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("tricast: error: {}", msg.join(": "));
            ExitCode::from(2)
        }
    }
}
