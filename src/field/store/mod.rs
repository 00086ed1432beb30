//! The field store (issue 13): a preprocessed field on disk, with the mask and the labels it was
//! made from, so that `render`, `view`, `compare`, `bench`, `mesh` and the Python `Scene` open
//! it without preprocessing again (`tricast preprocess IN -o OUT` writes one).
//!
//! # Format (version 1)
//! A Zarr v3 group (a directory; written with the `zarrs` crate, readable by any Zarr v3
//! library). Every array is C order with the axes z, y, x (as OME-Zarr stores images: NumPy's
//! `arr[z, y, x]`), zstd-compressed, and every chunk is written (a missing chunk is a broken
//! store, never a fill value).
//!
//! - the group's `attributes.tricast`: `format` = `"tricast-store"`, `version` = 1, `complete`
//!   (true once every array is written: it is written last), `field` (`{"kind": "smooth",
//!   "margin": m}`, `{"kind": "gray", "h_weight": w, "h_offset": o}` or `{"kind": "binary"}`),
//!   `dims` (the field's grid, x y z: the mask's plus [`PAD`] voxels on every side), `pad`,
//!   `block` (8), `affine` (field index → world, four rows of four), `mask_affine` (the
//!   same for the mask's grid), `boundary_shifts` (the smooth field's volume shift per solve,
//!   which a live edit takes again), `stored_blocks`, `labels` (`null`, or `values`: the label
//!   value of each palette index, index 0 standing for "outside", and `colours`: RGB in
//!   [0, 1] per palette index), `source` (the file it was made from) and `written_by`.
//! - `field/slot` (uint32, blocks z y x): per [`BLOCK`]³ block of the field, the row of
//!   `field/entries` that holds its values, or 2³² − 1 when it holds one value only;
//! - `field/constant` (float32, blocks z y x): that one value;
//! - `field/entries` (float32, `[stored_blocks, 8, 8, 8]`, each block z y x): the values of the
//!   blocks near the surface, in voxels (smallest spacing), negative inside — exactly the
//!   single-precision field the preprocessing made (`Field::values`);
//! - `mask` (uint8, the mask's grid z y x): 1 inside;
//! - `labels` (uint16, the mask's grid z y x; only with labels): the palette index per voxel.
//!
//! The GPU bricks are not stored: they are cut from the field when a scene opens (on
//! bunny_256 about a tenth of a second, against seconds for the smooth field).
//!
//! A store is written beside its destination under a temporary name and renamed into place
//! once complete; an existing store is replaced only when asked, and anything else in the
//! way never (`write`). Its field comes whole ([`StoreWriter::finish`]) or chunk by chunk
//! ([`StoreWriter::chunked`], `field::chunked`), from this process or from elsewhere (Dask).
//!
//! Files: `write` (the writer, the destination rules), `arrays` (the Zarr arrays as the
//! writer makes them: grids chunk by chunk, the stored blocks' values), `read` (opening, every
//! value checked) and `chunks` (reading the arrays chunk by chunk).

mod arrays;
mod chunks;
mod read;
mod write;

pub use read::{info, is_store, open, open_mask, open_share, StoreInfo, StoredMask};
pub use write::{write, ChunkedWriter, Overwrite, StoreWriter};

use super::blocks::BLOCK;
use super::{FieldKind, PAD};
use serde::{Deserialize, Serialize};

/// `attributes.tricast.format` of a store.
pub const FORMAT: &str = "tricast-store";
/// The version this tricast writes and reads.
pub const VERSION: u32 = 1;

/// Chunk edge of the grids (mask, labels) and of the block tables.
const GRID_CHUNK: usize = 64;
/// Stored blocks per chunk of `field/entries` (512 KiB of values).
const ENTRY_CHUNK: usize = 256;
/// zstd's level for every array: its default, fast both ways.
const ZSTD_LEVEL: i32 = 3;

/// Why a store could not be written or read; the message is one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StoreError {
    /// The destination is in the way: it exists and was not to be replaced.
    #[error("{0}")]
    Exists(String),
    /// No store (nor anything else) at the path.
    #[error("{0}")]
    Missing(String),
    /// The files could not be written or read, or they are not a complete, sound store.
    #[error("{0}")]
    Io(String),
    /// Opening it would need more memory than the machine has.
    #[error("{0}")]
    Memory(String),
    #[error("cancelled")]
    Cancelled,
}

impl StoreError {
    /// An error of the inner code, as cancellation or a broken file.
    fn of(progress: &dyn crate::progress::Progress, message: String) -> StoreError {
        if progress.cancelled() {
            StoreError::Cancelled
        } else {
            StoreError::Io(message)
        }
    }
}

/// What a store holds: the field, and what it was made from.
#[derive(Debug, Clone)]
pub struct Stored {
    pub field: super::Field,
    /// The mask on its own (unpadded) grid, when it was asked for ([`open`]).
    pub mask: Option<crate::volume::Mask>,
    pub labels: Option<super::FieldLabels>,
    /// The file the store was made from.
    pub source: String,
}

/// The field's kind as the header spells it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
enum KindHeader {
    Binary,
    Gray { h_weight: f64, h_offset: f64 },
    Smooth { margin: f64 },
}

impl From<FieldKind> for KindHeader {
    fn from(k: FieldKind) -> KindHeader {
        match k {
            FieldKind::Binary => KindHeader::Binary,
            FieldKind::Gray { h_weight, h_offset } => KindHeader::Gray { h_weight, h_offset },
            FieldKind::Smooth { margin } => KindHeader::Smooth { margin },
        }
    }
}

impl From<KindHeader> for FieldKind {
    fn from(k: KindHeader) -> FieldKind {
        match k {
            KindHeader::Binary => FieldKind::Binary,
            KindHeader::Gray { h_weight, h_offset } => FieldKind::Gray { h_weight, h_offset },
            KindHeader::Smooth { margin } => FieldKind::Smooth { margin },
        }
    }
}

/// The palette of a labelled store.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LabelsHeader {
    values: Vec<i64>,
    colours: Vec<[f64; 3]>,
}

/// `attributes.tricast` of the group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    format: String,
    version: u32,
    complete: bool,
    field: KindHeader,
    dims: [usize; 3],
    pad: usize,
    block: usize,
    affine: [[f64; 4]; 4],
    mask_affine: [[f64; 4]; 4],
    boundary_shifts: Vec<f64>,
    stored_blocks: usize,
    labels: Option<LabelsHeader>,
    source: String,
    written_by: String,
}

impl Header {
    /// The mask's grid (the field's without its padding).
    fn mask_dims(&self) -> [usize; 3] {
        self.dims.map(|d| d - 2 * self.pad)
    }
}

/// The rows of a matrix (glam stores columns).
fn rows(m: &glam::DMat4) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| m.row(r).to_array())
}

fn from_rows(r: &[[f64; 4]; 4]) -> glam::DMat4 {
    glam::DMat4::from_cols_array_2d(r).transpose()
}

/// Blocks along each axis of a field grid.
fn block_dims(dims: [usize; 3]) -> [usize; 3] {
    dims.map(|d| d.div_ceil(BLOCK))
}

/// Check the constants this version fixes.
fn check_layout(h: &Header) -> Result<(), String> {
    if h.block != BLOCK || h.pad != PAD {
        return Err(format!(
            "blocks of {} and padding {} (this tricast uses {BLOCK} and {PAD})",
            h.block, h.pad
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
