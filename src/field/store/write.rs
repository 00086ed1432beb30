//! Writing a store: under a temporary name beside the destination, chunks in parallel, the
//! header marked complete last, then renamed into place.

use super::arrays::{grid_chunks, per_voxel, write_entries, write_grid, EntryWriter};
use super::{
    block_dims, rows, Header, KindHeader, LabelsHeader, StoreError, ENTRY_CHUNK, FORMAT, VERSION,
};
use crate::field::block_grid::BLOCK_VOXELS;
use crate::field::blocks::BLOCK;
use crate::field::chunked::{self, ChunkBlocks, ChunkPlan, FieldTables};
use crate::field::{Field, FieldKind, FieldLabels, PAD};
use crate::progress::Progress;
use crate::volume::{Mask, MaskSource};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::data_type;
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

/// Whether an existing destination may be replaced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overwrite {
    /// Never: an existing destination is an error.
    Never,
    /// A tricast store (or an empty directory) in the way is replaced once the new one is
    /// complete; anything else is still an error.
    Store,
}

/// A store being written: [`StoreWriter::create`], the mask (and labels), then
/// [`StoreWriter::finish`] with the field. Dropped unfinished, it removes what it wrote.
pub struct StoreWriter {
    dest: PathBuf,
    tmp: PathBuf,
    store: Arc<FilesystemStore>,
    overwrite: Overwrite,
    source: String,
    mask: Option<MaskWritten>,
    labels: Option<LabelsHeader>,
    finished: bool,
}

/// A store whose field arrives chunk by chunk ([`StoreWriter::chunked`]); dropped
/// unfinished, it removes what it wrote.
pub struct ChunkedWriter {
    writer: StoreWriter,
    tables: FieldTables,
    entries: EntryWriter,
    kind: FieldKind,
}

impl ChunkedWriter {
    /// One chunk's blocks (checked: block indices on the grid, one value block per stored
    /// block, finite values). The blocks are numbered in the order they arrive.
    pub fn add(&mut self, c: &ChunkBlocks) -> Result<(), StoreError> {
        let n = c.index.len();
        let stored = c.stored.iter().filter(|&&s| s).count();
        let blocks = self.tables.slot.len();
        if c.constant.len() != n || c.stored.len() != n || c.values.len() != stored * BLOCK_VOXELS {
            return Err(StoreError::Io(format!(
                "a chunk of {n} blocks with {} constants, {} flags and {} values",
                c.constant.len(),
                c.stored.len(),
                c.values.len()
            )));
        }
        if let Some(b) = c.index.iter().find(|&&b| b >= blocks) {
            return Err(StoreError::Io(format!(
                "block {b} beyond the field's {blocks} blocks"
            )));
        }
        if c.constant.iter().any(|v| v.is_nan()) || c.values.iter().any(|v| v.is_nan()) {
            return Err(StoreError::Io("a chunk with NaN values".into()));
        }
        let entries = &mut self.entries;
        self.tables
            .add(c, |v| entries.push(v))
            .map_err(StoreError::Io)
    }

    /// The block tables and the header, then the store takes its name.
    pub fn finish(self, progress: &dyn Progress) -> Result<(), StoreError> {
        let ChunkedWriter {
            writer,
            tables,
            entries,
            kind,
        } = self;
        let written = (|| {
            if tables.stored == 0 {
                return Err("empty mask: no voxel is inside".to_string());
            }
            entries.finish(tables.stored)?;
            writer.write_tables(tables.dims, &tables.slot, &tables.constant, progress)?;
            let mask = writer.mask.as_ref().ok_or("a store needs its mask")?;
            let shift = glam::DMat4::from_translation(glam::DVec3::splat(-(PAD as f64)));
            let grid = FieldGrid {
                kind,
                dims: tables.dims,
                affine: mask.affine * shift,
                boundary_shifts: &[],
            };
            writer.write_header(&grid, tables.stored)
        })();
        writer.close(written, progress)
    }
}

/// What the header needs of a field besides its values.
struct FieldGrid<'a> {
    kind: FieldKind,
    dims: [usize; 3],
    affine: glam::DMat4,
    boundary_shifts: &'a [f64],
}

/// What the header needs of the mask.
struct MaskWritten {
    dims: [usize; 3],
    affine: glam::DMat4,
}

fn io(what: &str, path: &Path, e: impl std::fmt::Display) -> String {
    format!("{what} {}: {e}", path.display())
}

/// Why `dest` may not be written, if it may not.
fn check_destination(dest: &Path, overwrite: Overwrite) -> Result<(), StoreError> {
    if !dest.exists() {
        return Ok(());
    }
    let replaceable = super::is_store(dest)
        || (dest.is_dir() && std::fs::read_dir(dest).is_ok_and(|mut d| d.next().is_none()));
    match overwrite {
        Overwrite::Never => Err(StoreError::Exists(format!(
            "{} already exists; replacing it must be asked for (--force; overwrite=True in Python)",
            dest.display()
        ))),
        Overwrite::Store if !replaceable => Err(StoreError::Exists(format!(
            "{} exists and is not a tricast store: not replacing it",
            dest.display()
        ))),
        Overwrite::Store => Ok(()),
    }
}

impl StoreWriter {
    /// Start a store at `dest` made from the file `source`.
    pub fn create(
        dest: &Path,
        overwrite: Overwrite,
        source: &str,
    ) -> Result<StoreWriter, StoreError> {
        check_destination(dest, overwrite)?;
        StoreWriter::start(dest, overwrite, source).map_err(StoreError::Io)
    }

    fn start(dest: &Path, overwrite: Overwrite, source: &str) -> Result<StoreWriter, String> {
        let name = dest
            .file_name()
            .ok_or_else(|| format!("{}: not a name for a store", dest.display()))?
            .to_string_lossy()
            .into_owned();
        let parent = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !parent.is_dir() {
            return Err(format!("{}: no such directory", parent.display()));
        }
        let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if tmp.exists() {
            // This process's own leftover: never a complete store.
            std::fs::remove_dir_all(&tmp).map_err(|e| io("cannot remove", &tmp, e))?;
        }
        std::fs::create_dir(&tmp).map_err(|e| io("cannot create", &tmp, e))?;
        let store = FilesystemStore::new(&tmp)
            .map(Arc::new)
            .map_err(|e| io("cannot open", &tmp, e))?;
        let writer = StoreWriter {
            dest: dest.to_path_buf(),
            tmp,
            store,
            overwrite,
            source: source.to_string(),
            mask: None,
            labels: None,
            finished: false,
        };
        // The group first, marked incomplete: a reader that finds it says so.
        let mut attrs = serde_json::Map::new();
        attrs.insert(
            "tricast".into(),
            serde_json::json!({"format": FORMAT, "version": VERSION, "complete": false}),
        );
        writer.write_group(attrs)?;
        Ok(writer)
    }

    fn write_group(&self, attrs: serde_json::Map<String, serde_json::Value>) -> Result<(), String> {
        GroupBuilder::new()
            .attributes(attrs)
            .build(self.store.clone(), "/")
            .map_err(|e| format!("the store's group: {e}"))?
            .store_metadata()
            .map_err(|e| io("cannot write the group of", &self.tmp, e))
    }

    /// The mask (its own, unpadded grid), read box by box from `source`.
    pub fn mask(
        &mut self,
        source: &dyn MaskSource,
        progress: &dyn Progress,
    ) -> Result<(), StoreError> {
        let dims = source.dims();
        progress.stage("writing the mask", grid_chunks(dims));
        write_grid(
            &self.store,
            "/mask",
            dims,
            data_type::uint8(),
            0u8,
            |lo, hi| Ok(source.read_box(lo, hi)?.into_iter().map(u8::from).collect()),
            progress,
        )
        .map_err(|e| StoreError::of(progress, e))?;
        self.mask = Some(MaskWritten {
            dims,
            affine: source.affine(),
        });
        Ok(())
    }

    /// The labels' palette indices and colours (on the mask's grid).
    pub fn labels(
        &mut self,
        labels: &FieldLabels,
        progress: &dyn Progress,
    ) -> Result<(), StoreError> {
        let map = &labels.map;
        if labels.origin != [0; 3] || self.mask.as_ref().is_some_and(|m| m.dims != map.dims) {
            return Err(StoreError::of(
                progress,
                "the labels of a box of the mask (a share's) cannot be written as a store's"
                    .to_string(),
            ));
        }
        progress.stage("writing the labels", grid_chunks(map.dims));
        write_grid(
            &self.store,
            "/labels",
            map.dims,
            data_type::uint16(),
            0u16,
            per_voxel(map.dims, |v| map.index[v]),
            progress,
        )
        .map_err(|e| StoreError::of(progress, e))?;
        self.labels = Some(LabelsHeader {
            values: map.values.clone(),
            colours: labels.colours.clone(),
        });
        Ok(())
    }

    /// The field, then the header marked complete; then the store takes its name.
    pub fn finish(self, field: &Field, progress: &dyn Progress) -> Result<(), StoreError> {
        let written = self.check_grid(field.dims).and_then(|()| {
            let (slot, constant, entries) = field.values.parts();
            let stored = entries.len() / BLOCK_VOXELS;
            progress.stage(
                "writing the field",
                2 * grid_chunks(block_dims(field.dims)) + stored.div_ceil(ENTRY_CHUNK) as u64,
            );
            write_entries(&self.store, entries, progress)?;
            self.write_tables(field.dims, slot, constant, progress)?;
            let grid = FieldGrid {
                kind: field.kind,
                dims: field.dims,
                affine: field.affine,
                boundary_shifts: &field.boundary_shifts,
            };
            self.write_header(&grid, stored)
        });
        self.close(written, progress)
    }

    /// The field of `source` made chunk by chunk ([`chunked`]), each chunk's blocks written
    /// as it is done: only a chunk and the block tables are held. Then the header, as
    /// [`finish`](Self::finish).
    pub fn finish_chunked(
        self,
        source: &dyn MaskSource,
        plan: &ChunkPlan,
        kind: FieldKind,
        progress: &dyn Progress,
    ) -> Result<(), StoreError> {
        progress.stage("preprocessing by chunks", plan.count() as u64);
        let mut w = self.chunked(plan, kind)?;
        let mut failed = None;
        let run = chunked::for_each_chunk(source, plan, kind, progress, |c| {
            w.add(&c).map_err(|e| {
                let text = e.to_string();
                failed = Some(e);
                text
            })
        });
        match (run, failed) {
            (Ok(()), _) => w.finish(progress),
            (Err(_), Some(e)) => Err(e),
            (Err(chunked::ChunkError::Cancelled), None) => Err(StoreError::Cancelled),
            (Err(e), None) => Err(StoreError::Io(e.to_string())),
        }
    }

    /// The field to come chunk by chunk, from anywhere (another process, a Dask worker):
    /// [`ChunkedWriter::add`] each chunk's blocks of `plan`, then
    /// [`ChunkedWriter::finish`]. Needs the mask written first.
    pub fn chunked(self, plan: &ChunkPlan, kind: FieldKind) -> Result<ChunkedWriter, StoreError> {
        self.check_grid(plan.dims).map_err(StoreError::Io)?;
        let entries = EntryWriter::new(self.store.clone()).map_err(StoreError::Io)?;
        Ok(ChunkedWriter {
            tables: FieldTables::new(plan.dims),
            entries,
            kind,
            writer: self,
        })
    }

    /// The store renamed into place once `written`, or the error.
    fn close(
        mut self,
        written: Result<(), String>,
        progress: &dyn Progress,
    ) -> Result<(), StoreError> {
        written.map_err(|e| StoreError::of(progress, e))?;
        self.put_in_place()?;
        self.finished = true;
        Ok(())
    }

    /// A field grid of `dims` must be the written mask's, padded.
    fn check_grid(&self, dims: [usize; 3]) -> Result<(), String> {
        let Some(mask) = self.mask.as_ref() else {
            return Err("a store needs its mask before its field".into());
        };
        if mask.dims.map(|d| d + 2 * PAD) != dims {
            return Err(format!("a field of {dims:?} for a mask of {:?}", mask.dims));
        }
        Ok(())
    }

    fn write_tables(
        &self,
        dims: [usize; 3],
        slot: &[u32],
        constant: &[f32],
        progress: &dyn Progress,
    ) -> Result<(), String> {
        let bd = block_dims(dims);
        write_grid(
            &self.store,
            "/field/slot",
            bd,
            data_type::uint32(),
            u32::MAX,
            per_voxel(bd, |v| slot[v]),
            progress,
        )?;
        write_grid(
            &self.store,
            "/field/constant",
            bd,
            data_type::float32(),
            0f32,
            per_voxel(bd, |v| constant[v]),
            progress,
        )
    }

    /// The header of a field of `stored` blocks (written already), marked complete.
    fn write_header(&self, field: &FieldGrid, stored: usize) -> Result<(), String> {
        let Some(mask) = self.mask.as_ref() else {
            return Err("a store needs its mask before its field".into());
        };
        let header = Header {
            format: FORMAT.into(),
            version: VERSION,
            complete: true,
            field: KindHeader::from(field.kind),
            dims: field.dims,
            pad: PAD,
            block: BLOCK,
            affine: rows(&field.affine),
            mask_affine: rows(&mask.affine),
            boundary_shifts: field.boundary_shifts.to_vec(),
            stored_blocks: stored,
            labels: self.labels.clone(),
            source: self.source.clone(),
            written_by: format!("tricast {}", env!("CARGO_PKG_VERSION")),
        };
        let mut attrs = serde_json::Map::new();
        attrs.insert(
            "tricast".into(),
            serde_json::to_value(&header).map_err(|e| e.to_string())?,
        );
        self.write_group(attrs)
    }

    /// Rename the finished store to its destination, replacing what was asked to be replaced.
    fn put_in_place(&self) -> Result<(), StoreError> {
        check_destination(&self.dest, self.overwrite)?;
        let fail = |what: &str, p: &Path, e: std::io::Error| StoreError::Io(io(what, p, e));
        if !self.dest.exists() {
            return std::fs::rename(&self.tmp, &self.dest)
                .map_err(|e| fail("cannot move the store to", &self.dest, e));
        }
        let old = self.tmp.with_extension("old");
        std::fs::rename(&self.dest, &old).map_err(|e| fail("cannot move aside", &self.dest, e))?;
        if let Err(e) = std::fs::rename(&self.tmp, &self.dest) {
            // Put the old store back.
            let _ = std::fs::rename(&old, &self.dest);
            return Err(fail("cannot move the store to", &self.dest, e));
        }
        std::fs::remove_dir_all(&old).map_err(|e| fail("cannot remove the replaced", &old, e))
    }
}

impl Drop for StoreWriter {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Write `field` (with the mask it was made from and its labels) as a store at `dest`.
pub fn write(
    dest: &Path,
    field: &Field,
    mask: &Mask,
    labels: Option<&FieldLabels>,
    source: &str,
    overwrite: Overwrite,
    progress: &dyn Progress,
) -> Result<(), StoreError> {
    let mut w = StoreWriter::create(dest, overwrite, source)?;
    w.mask(mask, progress)?;
    if let Some(l) = labels {
        w.labels(l, progress)?;
    }
    w.finish(field, progress)
}
