//! `tricast mesh [FILE] -o OUT.{ply,stl,obj}`: a triangle mesh of the field's zero set (the
//! smooth field by default), in world coordinates of the file's affine.

use super::common::{input_path, load_input, make_field, FieldArgs, FieldChoice, Input, MaskArgs};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use tricast::field::{DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::mesh::{write_mesh, Mesh, MeshFormat};

#[derive(Debug, Clone, clap::Args)]
pub struct MeshArgs {
    /// Volume file or Zarr store; default: the bundled bunny.
    pub file: Option<PathBuf>,
    /// Output mesh: .ply (binary), .stl (binary) or .obj (replaced if it exists).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Which field's zero set.
    #[arg(long, value_enum, default_value_t = FieldChoice::Smooth)]
    pub field: FieldChoice,
    /// Times each triangle is split in four with the new vertices on the surface (0: the
    /// surface-nets mesh, one vertex per surface cell; each level: 4× the triangles, the flat
    /// triangles' distance to the surface ÷ 4).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub refine: u32,
    #[command(flatten)]
    pub mask: MaskArgs,
}

pub fn run(a: MeshArgs) -> Result<ExitCode> {
    MeshFormat::of(&a.output)?; // fail before the preprocessing
    let path = input_path(a.file.as_deref())?;
    let kind = FieldArgs {
        field: a.field,
        h_weight: DEFAULT_H_WEIGHT,
        h_offset: DEFAULT_H_OFFSET,
    }
    .kind()?;
    // (Its labels are not used: the mesh is of the selection's union.)
    let Input { mask, .. } = load_input(&path, &a.mask, kind, true)?;
    let field = make_field(mask, kind, &path, true)?;
    let t = Instant::now();
    let mut mesh = Mesh::from_field(&field);
    for _ in 0..a.refine {
        mesh = mesh.refined(&field);
    }
    let ms = t.elapsed().as_secs_f64() * 1e3;
    write_mesh(&a.output, &mesh)?;
    eprintln!(
        "wrote {}: {} vertices, {} triangles in {ms:.0} ms ({:.2} M triangles/s), enclosed volume {:.6e}",
        a.output.display(),
        mesh.positions.len(),
        mesh.triangles.len(),
        mesh.triangles.len() as f64 / ms.max(1e-3) / 1e3,
        mesh.volume()
    );
    Ok(ExitCode::SUCCESS)
}
