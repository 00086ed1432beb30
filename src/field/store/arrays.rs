//! The store's Zarr arrays as the writer makes them: grids written chunk by chunk in parallel,
//! and the stored blocks' values, all at once or as they arrive.

use super::{ENTRY_CHUNK, GRID_CHUNK, ZSTD_LEVEL};
use crate::field::block_grid::BLOCK_VOXELS;
use crate::field::blocks::BLOCK;
use crate::progress::Progress;
use rayon::prelude::*;
use std::sync::Arc;
use zarrs::array::codec::api::{BytesToBytesCodecTraits, CodecOptions};
use zarrs::array::codec::ZstdCodec;
use zarrs::array::{data_type, ArrayBuilder, DataType, Element, FillValue};
use zarrs::filesystem::FilesystemStore;

/// The shape of a grid's chunks (z, y, x).
pub(super) fn chunk_shape(dims: [usize; 3]) -> [usize; 3] {
    [dims[2], dims[1], dims[0]].map(|d| d.clamp(1, GRID_CHUNK))
}

/// Chunks of a grid.
pub(super) fn grid_chunks(dims: [usize; 3]) -> u64 {
    let c = chunk_shape(dims);
    (dims[2].div_ceil(c[0]) * dims[1].div_ceil(c[1]) * dims[0].div_ceil(c[2])) as u64
}

pub(super) fn codec_options() -> CodecOptions {
    CodecOptions::default().with_store_empty_chunks(true)
}

fn zstd() -> Vec<Arc<dyn BytesToBytesCodecTraits>> {
    vec![Arc::new(ZstdCodec::new(ZSTD_LEVEL, false))]
}

/// The values of a box `lo .. hi` of a grid of `dims` (x fastest) from a value per voxel
/// index.
pub(super) fn per_voxel<T>(
    dims: [usize; 3],
    at: impl Fn(usize) -> T + Sync,
) -> impl Fn([usize; 3], [usize; 3]) -> Result<Vec<T>, String> + Sync {
    move |lo, hi| {
        let mut out = Vec::with_capacity((0..3).map(|a| hi[a] - lo[a]).product());
        for k in lo[2]..hi[2] {
            for j in lo[1]..hi[1] {
                let row = dims[0] * (j + dims[1] * k);
                out.extend((lo[0]..hi[0]).map(|i| at(row + i)));
            }
        }
        Ok(out)
    }
}

/// A grid of `dims` (x y z) as the array `name` (z y x), its chunks in parallel, each chunk's
/// values from `values(lo, hi)` (its box, x fastest).
pub(super) fn write_grid<T: Element + Copy + Send + Sync>(
    store: &Arc<FilesystemStore>,
    name: &str,
    dims: [usize; 3],
    dt: DataType,
    fill: T,
    values: impl Fn([usize; 3], [usize; 3]) -> Result<Vec<T>, String> + Sync,
    progress: &dyn Progress,
) -> Result<(), String>
where
    FillValue: From<T>,
{
    let c = chunk_shape(dims);
    let array = ArrayBuilder::new(
        vec![dims[2] as u64, dims[1] as u64, dims[0] as u64],
        c.map(|x| x as u64).to_vec(),
        dt,
        FillValue::from(fill),
    )
    .bytes_to_bytes_codecs(zstd())
    .dimension_names(Some(["z", "y", "x"]))
    .build(store.clone(), name)
    .map_err(|e| format!("{name}: {e}"))?;
    array
        .store_metadata()
        .map_err(|e| format!("cannot write {name}: {e}"))?;
    let grid = [0, 1, 2].map(|a| dims[2 - a].div_ceil(c[a]));
    let chunks: Vec<[usize; 3]> = (0..grid[0])
        .flat_map(|z| (0..grid[1]).flat_map(move |y| (0..grid[2]).map(move |x| [z, y, x])))
        .collect();
    let opts = codec_options();
    chunks.par_iter().try_for_each(|&[cz, cy, cx]| {
        if progress.cancelled() {
            return Err("cancelled".to_string());
        }
        let lo = [cx * c[2], cy * c[1], cz * c[0]];
        let hi: [usize; 3] = std::array::from_fn(|a| (lo[a] + c[2 - a]).min(dims[a]));
        let part = values(lo, hi)?;
        let w: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
        let mut data = vec![fill; c[0] * c[1] * c[2]];
        for z in 0..w[2] {
            for y in 0..w[1] {
                let src = w[0] * (y + w[1] * z);
                data[(z * c[1] + y) * c[2]..][..w[0]].copy_from_slice(&part[src..src + w[0]]);
            }
        }
        array
            .store_chunk_opt(&[cz as u64, cy as u64, cx as u64], &data[..], &opts)
            .map_err(|e| format!("cannot write {name}: {e}"))?;
        progress.advance(1);
        Ok(())
    })
}

/// `field/entries` written as the blocks arrive, [`ENTRY_CHUNK`] per chunk; its shape is
/// written at the end, when the number of blocks is known.
pub(super) struct EntryWriter {
    store: Arc<FilesystemStore>,
    array: zarrs::array::Array<FilesystemStore>,
    pending: Vec<f32>,
    next: u64,
}

const ENTRIES: &str = "/field/entries";

fn entries_array(
    store: &Arc<FilesystemStore>,
    n: usize,
) -> Result<zarrs::array::Array<FilesystemStore>, String> {
    ArrayBuilder::new(
        vec![n as u64, BLOCK as u64, BLOCK as u64, BLOCK as u64],
        vec![ENTRY_CHUNK as u64, BLOCK as u64, BLOCK as u64, BLOCK as u64],
        data_type::float32(),
        0f32,
    )
    .bytes_to_bytes_codecs(zstd())
    .dimension_names(Some(["block", "z", "y", "x"]))
    .build(store.clone(), ENTRIES)
    .map_err(|e| format!("{ENTRIES}: {e}"))
}

impl EntryWriter {
    pub(super) fn new(store: Arc<FilesystemStore>) -> Result<EntryWriter, String> {
        // The chunks' keys do not depend on the shape: any bound will do until the end.
        Ok(EntryWriter {
            array: entries_array(&store, u32::MAX as usize)?,
            store,
            pending: Vec::new(),
            next: 0,
        })
    }

    pub(super) fn push(&mut self, values: &[f32]) -> Result<(), String> {
        self.pending.extend_from_slice(values);
        let whole = ENTRY_CHUNK * BLOCK_VOXELS;
        while self.pending.len() >= whole {
            let rest = self.pending.split_off(whole);
            self.store_pending()?;
            self.pending = rest;
        }
        Ok(())
    }

    fn store_pending(&mut self) -> Result<(), String> {
        self.pending.resize(ENTRY_CHUNK * BLOCK_VOXELS, 0.0);
        self.array
            .store_chunk_opt(&[self.next, 0, 0, 0], &self.pending[..], &codec_options())
            .map_err(|e| format!("cannot write {ENTRIES}: {e}"))?;
        self.next += 1;
        Ok(())
    }

    /// The last partial chunk, then the shape of `n` blocks.
    pub(super) fn finish(mut self, n: usize) -> Result<(), String> {
        if !self.pending.is_empty() {
            self.store_pending()?;
        }
        entries_array(&self.store, n)?
            .store_metadata()
            .map_err(|e| format!("cannot write {ENTRIES}: {e}"))
    }
}

/// `field/entries`: the stored blocks, [`ENTRY_CHUNK`] per chunk, in parallel.
pub(super) fn write_entries(
    store: &Arc<FilesystemStore>,
    entries: &[f32],
    progress: &dyn Progress,
) -> Result<(), String> {
    let array = entries_array(store, entries.len() / BLOCK_VOXELS)?;
    array
        .store_metadata()
        .map_err(|e| format!("cannot write {ENTRIES}: {e}"))?;
    let opts = codec_options();
    entries
        .par_chunks(ENTRY_CHUNK * BLOCK_VOXELS)
        .enumerate()
        .try_for_each(|(c, part)| {
            if progress.cancelled() {
                return Err("cancelled".to_string());
            }
            let mut data = part.to_vec();
            data.resize(ENTRY_CHUNK * BLOCK_VOXELS, 0.0);
            array
                .store_chunk_opt(&[c as u64, 0, 0, 0], &data[..], &opts)
                .map_err(|e| format!("cannot write {ENTRIES}: {e}"))?;
            progress.advance(1);
            Ok(())
        })
}
