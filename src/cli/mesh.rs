//! `tricast mesh [FILE] -o OUT.{ply,stl,obj}`: a triangle mesh of the field's zero set (the
//! smooth field by default), in world coordinates of the file's affine.

use super::common::{input_path, load_field, FieldArgs, FieldChoice, MaskArgs};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use tricast::field::{DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::mesh::{write_mesh, Mesh, MeshFormat};

#[derive(Debug, Clone, clap::Args)]
pub struct MeshArgs {
    /// Volume file, Zarr store or tricast store (`tricast preprocess`); default: the bundled
    /// bunny.
    pub file: Option<PathBuf>,
    /// Output mesh: .ply (binary), .stl (binary) or .obj (replaced if it exists).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Which field's zero set [default: smooth, or a store's own].
    #[arg(long, value_enum)]
    pub field: Option<FieldChoice>,
    /// Times each triangle is split in four with the new vertices on the surface (0: the
    /// surface-nets mesh, one vertex per surface cell; each level: 4× the triangles, the flat
    /// triangles' distance to the surface ÷ 4).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub refine: u32,
    /// Simplify to at most this many triangles (meshoptimizer's edge collapses, keeping a
    /// subset of the vertices on the surface), unless `--max-error` stops it first.
    #[arg(long, value_name = "TRIANGLES")]
    pub decimate: Option<usize>,
    /// The largest deviation the simplification may introduce, in voxels (of the smallest
    /// spacing).
    #[arg(long, default_value_t = 0.05, value_name = "VOXELS")]
    pub max_error: f64,
    #[command(flatten)]
    pub mask: MaskArgs,
}

pub fn run(a: MeshArgs) -> Result<ExitCode> {
    MeshFormat::of(&a.output)?; // fail before the preprocessing
    if !(a.max_error.is_finite() && a.max_error >= 0.0) {
        anyhow::bail!("--max-error must be a number ≥ 0, not {}", a.max_error);
    }
    let path = input_path(a.file.as_deref())?;
    let field_args = FieldArgs {
        field: a.field,
        h_weight: DEFAULT_H_WEIGHT,
        h_offset: DEFAULT_H_OFFSET,
    };
    let kind = field_args.kind()?;
    // (Its labels are not used: the mesh is of the selection's union.)
    let field = load_field(&path, &a.mask, kind, field_args.explicit(), false, true)?.field;
    let t = Instant::now();
    let mut mesh = Mesh::from_field(&field);
    for _ in 0..a.refine {
        mesh = mesh.refined(&field);
    }
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let meshed = mesh.triangles.len();
    if let Some(target) = a.decimate {
        let voxel = tricast::volume::spacing_of(&field.affine)
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        let t = Instant::now();
        let (fewer, d) = mesh.decimated(target, a.max_error * voxel);
        eprintln!(
            "decimated {} -> {} triangles in {:.0} ms, largest deviation {:.4} voxel",
            d.before,
            d.after,
            t.elapsed().as_secs_f64() * 1e3,
            d.error / voxel
        );
        mesh = fewer;
    }
    write_mesh(&a.output, &mesh)?;
    eprintln!(
        "wrote {}: {} vertices, {} triangles (meshed {meshed} in {ms:.0} ms, {:.2} M triangles/s), enclosed volume {:.6e}",
        a.output.display(),
        mesh.positions.len(),
        mesh.triangles.len(),
        meshed as f64 / ms.max(1e-3) / 1e3,
        mesh.volume()
    );
    Ok(ExitCode::SUCCESS)
}
