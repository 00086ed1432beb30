//! `tricast mesh [FILE] -o OUT.{ply,stl,obj}`: a triangle mesh of the field's zero set (the
//! smooth field by default), in world coordinates of the file's affine; with `--each-label`,
//! one per label, sharing their vertices where labels touch.

use super::common::{input_path, load_field, load_input, FieldArgs, FieldChoice, MaskArgs};
use super::render::ClipArgs;
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use tricast::field::{store, FieldKind, FieldLabels, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::mesh::{
    check_label_meshes_fit, label_mesh_path, label_meshes, write_mesh, DecimateTo, Mesh,
    MeshFormat, EACH_LABEL_NOT_CLIPPED, EACH_LABEL_NOT_DECIMATED,
};
use tricast::volume::Mask;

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
    #[arg(long, default_value_t = tricast::mesh::DEFAULT_REFINE, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub refine: u32,
    /// Simplify to at most this many triangles (meshoptimizer's edge collapses, keeping a
    /// subset of the vertices on the surface), unless `--max-error` stops it first.
    #[arg(long, value_name = "TRIANGLES")]
    pub decimate: Option<usize>,
    /// The largest deviation the simplification may introduce, in voxels (of the smallest
    /// spacing).
    #[arg(long, default_value_t = tricast::mesh::DEFAULT_MAX_ERROR_VOXELS, value_name = "VOXELS", requires = "decimate")]
    pub max_error: f64,
    /// A mesh per selected label instead of one of their union, each in OUT with `_VALUE`
    /// before its extension (`-o brain.ply`: brain_17.ply, brain_53.ply, …); where two labels
    /// touch, their meshes share the interface's vertices (the same positions in both files).
    /// Needs a label map: `--labels`, or a store made with labels.
    #[arg(long)]
    pub each_label: bool,
    /// Keep what the planes keep, closed by flat caps where they cut the inside (as `render`
    /// draws the cut faces).
    #[command(flatten)]
    pub clip: ClipArgs,
    #[command(flatten)]
    pub mask: MaskArgs,
}

pub fn run(a: MeshArgs) -> Result<ExitCode> {
    MeshFormat::of(&a.output)?; // fail before the preprocessing
    let decimate = a
        .decimate
        .map(|target| DecimateTo::new(target, a.max_error))
        .transpose()
        .map_err(|e| anyhow::anyhow!("--max-error: {e}"))?;
    let path = input_path(a.file.as_deref())?;
    let field_args = FieldArgs {
        field: a.field,
        h_weight: DEFAULT_H_WEIGHT,
        h_offset: DEFAULT_H_OFFSET,
    };
    let kind = field_args.kind()?;
    let planes = a.clip.planes()?;
    if a.each_label {
        if !planes.is_empty() {
            bail!("--each-label: {EACH_LABEL_NOT_CLIPPED}");
        }
        return each_label(&a, &path, kind, field_args.explicit());
    }
    // (Its labels are not used: the mesh is of the selection's union.)
    let field = load_field(&path, &a.mask, kind, field_args.explicit(), false, true)?.field;
    let t = Instant::now();
    let mut mesh = Mesh::from_field_clipped(&field, &planes, a.refine);
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let meshed = mesh.triangles.len();
    if let Some(to) = decimate {
        let t = Instant::now();
        let (fewer, d) = mesh.decimated_to(to, &field.affine);
        let voxel = tricast::volume::smallest_spacing(&field.affine);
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

/// `--each-label`: the label map (of the file, or the store's), a field per label, a mesh per
/// label.
fn each_label(a: &MeshArgs, path: &Path, kind: FieldKind, explicit: bool) -> Result<ExitCode> {
    if a.decimate.is_some() {
        bail!("--each-label: {EACH_LABEL_NOT_DECIMATED}");
    }
    let (mask, labels, kind) = if store::is_store(path) {
        super::common::refuse_mask_options(path, &a.mask)?;
        let bars = super::progress::Bars::stderr();
        let stored = store::open_mask(path, &bars).map_err(anyhow::Error::msg)?;
        let kind = if explicit { kind } else { stored.stored_kind };
        (stored.mask, stored.labels, kind)
    } else {
        let input = load_input(path, &a.mask, kind, true)?;
        (input.mask, input.labels, kind)
    };
    let Some(FieldLabels { map, origin, .. }) = labels else {
        bail!(
            "{}: --each-label needs a label map: select labels with --labels (for instance --labels all)",
            path.display()
        );
    };
    debug_assert_eq!(origin, [0; 3], "the whole mask's labels");
    let Mask { affine, .. } = mask;
    check_label_meshes_fit(&map, kind).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let t = Instant::now();
    let bars = super::progress::Bars::stderr();
    let meshes = label_meshes(&map, affine, kind, a.refine, &bars)?;
    drop(bars);
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let triangles: usize = meshes.iter().map(|m| m.mesh.triangles.len()).sum();
    eprintln!(
        "meshed {} labels ({triangles} triangles, their fields included) in {ms:.0} ms",
        meshes.len()
    );
    for m in &meshes {
        let out = label_mesh_path(&a.output, m.value);
        write_mesh(&out, &m.mesh)?;
        eprintln!(
            "wrote {}: label {}, {} vertices, {} triangles, enclosed volume {:.6e}",
            out.display(),
            m.value,
            m.mesh.positions.len(),
            m.mesh.triangles.len(),
            m.mesh.volume()
        );
    }
    Ok(ExitCode::SUCCESS)
}
