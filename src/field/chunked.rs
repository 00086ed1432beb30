//! Chunked preprocessing (issue 13): the field computed one chunk of the padded grid at a time,
//! each from the mask within a halo around it ([`MaskSource::read_box`]), so that besides the
//! result only a chunk and its halo are in memory, and the mask itself need never be whole (a
//! Zarr is read box by box). The halo covers everything a chunk's values depend on — the
//! distance up to its cap, the active blocks within the cap of a mixed block, the neighbour
//! count — so the gray and binary fields are bit for bit those of the whole mask, whatever the
//! chunking (tests). The smooth field couples the whole surface (its solve and its volume
//! matching) and is not chunked.
//!
//! Units: voxel indices of the padded grid (the mask's plus [`PAD`] on every side); chunks are
//! whole blocks of [`BLOCK`]³ voxels.

use super::block_grid::{BlockGrid, BLOCK_VOXELS, NO_SLOT};
use super::blocks::BLOCK;
use super::{distance_cap, Field, FieldKind, PAD};
use crate::progress::{Cancelled, Progress};
use crate::volume::{Mask, MaskSource};
use glam::{DMat4, DVec3};

/// Why a chunked preprocessing stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChunkError {
    /// The mask could not be read, or the output not written.
    #[error("{0}")]
    Input(String),
    #[error("cancelled")]
    Cancelled,
}

impl From<Cancelled> for ChunkError {
    fn from(_: Cancelled) -> Self {
        ChunkError::Cancelled
    }
}

/// A chunk's blocks, as the field store takes them.
pub struct ChunkBlocks {
    /// The field grid's block index (x fastest) of each block of the chunk.
    pub index: Vec<usize>,
    /// Per block: its constant (the value of its voxels when it holds one value).
    pub constant: Vec<f32>,
    /// Per block: whether it holds values of its own; their [`BLOCK_VOXELS`] values follow one
    /// another in `values`, in the order of `index`.
    pub stored: Vec<bool>,
    pub values: Vec<f32>,
}

/// How a padded grid is cut into chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkPlan {
    /// The padded grid.
    pub dims: [usize; 3],
    /// Chunk edge in voxels (a multiple of [`BLOCK`]).
    pub chunk: usize,
    /// Voxels of mask read beyond each side of a chunk (a multiple of [`BLOCK`]).
    pub halo: usize,
}

impl ChunkPlan {
    /// Chunks of at most `chunk` voxels (whole blocks, evened out over the grid) for a mask
    /// of `mask_dims` with index → world `affine`, for `kind`.
    pub fn new(
        mask_dims: [usize; 3],
        affine: &DMat4,
        kind: FieldKind,
        chunk: usize,
    ) -> Result<ChunkPlan, String> {
        if matches!(kind, FieldKind::Smooth { .. }) {
            return Err(
                "the smooth field is solved over the whole surface and is not chunked: preprocess it without --chunk, or chunk the gray or binary field"
                    .into(),
            );
        }
        if chunk == 0 {
            return Err("the chunk size must be at least one voxel".into());
        }
        // The distance reaches `cap` voxels; a block is active within ⌈cap⌉ of a mixed block,
        // which is decided by the voxels one beyond it: one block more than that reach.
        let probe = Mask {
            dims: [1; 3],
            inside: vec![false],
            affine: *affine,
        };
        let reach = match kind {
            FieldKind::Binary => 1,
            _ => distance_cap(&probe, 0.0).ceil() as usize,
        };
        let halo = BLOCK * (reach.div_ceil(BLOCK) + 1);
        // At most `chunk` voxels (whole blocks), evened out so that no axis ends in a sliver.
        let dims = mask_dims.map(|d| d + 2 * PAD);
        let even = |d: usize| d.div_ceil(d.div_ceil(chunk.div_ceil(BLOCK) * BLOCK).max(1));
        let edge = dims.iter().map(|&d| even(d)).max().unwrap_or(chunk);
        Ok(ChunkPlan {
            dims,
            chunk: edge.div_ceil(BLOCK) * BLOCK,
            halo,
        })
    }

    /// Chunks along each axis.
    pub fn grid(&self) -> [usize; 3] {
        self.dims.map(|d| d.div_ceil(self.chunk))
    }

    pub fn count(&self) -> usize {
        self.grid().iter().product()
    }

    /// The voxel box `lo .. hi` of chunk `c` (x fastest), clamped to the grid.
    pub fn chunk_box(&self, c: usize) -> ([usize; 3], [usize; 3]) {
        let g = self.grid();
        let at = [c % g[0], (c / g[0]) % g[1], c / (g[0] * g[1])];
        let lo: [usize; 3] = std::array::from_fn(|a| at[a] * self.chunk);
        let hi: [usize; 3] = std::array::from_fn(|a| (lo[a] + self.chunk).min(self.dims[a]));
        (lo, hi)
    }

    /// The largest box a chunk reads, in voxels.
    pub fn box_voxels(&self) -> usize {
        (0..3)
            .map(|a| (self.chunk + 2 * self.halo).min(self.dims[a]))
            .product()
    }
}

/// The padded mask in the box `lo .. hi` of the padded grid, read from `source` (the padding
/// is outside), with the affine of the box's first voxel.
fn padded_box(source: &dyn MaskSource, lo: [usize; 3], hi: [usize; 3]) -> Result<Mask, ChunkError> {
    let dims: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
    let md = source.dims();
    // The part of the box inside the mask, in mask coordinates.
    let mlo: [usize; 3] = std::array::from_fn(|a| lo[a].saturating_sub(PAD).min(md[a]));
    let mhi: [usize; 3] = std::array::from_fn(|a| hi[a].saturating_sub(PAD).min(md[a]));
    let mut inside = vec![false; dims.iter().product()];
    if (0..3).all(|a| mlo[a] < mhi[a]) {
        let part = source.read_box(mlo, mhi).map_err(ChunkError::Input)?;
        let w: [usize; 3] = std::array::from_fn(|a| mhi[a] - mlo[a]);
        // Mask voxel m is padded voxel m + PAD, box voxel m + PAD - lo.
        let off: [usize; 3] = std::array::from_fn(|a| mlo[a] + PAD - lo[a]);
        for k in 0..w[2] {
            for j in 0..w[1] {
                let src = w[0] * (j + w[1] * k);
                let dst = off[0] + dims[0] * (off[1] + j + dims[1] * (off[2] + k));
                inside[dst..dst + w[0]].copy_from_slice(&part[src..src + w[0]]);
            }
        }
    }
    let shift = DVec3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64) - DVec3::splat(PAD as f64);
    Ok(Mask {
        dims,
        inside,
        affine: source.affine() * DMat4::from_translation(shift),
    })
}

/// The field of chunk `c` of `plan`.
pub fn chunk_blocks(
    source: &dyn MaskSource,
    plan: &ChunkPlan,
    kind: FieldKind,
    c: usize,
    progress: &dyn Progress,
) -> Result<ChunkBlocks, ChunkError> {
    let (lo, hi) = plan.chunk_box(c);
    let blo: [usize; 3] = std::array::from_fn(|a| lo[a].saturating_sub(plan.halo));
    let bhi: [usize; 3] = std::array::from_fn(|a| (hi[a] + plan.halo).min(plan.dims[a]));
    let part = padded_box(source, blo, bhi)?;
    let field = Field::from_padded_mask_with(part, kind, progress)?;
    let (slot, constant, entries) = field.values.parts();
    let sub_bd = field.values.block_dims();
    let bd = plan.dims.map(|d| d.div_ceil(BLOCK));
    let mut out = ChunkBlocks {
        index: Vec::new(),
        constant: Vec::new(),
        stored: Vec::new(),
        values: Vec::new(),
    };
    let (b0, b1) = (lo.map(|v| v / BLOCK), hi.map(|v| v.div_ceil(BLOCK)));
    let o = blo.map(|v| v / BLOCK);
    for bz in b0[2]..b1[2] {
        for by in b0[1]..b1[1] {
            for bx in b0[0]..b1[0] {
                let local = (bx - o[0]) + sub_bd[0] * ((by - o[1]) + sub_bd[1] * (bz - o[2]));
                out.index.push(bx + bd[0] * (by + bd[1] * bz));
                out.constant.push(constant[local]);
                let s = slot[local];
                out.stored.push(s != NO_SLOT);
                if s != NO_SLOT {
                    let e = s as usize * BLOCK_VOXELS;
                    out.values.extend_from_slice(&entries[e..e + BLOCK_VOXELS]);
                }
            }
        }
    }
    Ok(out)
}

/// The block tables of a field assembled chunk by chunk; the stored blocks' values go
/// wherever the caller puts them, numbered in the order they arrive.
pub struct FieldTables {
    pub dims: [usize; 3],
    pub slot: Vec<u32>,
    pub constant: Vec<f32>,
    /// Stored blocks so far.
    pub stored: usize,
}

impl FieldTables {
    pub fn new(dims: [usize; 3]) -> FieldTables {
        let blocks = dims.map(|d| d.div_ceil(BLOCK)).iter().product();
        FieldTables {
            dims,
            slot: vec![NO_SLOT; blocks],
            constant: vec![0.0; blocks],
            stored: 0,
        }
    }

    /// Take a chunk's blocks into the tables; `put(values)` receives its stored blocks' values.
    pub fn add(
        &mut self,
        c: &ChunkBlocks,
        mut put: impl FnMut(&[f32]) -> Result<(), String>,
    ) -> Result<(), String> {
        for (n, &b) in c.index.iter().enumerate() {
            self.constant[b] = c.constant[n];
            if c.stored[n] {
                self.slot[b] = u32::try_from(self.stored)
                    .map_err(|_| "more than 2³² stored blocks".to_string())?;
                self.stored += 1;
            }
        }
        put(&c.values)
    }
}

/// Run every chunk of `plan` in order, handing each to `each` (a store writer, or the
/// assembly of a field in memory).
pub fn for_each_chunk(
    source: &dyn MaskSource,
    plan: &ChunkPlan,
    kind: FieldKind,
    progress: &dyn Progress,
    mut each: impl FnMut(ChunkBlocks) -> Result<(), String>,
) -> Result<(), ChunkError> {
    for warning in source.warnings() {
        progress.warn(&warning);
    }
    for c in 0..plan.count() {
        let blocks = chunk_blocks(source, plan, kind, c, &crate::progress::NoProgress)?;
        each(blocks).map_err(ChunkError::Input)?;
        crate::progress::check(progress)?;
        progress.advance(1);
    }
    Ok(())
}

/// The field of `source` made chunk by chunk, in memory (the reference the store's chunked
/// writing is checked against, and small inputs).
pub fn chunked_field(
    source: &dyn MaskSource,
    kind: FieldKind,
    chunk: usize,
    progress: &dyn Progress,
) -> Result<Field, ChunkError> {
    let plan =
        ChunkPlan::new(source.dims(), &source.affine(), kind, chunk).map_err(ChunkError::Input)?;
    progress.stage("preprocessing by chunks", plan.count() as u64);
    let mut tables = FieldTables::new(plan.dims);
    let mut entries = Vec::new();
    for_each_chunk(source, &plan, kind, progress, |c| {
        tables.add(&c, |v| {
            entries.extend_from_slice(v);
            Ok(())
        })
    })?;
    let values = BlockGrid::from_parts(plan.dims, tables.slot, tables.constant, entries)
        .map_err(ChunkError::Input)?;
    let shift = DMat4::from_translation(DVec3::splat(-(PAD as f64)));
    Ok(Field {
        dims: plan.dims,
        values,
        affine: source.affine() * shift,
        kind,
        boundary_shifts: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::NoProgress;

    /// An off-centre ellipsoid with a hole and a slab touching two faces of the grid.
    fn shape(dims: [usize; 3], spacing: [f64; 3]) -> Mask {
        let affine = DMat4::from_translation(DVec3::new(3.0, -2.0, 7.5))
            * DMat4::from_scale(DVec3::from_array(spacing));
        Mask::from_fn(dims, affine, |i, j, k| {
            let p = DVec3::new(i as f64 - 21.3, j as f64 - 17.8, k as f64 - 15.1);
            let e = (p / DVec3::new(15.0, 11.0, 9.0)).length_squared();
            let hole = (p - DVec3::new(4.0, 0.0, 0.0)).length() < 3.5;
            (e < 1.0 && !hole) || (i < 6 && k > 24)
        })
    }

    #[test]
    fn chunks_give_the_whole_masks_field_bit_for_bit() {
        for spacing in [[1.0, 1.0, 1.0], [0.8, 0.8, 2.0]] {
            let mask = shape([45, 37, 33], spacing);
            for kind in [FieldKind::default(), FieldKind::Binary] {
                let whole = Field::from_mask(&mask, kind);
                // One chunk, 8 and 27 chunks, chunks of one block, uneven last chunks.
                for chunk in [64, 24, 16, 8, 20] {
                    let f = chunked_field(&mask, kind, chunk, &NoProgress).unwrap();
                    assert_eq!(f.dims, whole.dims);
                    assert_eq!(f.affine, whole.affine);
                    assert_eq!(
                        f.values.to_dense(),
                        whole.values.to_dense(),
                        "{} field, spacing {spacing:?}, chunks of {chunk}",
                        kind.name()
                    );
                }
            }
        }
    }

    #[test]
    fn the_smooth_field_is_not_chunked() {
        let mask = shape([20, 20, 20], [1.0; 3]);
        let smooth = FieldKind::Smooth { margin: 0.03 };
        let e = chunked_field(&mask, smooth, 16, &NoProgress).err().unwrap();
        assert!(e.to_string().contains("not chunked"), "{e}");
    }
}
