//! The brick pool: a field whose bricks exceed the device memory budget
//! ([`crate::gpu::DeviceInfo::memory_budget`], `--gpu-memory`) keeps every brick's values,
//! candidate bits and labels in host-visible store buffers, and on the device only a pool of as
//! many slots as the budget holds. The brick table is the page table: a stored brick's entry
//! holds its pool slot while it is resident and reads as an empty brick (skipped whole) while
//! it is not. Each pass that reads bricks then runs tile by tile (`tiles`), and before each tile
//! the bricks it needs and the pool lacks are copied in, over bricks it does not need; the
//! copies and table writes are recorded into the frame's command buffer, between barriers.

use super::tiles::{plan_tiles, screen_rect, Tile};
use crate::field::gpu_layout::{
    BrickLayout, LabelBricks, BRICK, BRICK_BITS_WORDS, BRICK_WORDS, EMPTY,
};
use crate::gpu::buffer::Buffer;
use crate::gpu::context::GpuContext;
use crate::render::RenderSettings;
use anyhow::{bail, Result};
use ash::vk;
use glam::{DMat4, DVec3};

/// A brick table entry of a stored brick that is not in the pool: an empty brick at chessboard
/// distance 0 (traversal steps over it alone, and no tile's rays reach it).
pub(super) const NOT_RESIDENT: u32 = EMPTY;
const NOT_HELD: u32 = u32::MAX;
/// Slots per store buffer: well within any device's largest allocation.
const STORE_CHUNK_BYTES: usize = 256 << 20;

/// A brick in the layout: where its table entry is and its slot in the store.
#[derive(Debug, Clone, Copy)]
struct StoredBrick {
    table_index: u32,
    slot: u32,
}

/// Where the pool's slots are on the device: the buffers the shaders bind.
pub(super) struct PoolTargets<'a> {
    pub(super) table: vk::Buffer,
    pub(super) values: &'a [Buffer],
    pub(super) cells: vk::Buffer,
    pub(super) labels: &'a [Buffer],
    /// The binding part of a pool slot and its slot within the part.
    pub(super) part_of: &'a dyn Fn(usize) -> (usize, usize),
}

pub(super) struct BrickPool {
    /// Pool slots on the device.
    pub(super) capacity: usize,
    stored: Vec<StoredBrick>,
    brick_dims: [usize; 3],
    /// Index space → world of the field (the bricks' boxes are in index space).
    affine: DMat4,
    store_values: Vec<Buffer>,
    store_cells: Buffer,
    store_labels: Vec<Buffer>,
    chunk_slots: usize,
    /// Label words per slot (0 without labels).
    label_words: usize,
    /// Per stored brick: its pool slot, or NOT_HELD.
    pool_slot: Vec<u32>,
    /// Per pool slot: the stored brick it holds, or NOT_HELD.
    held: Vec<u32>,
    /// Bricks [`BrickPool::forget`] let go of whose table entries still name a slot.
    forgotten: Vec<u32>,
    /// Where the search for a slot to reuse starts (slots are reused round the pool).
    cursor: usize,
    /// Per stored brick: the step that last needed it (a tile's bricks are not evicted for
    /// each other).
    needed_at: Vec<u64>,
    step: u64,
    /// Bricks copied into the pool over this pool's life (for the frame report).
    pub(super) copied: u64,
}

impl BrickPool {
    /// A pool of `capacity` slots over `layout`'s bricks (and their labels), kept whole in
    /// host-visible store buffers.
    pub(super) fn new(
        ctx: &GpuContext,
        layout: &BrickLayout,
        affine: DMat4,
        labels: Option<&LabelBricks>,
        capacity: usize,
    ) -> Result<BrickPool> {
        if capacity == 0 {
            bail!("the GPU memory budget holds no brick");
        }
        let stored: Vec<StoredBrick> = layout
            .table
            .iter()
            .enumerate()
            .filter(|(_, &e)| e & EMPTY == 0)
            .map(|(i, &e)| StoredBrick {
                table_index: i as u32,
                slot: e,
            })
            .collect();
        let chunk_slots = (STORE_CHUNK_BYTES / (4 * BRICK_WORDS)).max(1);
        let store = |name: &str, words: &[u32], per_slot: usize| -> Result<Vec<Buffer>> {
            words
                .chunks((chunk_slots * per_slot).max(1))
                .map(|c| {
                    Buffer::with_data(
                        ctx,
                        name,
                        bytemuck::cast_slice(c),
                        vk::BufferUsageFlags::TRANSFER_SRC,
                    )
                })
                .collect()
        };
        let store_values = store("brick store", &layout.values, BRICK_WORDS)?;
        let store_cells = Buffer::with_data(
            ctx,
            "brick cell store",
            bytemuck::cast_slice(&layout.cells),
            vk::BufferUsageFlags::TRANSFER_SRC,
        )?;
        let (store_labels, label_words) = match labels {
            Some(l) => (
                store("label store", &l.words, l.words_per_slot)?,
                l.words_per_slot,
            ),
            None => (Vec::new(), 0),
        };
        Ok(BrickPool {
            capacity,
            pool_slot: vec![NOT_HELD; stored.len()],
            needed_at: vec![0; stored.len()],
            stored,
            brick_dims: layout.brick_dims,
            affine,
            store_values,
            store_cells,
            store_labels,
            chunk_slots,
            label_words,
            held: vec![NOT_HELD; capacity],
            forgotten: Vec::new(),
            cursor: 0,
            step: 0,
            copied: 0,
        })
    }

    /// Bytes of the pool's slots on the device.
    pub(super) fn bytes(&self) -> usize {
        self.capacity * Self::slot_bytes(self.label_words) as usize
    }

    /// The brick table as the device starts with it: every stored brick not resident.
    pub(super) fn initial_table(layout: &BrickLayout) -> Vec<u32> {
        layout
            .table
            .iter()
            .map(|&e| if e & EMPTY == 0 { NOT_RESIDENT } else { e })
            .collect()
    }

    /// Bytes of device memory one pool slot takes: values, candidate bits and labels.
    pub(super) fn slot_bytes(label_words: usize) -> u64 {
        (4 * (BRICK_WORDS + BRICK_BITS_WORDS + label_words)) as u64
    }

    /// The tiles of `s`'s image (the rows it draws), each needing at most the pool's capacity of bricks.
    pub(super) fn plan(&self, s: &RenderSettings) -> Result<Vec<Tile>> {
        self.plan_over(&self.screen_rects(s), s.drawn_rect())
    }

    /// The pixels (x0, y0, x1, y1, exclusive) each stored brick covers in `s`'s image, `None`
    /// out of view.
    pub(super) fn screen_rects(&self, s: &RenderSettings) -> Vec<Option<[usize; 4]>> {
        let bd = self.brick_dims;
        self.stored
            .iter()
            .map(|b| {
                let i = b.table_index as usize;
                let o = [i % bd[0], (i / bd[0]) % bd[1], i / (bd[0] * bd[1])];
                // The brick's cells, a hundredth of a voxel more on each side.
                let lo = DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64) * BRICK as f64
                    - DVec3::splat(0.01);
                let hi = lo + DVec3::splat(BRICK as f64 + 0.02);
                let corners: [DVec3; 8] = std::array::from_fn(|c| {
                    let pick = |bit: usize, a: usize| if c & bit != 0 { hi[a] } else { lo[a] };
                    self.affine
                        .transform_point3(DVec3::new(pick(1, 0), pick(2, 1), pick(4, 2)))
                });
                screen_rect(&corners, s)
            })
            .collect()
    }

    /// The tiles of the pixels `root` (x0, y0, x1, y1, exclusive), the bricks' rectangles
    /// `rects` ([`BrickPool::screen_rects`]).
    pub(super) fn plan_over(
        &self,
        rects: &[Option<[usize; 4]>],
        root: [usize; 4],
    ) -> Result<Vec<Tile>> {
        plan_tiles(rects, root, self.capacity).map_err(|t| {
            anyhow::anyhow!(
                "the bricks seen through {}×{} pixels ({} of them, {:.1} MiB) exceed the GPU memory budget of {:.1} MiB for bricks ({} of them): raise --gpu-memory",
                t.rect[2] - t.rect[0],
                t.rect[3] - t.rect[1],
                t.bricks.len(),
                t.bricks.len() as f64 * Self::slot_bytes(self.label_words) as f64 / 1048576.0,
                self.capacity as f64 * Self::slot_bytes(self.label_words) as f64 / 1048576.0,
                self.capacity
            )
        })
    }

    /// Record into `cb` the copies that make `tile`'s bricks resident (between a barrier after
    /// the shaders' last reads and one before their next), and the table entries of the bricks
    /// they replace. Nothing is recorded when every brick is resident already.
    pub(super) fn make_resident(
        &mut self,
        dev: &ash::Device,
        cb: vk::CommandBuffer,
        tile: &Tile,
        to: &PoolTargets,
    ) -> bool {
        self.step += 1;
        for &b in &tile.bricks {
            self.needed_at[b as usize] = self.step;
        }
        let entering: Vec<u32> = tile
            .bricks
            .iter()
            .copied()
            .filter(|&b| self.pool_slot[b as usize] == NOT_HELD)
            .collect();
        if entering.is_empty() {
            return false;
        }
        // (table index, entry), and copies per (source, destination) buffer pair.
        let mut entries: Vec<(u32, u32)> = Vec::with_capacity(2 * entering.len());
        let mut copies: Vec<(vk::Buffer, vk::Buffer, vk::BufferCopy)> = Vec::new();
        for &b in &entering {
            let slot = self.free_slot();
            let old = self.held[slot];
            if old != NOT_HELD {
                self.pool_slot[old as usize] = NOT_HELD;
                entries.push((self.stored[old as usize].table_index, NOT_RESIDENT));
            }
            self.held[slot] = b;
            self.pool_slot[b as usize] = slot as u32;
            let brick = self.stored[b as usize];
            entries.push((brick.table_index, slot as u32));
            let src = brick.slot as usize;
            let (chunk, local) = (src / self.chunk_slots, src % self.chunk_slots);
            let (part, dst_local) = (to.part_of)(slot);
            let slot_copy = |src_offset: usize, dst_offset: usize, bytes: usize| vk::BufferCopy {
                src_offset: src_offset as u64,
                dst_offset: dst_offset as u64,
                size: bytes as u64,
            };
            let vb = 4 * BRICK_WORDS;
            copies.push((
                self.store_values[chunk].raw,
                to.values[part].raw,
                slot_copy(local * vb, dst_local * vb, vb),
            ));
            let cbits = 4 * BRICK_BITS_WORDS;
            copies.push((
                self.store_cells.raw,
                to.cells,
                slot_copy(src * cbits, slot * cbits, cbits),
            ));
            if self.label_words > 0 {
                let lb = 4 * self.label_words;
                copies.push((
                    self.store_labels[chunk].raw,
                    to.labels[part].raw,
                    slot_copy(local * lb, dst_local * lb, lb),
                ));
            }
        }
        for b in std::mem::take(&mut self.forgotten) {
            if self.pool_slot[b as usize] == NOT_HELD {
                entries.push((self.stored[b as usize].table_index, NOT_RESIDENT));
            }
        }
        self.copied += entering.len() as u64;
        copies.sort_by_key(|(s, d, c)| (*s, *d, c.dst_offset));
        entries.sort_unstable();
        // SAFETY: the caller records into a command buffer in the recording state, between
        // barriers that order these transfers after the shaders' reads and before the next.
        unsafe {
            for group in copies.chunk_by(|a, b| a.0 == b.0 && a.1 == b.1) {
                let regions: Vec<vk::BufferCopy> = group.iter().map(|c| c.2).collect();
                dev.cmd_copy_buffer(cb, group[0].0, group[0].1, &regions);
            }
            // Runs of consecutive table entries in one update each (at most 64 KiB).
            for run in entries.chunk_by(|a, b| a.0 + 1 == b.0) {
                for part in run.chunks(16 << 10) {
                    let words: Vec<u32> = part.iter().map(|e| e.1).collect();
                    let offset = 4 * part[0].0 as u64;
                    dev.cmd_update_buffer(cb, to.table, offset, bytemuck::cast_slice(&words));
                }
            }
        }
        true
    }

    /// Forget what the slots hold (a field sharing them wrote them): every brick counts as
    /// not resident, and the next [`BrickPool::make_resident`] marks the table entries of those
    /// it held so.
    pub(super) fn forget(&mut self) {
        for s in 0..self.capacity {
            let b = self.held[s];
            if b != NOT_HELD {
                self.pool_slot[b as usize] = NOT_HELD;
                self.forgotten.push(b);
                self.held[s] = NOT_HELD;
            }
        }
        self.cursor = 0;
    }

    /// A pool slot to fill: a free one, else one whose brick the current tile does not need.
    fn free_slot(&mut self) -> usize {
        loop {
            let s = self.cursor;
            self.cursor = (self.cursor + 1) % self.capacity;
            let b = self.held[s];
            if b == NOT_HELD || self.needed_at[b as usize] != self.step {
                return s;
            }
        }
    }

    pub(super) fn destroy(&mut self, ctx: &GpuContext) {
        for b in self
            .store_values
            .iter_mut()
            .chain(&mut self.store_labels)
            .chain([&mut self.store_cells])
        {
            b.destroy(ctx);
        }
    }
}
