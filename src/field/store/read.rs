//! Opening a store: the header checked, the memory checked before anything is allocated, the
//! chunks read in parallel, every value checked.

use super::arrays::{chunk_shape, grid_chunks};
use super::chunks::{read_entries, read_grid, read_grid_box, GridBox};
use super::{
    block_dims, check_layout, from_rows, Header, StoreError, Stored, ENTRY_CHUNK, FORMAT, VERSION,
};
use crate::field::block_grid::{BlockGrid, BLOCK_VOXELS, NO_SLOT};
use crate::field::share::{brick_dims_of, BrickShare};
use crate::field::{memory, Field, FieldKind, FieldLabels};
use crate::progress::Progress;
use crate::volume::{LabelMap, Mask};
use rayon::prelude::*;
use std::path::Path;
use std::sync::Arc;
use zarrs::filesystem::FilesystemStore;

/// What a store's header says, without reading its arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreInfo {
    pub kind: FieldKind,
    /// The mask's grid (x y z) and its index → world.
    pub dims: [usize; 3],
    pub affine: glam::DMat4,
    /// Label values (ascending palette order), empty without labels.
    pub labels: Vec<i64>,
    pub stored_blocks: usize,
    pub source: String,
    pub written_by: String,
}

/// The group's `attributes.tricast`, if `path` is a store directory (complete or not).
fn raw_header(path: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path.join("zarr.json")).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    let t = json.get("attributes")?.get("tricast")?.clone();
    (t.get("format")?.as_str()? == FORMAT).then_some(t)
}

/// Is `path` a tricast store (a directory whose Zarr group says so)?
pub fn is_store(path: &Path) -> bool {
    path.is_dir() && raw_header(path).is_some()
}

fn header(path: &Path) -> Result<Header, String> {
    let raw = raw_header(path).ok_or("not a tricast store (no zarr.json naming the format)")?;
    let version = raw.get("version").and_then(serde_json::Value::as_u64);
    if version != Some(u64::from(VERSION)) {
        return Err(format!(
            "a store of version {}; this tricast reads version {VERSION}",
            version.map_or("?".into(), |v| v.to_string())
        ));
    }
    if raw.get("complete").and_then(serde_json::Value::as_bool) != Some(true) {
        return Err("an incomplete store (its writing was interrupted)".into());
    }
    let h: Header = serde_json::from_value(raw).map_err(|e| format!("its header: {e}"))?;
    check_layout(&h)?;
    let d = h.dims;
    if d.iter().any(|&x| x <= 2 * h.pad)
        || d.iter()
            .try_fold(1u64, |a, &x| a.checked_mul(x as u64))
            .is_none_or(|n| n > 1 << 44)
    {
        return Err(format!("a grid of {d:?} voxels"));
    }
    let finite = |m: &[[f64; 4]; 4]| m.iter().flatten().all(|x| x.is_finite());
    if !finite(&h.affine)
        || !finite(&h.mask_affine)
        || h.boundary_shifts.iter().any(|x| !x.is_finite())
    {
        return Err("a header with numbers that are not finite".into());
    }
    if let Some(l) = &h.labels {
        let in_range = l.colours.iter().flatten().all(|c| (0.0..=1.0).contains(c));
        if l.values.len() != l.colours.len() || l.values.is_empty() || !in_range {
            return Err(format!(
                "a palette of {} labels and {} colours (each RGB in [0, 1])",
                l.values.len(),
                l.colours.len()
            ));
        }
    }
    Ok(h)
}

/// Name `path` in a message, as a missing store or a broken one.
fn named(path: &Path, e: String) -> StoreError {
    let message = format!("{}: {e}", path.display());
    if path.exists() {
        StoreError::Io(message)
    } else {
        StoreError::Missing(format!("{}: no such store", path.display()))
    }
}

/// The header of the store at `path`.
pub fn info(path: &Path) -> Result<StoreInfo, StoreError> {
    let h = header(path).map_err(|e| named(path, e))?;
    Ok(StoreInfo {
        kind: h.field.into(),
        dims: h.mask_dims(),
        affine: from_rows(&h.mask_affine),
        labels: h
            .labels
            .as_ref()
            .map_or(Vec::new(), |l| l.values[1..].to_vec()),
        stored_blocks: h.stored_blocks,
        source: h.source,
        written_by: h.written_by,
    })
}

/// Open the store at `path`; its mask too when `with_mask` (live edits).
pub fn open(path: &Path, with_mask: bool, progress: &dyn Progress) -> Result<Stored, StoreError> {
    let h = header(path).map_err(|e| named(path, e))?;
    let need = bytes_to_open(&h, Some(h.stored_blocks), with_mask, labels_box(&h, None));
    check_memory(path, need)?;
    read_arrays(path, &h, with_mask, None, progress).map_err(|e| e.named(path, progress))
}

/// What preprocessing a store's mask into another field kind needs: the mask and its labels,
/// without the stored field ([`open_mask`]).
#[derive(Debug, Clone)]
pub struct StoredMask {
    /// The mask on its own (unpadded) grid.
    pub mask: Mask,
    pub labels: Option<FieldLabels>,
    /// The kind of the field the store holds.
    pub stored_kind: FieldKind,
    /// The file the store was made from.
    pub source: String,
}

/// Open the mask and the labels of the store at `path`, not its field: for a field of another
/// kind, made from the mask again, the stored one would only take memory and time.
pub fn open_mask(path: &Path, progress: &dyn Progress) -> Result<StoredMask, StoreError> {
    let h = header(path).map_err(|e| named(path, e))?;
    let label_box = labels_box(&h, None);
    check_memory(path, bytes_to_open(&h, None, true, label_box))?;
    let read = || -> Result<StoredMask, ReadError> {
        let store = open_group(path)?;
        progress.stage(
            "reading the store's mask",
            grid_chunks(h.mask_dims()) + label_chunks(&h, label_box),
        );
        Ok(StoredMask {
            mask: read_mask(&store, &h, progress)?,
            labels: read_labels(&store, &h, label_box, progress)?,
            stored_kind: h.field.into(),
            source: h.source.clone(),
        })
    };
    read().map_err(|e| e.named(path, progress))
}

/// Refuse to open what `need` bytes would not fit.
fn check_memory(path: &Path, need: u64) -> Result<(), StoreError> {
    let available = memory::available_memory().map_err(StoreError::Io)?;
    memory::check_fits(need, available, "opening the store")
        .map_err(|e| StoreError::Memory(format!("{}: {e}", path.display())))
}

/// [`open`] for a renderer of one share of the field's bricks: slab `index` of `count`
/// ([`BrickShare::slab`], returned with the store), without the mask. Its field holds values
/// only in the blocks that renderer reads ([`BrickShare::reads_block`]); every other block
/// reads as its table's constant, which no ray of the share reads. Its labels are those of the
/// box its renderer reads ([`BrickShare::label_box`]; `FieldLabels::origin`).
pub fn open_share(
    path: &Path,
    index: usize,
    count: usize,
    progress: &dyn Progress,
) -> Result<(Stored, BrickShare), StoreError> {
    let h = header(path).map_err(|e| named(path, e))?;
    let share = BrickShare::slab(brick_dims_of(h.dims), index, count)
        .map_err(|e| StoreError::Io(format!("{}: {e}", path.display())))?;
    let stored = read_arrays(path, &h, false, Some(&share), progress)
        .map_err(|e| e.named(path, progress))?;
    Ok((stored, share))
}

/// What opening a store holds in memory: the field with `stored` blocks of values and its
/// block tables (`None`: no field), the mask when `with_mask`, and the labels of `labels` (a
/// box of the mask's grid).
fn bytes_to_open(h: &Header, stored: Option<usize>, with_mask: bool, labels: GridBox) -> u64 {
    let blocks: u64 = block_dims(h.dims).iter().map(|&b| b as u64).product();
    let mask_voxels: u64 = h.mask_dims().iter().map(|&d| d as u64).product();
    stored.map_or(0, |stored| {
        4 * (stored as u64) * BLOCK_VOXELS as u64 + 8 * blocks
    }) + if with_mask { mask_voxels } else { 0 }
        + if h.labels.is_some() {
            2 * labels.voxels()
        } else {
            0
        }
}

/// The box of the mask's grid whose labels opening the store reads: the whole grid, or the
/// box a renderer of `share` reads ([`BrickShare::label_box`]).
fn labels_box(h: &Header, share: Option<&BrickShare>) -> GridBox {
    let mask = h.mask_dims();
    match share {
        None => GridBox {
            lo: [0; 3],
            hi: mask,
        },
        Some(share) => {
            let (lo, hi) = share.label_box(h.dims);
            let to_mask =
                |v: [usize; 3]| std::array::from_fn(|a| v[a].saturating_sub(h.pad).min(mask[a]));
            GridBox {
                lo: to_mask(lo),
                hi: to_mask(hi),
            }
        }
    }
}

/// Why the arrays could not be read: more memory than there is, or anything else.
enum ReadError {
    Memory(String),
    Other(String),
}

impl ReadError {
    /// The store error of reading `path`.
    fn named(self, path: &Path, progress: &dyn Progress) -> StoreError {
        match self {
            ReadError::Memory(e) => StoreError::Memory(format!("{}: {e}", path.display())),
            ReadError::Other(e) => StoreError::of(progress, format!("{}: {e}", path.display())),
        }
    }
}

impl From<String> for ReadError {
    fn from(e: String) -> ReadError {
        ReadError::Other(e)
    }
}

impl From<&str> for ReadError {
    fn from(e: &str) -> ReadError {
        ReadError::Other(e.to_string())
    }
}

/// The store's arrays, the field's values only in the blocks `share`'s renderer reads with
/// a share.
fn read_arrays(
    path: &Path,
    h: &Header,
    with_mask: bool,
    share: Option<&BrickShare>,
    progress: &dyn Progress,
) -> Result<Stored, ReadError> {
    let label_box = labels_box(h, share);
    let store = open_group(path)?;
    let chunks = 2 * grid_chunks(block_dims(h.dims))
        + h.stored_blocks.div_ceil(ENTRY_CHUNK) as u64
        + if with_mask {
            grid_chunks(h.mask_dims())
        } else {
            0
        }
        + label_chunks(h, label_box);
    progress.stage("reading the store", chunks);
    let field = read_field(&store, h, with_mask, share, label_box, progress)?;
    let mask = if with_mask {
        Some(read_mask(&store, h, progress)?)
    } else {
        None
    };
    Ok(Stored {
        field,
        mask,
        labels: read_labels(&store, h, label_box, progress)?,
        source: h.source.clone(),
    })
}

/// The store's Zarr group on disk.
fn open_group(path: &Path) -> Result<Arc<FilesystemStore>, ReadError> {
    FilesystemStore::new(path)
        .map(Arc::new)
        .map_err(|e| format!("cannot open it: {e}").into())
}

/// The chunks of the labels' box `b` (none without labels).
fn label_chunks(h: &Header, b: GridBox) -> u64 {
    match h.labels {
        Some(_) => b.chunks(chunk_shape(h.mask_dims())),
        None => 0,
    }
}

/// The stored field, its values only in the blocks `share`'s renderer reads with a share; the
/// memory checked again once a share knows its blocks (`with_mask` and `label_box`: what else
/// the opening holds).
fn read_field(
    store: &Arc<FilesystemStore>,
    h: &Header,
    with_mask: bool,
    share: Option<&BrickShare>,
    label_box: GridBox,
    progress: &dyn Progress,
) -> Result<Field, ReadError> {
    let bd = block_dims(h.dims);
    let fits = |stored: usize| -> Result<(), ReadError> {
        let need = bytes_to_open(h, Some(stored), with_mask, label_box);
        memory::check_fits(need, memory::available_memory()?, "opening the store")
            .map_err(ReadError::Memory)
    };
    fits(if share.is_some() { 0 } else { h.stored_blocks })?;
    let mut slot: Vec<u32> = read_grid(store, "/field/slot", bd, NO_SLOT, progress)?;
    let constant: Vec<f32> = read_grid(store, "/field/constant", bd, 0.0, progress)?;
    let entries = match share {
        None => read_entries(store, h.stored_blocks, None, progress)?,
        Some(share) => {
            let kept =
                keep_read_blocks(&mut slot, bd, h.stored_blocks, share, brick_dims_of(h.dims))?;
            fits(kept.iter().filter(|&&k| k).count())?;
            read_entries(store, h.stored_blocks, Some(&kept), progress)?
        }
    };
    if constant.par_iter().any(|v| !v.is_finite()) || !entries_finite(h.dims, &slot, &entries) {
        return Err("field values that are not finite".into());
    }
    let values = BlockGrid::from_parts(h.dims, slot, constant, entries)
        .map_err(|e| format!("its block table: {e}"))?;
    Ok(Field {
        dims: h.dims,
        values,
        affine: from_rows(&h.affine),
        kind: h.field.into(),
        boundary_shifts: h.boundary_shifts.clone(),
    })
}

/// The store's mask, every value 0 or 1.
fn read_mask(
    store: &Arc<FilesystemStore>,
    h: &Header,
    progress: &dyn Progress,
) -> Result<Mask, ReadError> {
    let mask_dims = h.mask_dims();
    let inside: Vec<u8> = read_grid(store, "/mask", mask_dims, 0, progress)?;
    if inside.par_iter().any(|&v| v > 1) {
        return Err("a mask with values other than 0 and 1".into());
    }
    Ok(Mask {
        dims: mask_dims,
        inside: inside.into_par_iter().map(|v| v == 1).collect(),
        affine: from_rows(&h.mask_affine),
    })
}

/// The labels of the box `label_box` of the mask's grid (`None` without labels), every palette
/// index in range.
fn read_labels(
    store: &Arc<FilesystemStore>,
    h: &Header,
    label_box: GridBox,
    progress: &dyn Progress,
) -> Result<Option<FieldLabels>, ReadError> {
    let Some(l) = &h.labels else {
        return Ok(None);
    };
    let index: Vec<u16> = read_grid_box(store, "/labels", h.mask_dims(), label_box, 0, progress)?;
    let n = l.values.len();
    let mut counts = vec![0usize; n];
    for &i in &index {
        match counts.get_mut(i as usize) {
            Some(c) => *c += 1,
            None => return Err(format!("a palette index {i} of {n} labels").into()),
        }
    }
    let map = LabelMap {
        dims: label_box.size(),
        index,
        values: l.values.clone(),
        counts,
    };
    Ok(Some(FieldLabels::of_box(
        map,
        l.colours.clone(),
        label_box.lo,
    )?))
}

/// Keep in the block table `slot` (of `bd` blocks, naming `n` stored blocks) only the stored
/// blocks `share`'s renderer reads (on a grid of `bricks` bricks), numbered again in their
/// order; which of the `n` are kept.
fn keep_read_blocks(
    slot: &mut [u32],
    bd: [usize; 3],
    n: usize,
    share: &BrickShare,
    bricks: [usize; 3],
) -> Result<Vec<bool>, String> {
    let mut kept = vec![false; n];
    for (i, s) in slot.iter_mut().enumerate() {
        if *s == NO_SLOT {
            continue;
        }
        let b = [i % bd[0], (i / bd[0]) % bd[1], i / (bd[0] * bd[1])];
        let k = kept
            .get_mut(*s as usize)
            .ok_or_else(|| format!("its block table names block {s} of {n}"))?;
        if share.reads_block(bricks, b) {
            *k = true;
        } else {
            *s = NO_SLOT;
        }
    }
    let mut renumbered = vec![NO_SLOT; n];
    let kept_slots = renumbered.iter_mut().zip(&kept).filter(|(_, &k)| k);
    for (next, (r, _)) in kept_slots.enumerate() {
        *r = next as u32;
    }
    for s in slot.iter_mut().filter(|s| **s != NO_SLOT) {
        *s = renumbered[*s as usize];
    }
    Ok(kept)
}

/// Are the stored blocks' values on the grid finite? (Entries of a partial block beyond the
/// grid are unused, and may be anything.)
fn entries_finite(dims: [usize; 3], slot: &[u32], entries: &[f32]) -> bool {
    let bd = block_dims(dims);
    let b = crate::field::blocks::BLOCK;
    slot.par_iter().enumerate().all(|(i, &s)| {
        if s == NO_SLOT {
            return true;
        }
        let o = [i % bd[0], (i / bd[0]) % bd[1], i / (bd[0] * bd[1])].map(|c| c * b);
        let n: [usize; 3] = std::array::from_fn(|a| b.min(dims[a] - o[a]));
        let Some(block) = entries.get(s as usize * BLOCK_VOXELS..(s as usize + 1) * BLOCK_VOXELS)
        else {
            return true; // a slot beyond the entries: the block table's check reports it
        };
        (0..n[2]).all(|z| {
            (0..n[1]).all(|y| {
                block[b * (y + b * z)..][..n[0]]
                    .iter()
                    .all(|v| v.is_finite())
            })
        })
    })
}
