//! What a mesh is made of where the field drawn is not the whole answer: the field on screen, a
//! field of the union of a label map's labels (the visible ones, when some are translucent and
//! the field drawn holds only the opaque ones), or a mesh per label. The viewer's "save mesh"
//! and the scene's `mesh` both go through [`MeshSource::meshes`].

use super::{check_label_meshes_fit, label_meshes, DecimateTo, Decimation, Mesh, DEFAULT_REFINE};
use crate::field::{memory, Field, FieldKind};
use crate::progress::{Cancelled, Progress};
use crate::render::ClipPlane;
use crate::volume::LabelMap;
use glam::DMat4;
use std::sync::Arc;

/// How a mesh is made of its field.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshOptions {
    /// Times each triangle is split in four ([`Mesh::refined`]).
    pub refine: u32,
    /// What the clipping planes keep, capped where they cut the inside
    /// ([`Mesh::from_field_clipped`]).
    pub clip: Vec<ClipPlane>,
    /// Then simplified so.
    pub decimate: Option<DecimateTo>,
}

impl MeshOptions {
    /// Refined `refine` times, neither clipped nor simplified.
    pub fn refined(refine: u32) -> MeshOptions {
        MeshOptions {
            refine,
            ..MeshOptions::default()
        }
    }
}

impl Default for MeshOptions {
    fn default() -> Self {
        MeshOptions {
            refine: DEFAULT_REFINE,
            clip: Vec::new(),
            decimate: None,
        }
    }
}

/// Why meshes per label are not clipped.
pub const EACH_LABEL_NOT_CLIPPED: &str =
    "meshes per label are not clipped: the whole labels are meshed, or clip the union";

/// Why meshes per label are not simplified.
pub const EACH_LABEL_NOT_DECIMATED: &str = "meshes per label are not decimated: simplified one by one, the meshes of touching labels would no longer share their vertices";

/// What to mesh.
pub enum MeshSource {
    /// A field made already.
    Field(Arc<Field>),
    /// A field of `kind` made of the union of `map`'s labels (`affine`: its index → world).
    Union {
        map: LabelMap,
        affine: DMat4,
        kind: FieldKind,
    },
    /// A mesh per label of `map`, touching labels sharing their interface's vertices.
    EachLabel {
        map: LabelMap,
        affine: DMat4,
        kind: FieldKind,
    },
}

/// Why no mesh was made.
#[derive(Debug, Clone, PartialEq)]
pub enum MeshError {
    /// The fields to make need more memory than the machine has (one line).
    Memory(String),
    /// The field has no surface.
    NoSurface,
    /// What was asked cannot be made (one line).
    Refused(String),
    Cancelled,
}

impl std::fmt::Display for MeshError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MeshError::Memory(why) => f.write_str(why),
            MeshError::NoSurface => f.write_str("nothing to mesh: the field has no surface"),
            MeshError::Refused(why) => f.write_str(why),
            MeshError::Cancelled => f.write_str("cancelled"),
        }
    }
}

impl From<Cancelled> for MeshError {
    fn from(_: Cancelled) -> Self {
        MeshError::Cancelled
    }
}

/// A mesh with the label it is of (`None`: a field's or a union's).
pub struct SourceMesh {
    pub value: Option<i64>,
    pub mesh: Mesh,
    /// What the simplification did, when one was asked for.
    pub decimation: Option<Decimation>,
}

impl MeshSource {
    /// The meshes as `opts` asks: one for a field or a union, one per label with a voxel for
    /// `EachLabel`. Errors when the fields to make do not fit in memory, when no mesh has a
    /// triangle, and for meshes per label to clip or simplify (simplified one by one, touching
    /// labels would no longer share their interface's vertices).
    pub fn meshes(
        &self,
        opts: &MeshOptions,
        progress: &dyn Progress,
    ) -> Result<Vec<SourceMesh>, MeshError> {
        if let MeshSource::EachLabel { .. } = self {
            if opts.decimate.is_some() {
                return Err(MeshError::Refused(EACH_LABEL_NOT_DECIMATED.to_string()));
            }
            if !opts.clip.is_empty() {
                return Err(MeshError::Refused(EACH_LABEL_NOT_CLIPPED.to_string()));
            }
        }
        let refine = opts.refine;
        let of_field = |field: &Field| {
            if field.inside_bounds_world().is_none() {
                return Err(MeshError::NoSurface);
            }
            progress.stage("meshing", 0);
            let mesh = Mesh::from_field_clipped(field, &opts.clip, refine);
            let (mesh, decimation) = match opts.decimate {
                Some(to) => {
                    progress.stage("simplifying", 0);
                    let (fewer, d) = mesh.decimated_to(to, &field.affine);
                    (fewer, Some(d))
                }
                None => (mesh, None),
            };
            Ok(vec![SourceMesh {
                value: None,
                mesh,
                decimation,
            }])
        };
        let meshes = match self {
            MeshSource::Field(field) => of_field(field)?,
            MeshSource::Union { map, affine, kind } => {
                memory::check_preprocessing(map.dims, 2, *kind, false, None)
                    .map_err(MeshError::Memory)?;
                of_field(&Field::from_owned_mask_with(
                    map.mask(*affine),
                    *kind,
                    progress,
                )?)?
            }
            MeshSource::EachLabel { map, affine, kind } => {
                check_label_meshes_fit(map, *kind).map_err(MeshError::Memory)?;
                label_meshes(map, *affine, *kind, refine, progress)?
                    .into_iter()
                    .map(|m| SourceMesh {
                        value: Some(m.value),
                        mesh: m.mesh,
                        decimation: None,
                    })
                    .collect()
            }
        };
        if meshes.iter().all(|m| m.mesh.triangles.is_empty()) {
            return Err(MeshError::NoSurface);
        }
        Ok(meshes)
    }
}
