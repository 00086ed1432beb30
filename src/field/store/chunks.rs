//! Reading a store's Zarr arrays chunk by chunk, in parallel: a grid whole or a box of it, and
//! the stored blocks' values, all or some of them. Every chunk must be there and of its size.

use super::arrays::chunk_shape;
use super::ENTRY_CHUNK;
use crate::field::block_grid::BLOCK_VOXELS;
use crate::progress::Progress;
use rayon::prelude::*;
use std::sync::Arc;
use zarrs::array::{Array, Element};
use zarrs::filesystem::FilesystemStore;

/// The array `name` (z y x) as a grid of `dims` (x y z, x fastest), its chunks in parallel; a
/// missing chunk or a shape other than `dims` is an error.
pub(super) fn read_grid<T: Element + Copy + Send + Sync + zarrs::array::ElementOwned>(
    store: &Arc<FilesystemStore>,
    name: &str,
    dims: [usize; 3],
    fill: T,
    progress: &dyn Progress,
) -> Result<Vec<T>, String> {
    read_grid_box(
        store,
        name,
        dims,
        GridBox {
            lo: [0; 3],
            hi: dims,
        },
        fill,
        progress,
    )
}

/// A box `lo .. hi` of voxels (x y z) of a grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct GridBox {
    pub(super) lo: [usize; 3],
    pub(super) hi: [usize; 3],
}

impl GridBox {
    pub(super) fn size(&self) -> [usize; 3] {
        std::array::from_fn(|a| self.hi[a].saturating_sub(self.lo[a]))
    }

    pub(super) fn voxels(&self) -> u64 {
        self.size().iter().map(|&n| n as u64).product()
    }

    /// The chunks (z y x) of a grid's chunks of shape `c` (z y x) that the box meets, along
    /// each axis (x y z).
    fn chunk_ranges(&self, c: [usize; 3]) -> [std::ops::Range<usize>; 3] {
        std::array::from_fn(|a| {
            if self.voxels() == 0 {
                0..0
            } else {
                self.lo[a] / c[2 - a]..self.hi[a].div_ceil(c[2 - a])
            }
        })
    }

    /// How many chunks of shape `c` it meets.
    pub(super) fn chunks(&self, c: [usize; 3]) -> u64 {
        self.chunk_ranges(c)
            .iter()
            .map(|r| r.len() as u64)
            .product()
    }
}

/// The box `b` of the array `name` (z y x) of a grid of `dims` (x y z), x fastest, reading only
/// the chunks it meets (one z-row of chunks per task); a missing chunk or a shape other than
/// `dims` is an error.
pub(super) fn read_grid_box<T: Element + Copy + Send + Sync + zarrs::array::ElementOwned>(
    store: &Arc<FilesystemStore>,
    name: &str,
    dims: [usize; 3],
    b: GridBox,
    fill: T,
    progress: &dyn Progress,
) -> Result<Vec<T>, String> {
    let array = Array::open(store.clone(), name).map_err(|e| format!("{name}: {e}"))?;
    let want = [dims[2], dims[1], dims[0]].map(|d| d as u64);
    if array.shape() != want {
        return Err(format!(
            "{name} has the shape {:?}, not {want:?}",
            array.shape()
        ));
    }
    let c = chunk_shape(dims);
    let [bx, by, bz] = b.size();
    let mut out = vec![fill; bx * by * bz];
    let [xs, ys, zs] = b.chunk_ranges(c);
    // The output's z-slabs, one per z-row of chunks: (chunk z, first z, the slab).
    let mut slabs: Vec<(usize, usize, &mut [T])> = Vec::new();
    let mut rest = &mut out[..];
    for cz in zs {
        let z0 = (cz * c[0]).max(b.lo[2]);
        let z1 = ((cz + 1) * c[0]).min(b.hi[2]);
        let (slab, r) = std::mem::take(&mut rest).split_at_mut((z1 - z0) * bx * by);
        rest = r;
        slabs.push((cz, z0, slab));
    }
    slabs.into_par_iter().try_for_each(|(cz, z0, slab)| {
        let nz = slab.len() / (bx * by).max(1);
        for cy in ys.clone() {
            for cx in xs.clone() {
                if progress.cancelled() {
                    return Err("cancelled".to_string());
                }
                let idx = [cz as u64, cy as u64, cx as u64];
                let data: Vec<T> = array
                    .retrieve_chunk_if_exists(&idx)
                    .map_err(|e| format!("{name} chunk {idx:?}: {e}"))?
                    .ok_or_else(|| format!("{name} chunk {idx:?} is missing"))?;
                if data.len() != c[0] * c[1] * c[2] {
                    return Err(format!("{name} chunk {idx:?} has the wrong size"));
                }
                // The part of the chunk within the box (grid voxels).
                let x0 = (cx * c[2]).max(b.lo[0]);
                let x1 = ((cx + 1) * c[2]).min(b.hi[0]);
                let y0 = (cy * c[1]).max(b.lo[1]);
                let y1 = ((cy + 1) * c[1]).min(b.hi[1]);
                for z in z0..z0 + nz {
                    for y in y0..y1 {
                        let from =
                            ((z - cz * c[0]) * c[1] + (y - cy * c[1])) * c[2] + x0 - cx * c[2];
                        let at = x0 - b.lo[0] + bx * (y - b.lo[1] + by * (z - z0));
                        slab[at..at + (x1 - x0)].copy_from_slice(&data[from..from + (x1 - x0)]);
                    }
                }
                progress.advance(1);
            }
        }
        Ok(())
    })?;
    Ok(out)
}

/// `field/entries`: `n` stored blocks, or of them only the `kept` ones, in their order.
pub(super) fn read_entries(
    store: &Arc<FilesystemStore>,
    n: usize,
    kept: Option<&[bool]>,
    progress: &dyn Progress,
) -> Result<Vec<f32>, String> {
    let name = "/field/entries";
    let array = Array::open(store.clone(), name).map_err(|e| format!("{name}: {e}"))?;
    let b = crate::field::blocks::BLOCK as u64;
    if array.shape() != [n as u64, b, b, b] {
        return Err(format!(
            "{name} has the shape {:?} for {n} stored blocks",
            array.shape()
        ));
    }
    let chunk = |c: usize| -> Result<Vec<f32>, String> {
        if progress.cancelled() {
            return Err("cancelled".to_string());
        }
        let idx = [c as u64, 0, 0, 0];
        let data: Vec<f32> = array
            .retrieve_chunk_if_exists(&idx)
            .map_err(|e| format!("{name} chunk {idx:?}: {e}"))?
            .ok_or_else(|| format!("{name} chunk {idx:?} is missing"))?;
        if data.len() != ENTRY_CHUNK * BLOCK_VOXELS {
            return Err(format!("{name} chunk {idx:?} has the wrong size"));
        }
        progress.advance(1);
        Ok(data)
    };
    let Some(kept) = kept else {
        let mut out = vec![0f32; n * BLOCK_VOXELS];
        out.par_chunks_mut(ENTRY_CHUNK * BLOCK_VOXELS)
            .enumerate()
            .try_for_each(|(c, part)| {
                part.copy_from_slice(&chunk(c)?[..part.len()]);
                Ok::<(), String>(())
            })?;
        return Ok(out);
    };
    // Only the chunks that hold a kept block are read; each copies only those, into its part
    // of the values (allocated once: the kept blocks are all that is held).
    let per_chunk: Vec<usize> = kept
        .chunks(ENTRY_CHUNK)
        .map(|k| k.iter().filter(|&&k| k).count())
        .collect();
    let mut out = vec![0f32; per_chunk.iter().sum::<usize>() * BLOCK_VOXELS];
    let mut parts: Vec<&mut [f32]> = Vec::with_capacity(per_chunk.len());
    let mut rest = &mut out[..];
    for &count in &per_chunk {
        let (part, tail) = rest.split_at_mut(count * BLOCK_VOXELS);
        parts.push(part);
        rest = tail;
    }
    parts
        .into_par_iter()
        .zip(kept.par_chunks(ENTRY_CHUNK))
        .enumerate()
        .try_for_each(|(c, (part, keep))| {
            if part.is_empty() {
                progress.advance(1);
                return Ok(());
            }
            let data = chunk(c)?;
            let blocks = keep.iter().zip(data.chunks_exact(BLOCK_VOXELS));
            let kept_blocks = blocks.filter(|(&k, _)| k).map(|(_, block)| block);
            for (dst, block) in part.chunks_exact_mut(BLOCK_VOXELS).zip(kept_blocks) {
                dst.copy_from_slice(block);
            }
            Ok::<(), String>(())
        })?;
    Ok(out)
}
