//! The field on the device: the brick table, values and cells, the label bricks and the
//! palette, uploaded once through staging buffers; the palette can be replaced alone. Brick
//! values beyond one binding (`maxStorageBufferRange`) are cut into [`MAX_BRICK_PARTS`]
//! bindings of whole slots (the shaders' `BRICK_PARTS`), and the label bricks with them, slot
//! for slot (a label slot is smaller than a value slot, so each label part fits where its
//! values' part does).

use super::brick_pool::{BrickPool, PoolTargets};
use super::buffer::{copy_from, upload, upload_sized, Buffer};
use super::context::GpuContext;
use super::shaders::MAX_BRICK_PARTS;
use super::tiles::Tile;
use crate::field::gpu_layout::{BrickLayout, LabelBricks, BRICK_BITS_WORDS, BRICK_WORDS};
use crate::field::{Field, FieldLabels};
use anyhow::{bail, Context, Result};
use ash::vk;
use glam::DMat4;

/// The field on the device: the brick table, the brick values and the candidate-cell bits, and
/// the labels that colour the hits.
pub(super) struct FieldBuffers {
    pub(super) table: Buffer,
    /// The brick values: one binding's worth of slots each ([`FieldBuffers::slots_per_part`]);
    /// always [`MAX_BRICK_PARTS`] buffers, the unused ones 16-byte placeholders.
    pub(super) values: Vec<Buffer>,
    /// How many bindings the values use: 1, or [`MAX_BRICK_PARTS`] (the shaders' `BRICK_PARTS`).
    pub(super) brick_parts: u32,
    /// Slots in each part of the values (all of them when there is one part).
    pub(super) slots_per_part: u32,
    /// Slots the value and cell buffers hold: room for the slots a live edit adds
    /// ([`FieldBuffers::write_slots`]).
    pub(super) capacity_slots: usize,
    pub(super) cells: Buffer,
    /// Packed label indices per brick, cut into parts as the values are (always
    /// [`MAX_BRICK_PARTS`] buffers), and the palette (16-byte placeholders without labels).
    pub(super) label_bricks: Vec<Buffer>,
    pub(super) palette: Buffer,
    /// Label value per palette index, and bits per index, when rendering with labels.
    pub(super) label_values: Option<Vec<i64>>,
    pub(super) label_bits: u32,
    pub(super) label_bytes: usize,
    pub(super) field_dims: [usize; 3],
    pub(super) brick_dims: [usize; 3],
    pub(super) world_to_index: DMat4,
    /// The brick pool, when the bricks exceed the memory budget or the bindings: the device
    /// buffers above then hold its slots, and the table its residency.
    pub(super) pool: Option<BrickPool>,
}

impl FieldBuffers {
    /// Upload `field`'s bricks, through a pool when they need more than `budget` bytes of
    /// device memory (or more than the bindings hold).
    pub(super) fn upload(
        ctx: &GpuContext,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
        budget: u64,
    ) -> Result<FieldBuffers> {
        let max = ctx.info.max_storage_buffer_range;
        let label_bricks = labels.map(|l| LabelBricks::new(layout, l));
        let label_words = label_bricks.as_ref().map_or(0, |lb| lb.words_per_slot);
        let slots = layout.slots();
        // Beyond the memory budget or the bindings, the bricks go through a pool of what both
        // hold.
        let bindable = MAX_BRICK_PARTS * (max / SLOT_BYTES) as usize;
        let budget_slots = (budget / BrickPool::slot_bytes(label_words)) as usize;
        let pool_slots = (slots > budget_slots.min(bindable)).then_some(budget_slots.min(bindable));
        if pool_slots == Some(0) {
            bail!(
                "volume too large for the device {}: the GPU memory budget ({:.1} MiB, --gpu-memory) or its storage binding ({:.0} MiB) holds not one brick",
                ctx.info.name,
                budget as f64 / 1048576.0,
                max as f64 / 1048576.0
            );
        }
        Self::upload_with(
            ctx,
            field,
            layout,
            labels,
            label_bricks,
            pool_slots,
            budget_slots,
        )
    }

    /// `field`'s bricks through a pool of `capacity` slots (fewer where the bindings hold
    /// fewer), whatever the budget.
    pub(super) fn upload_pooled(
        ctx: &GpuContext,
        field: &Field,
        layout: &BrickLayout,
        capacity: usize,
    ) -> Result<FieldBuffers> {
        let bindable = MAX_BRICK_PARTS * (ctx.info.max_storage_buffer_range / SLOT_BYTES) as usize;
        let capacity = capacity.min(bindable);
        if capacity == 0 {
            bail!("the GPU memory budget holds no brick");
        }
        Self::upload_with(ctx, field, layout, None, None, Some(capacity), capacity)
    }

    /// [`FieldBuffers::upload`] once it is decided whether the bricks go through a pool of
    /// `pool_slots`; the room for edits stays within `budget_slots`.
    fn upload_with(
        ctx: &GpuContext,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
        label_bricks: Option<LabelBricks>,
        pool_slots: Option<usize>,
        budget_slots: usize,
    ) -> Result<FieldBuffers> {
        let max = ctx.info.max_storage_buffer_range;
        let label_words = label_bricks.as_ref().map_or(0, |lb| lb.words_per_slot);
        let slots = layout.slots();
        let parts = ValueParts::new(pool_slots.unwrap_or(slots), max)
            .context("the pool's slots fit the bindings")?;
        fits_one_binding(ctx, layout.table.len().max(layout.cells.len()))?;
        let placeholder = [0u32; 4];
        let colours = palette_data(labels.map_or(&[], |l| &l.colours));
        let per = parts.slots_per_part as usize;
        let capacity_slots = match pool_slots {
            Some(p) => p,
            None => {
                // Room for the slots a live edit adds (`write_slots`): an eighth more, at
                // least 64, within what the parts and the budget hold.
                let most = if parts.brick_parts == 1 {
                    (max / SLOT_BYTES) as usize
                } else {
                    MAX_BRICK_PARTS * per
                };
                (slots + (slots / 8).max(64))
                    .min(most)
                    .min(budget_slots)
                    .max(slots)
            }
        };
        let cell_bytes = (capacity_slots.max(1) * 4 * BRICK_BITS_WORDS) as u64;
        // In a pool the device starts with no brick resident: room only.
        let pooled_table = pool_slots.map(|_| BrickPool::initial_table(layout));
        let pooled = pooled_table.is_some();
        let table: &[u32] = pooled_table.as_deref().unwrap_or(&layout.table);
        let (cells, values) = match pooled {
            true => (&[][..], &[][..]),
            false => (&layout.cells[..], &layout.values[..]),
        };
        let label_words_all =
            label_bricks
                .as_ref()
                .map(|lb| if pooled { &[][..] } else { &lb.words[..] });
        let mut contents: Vec<(&str, &[u8], u64)> = vec![
            ("brick table", bytemuck::cast_slice(table), 0),
            ("brick cells", bytemuck::cast_slice(cells), cell_bytes),
            ("palette", bytemuck::cast_slice(&colours), 0),
        ];
        // Slots each part holds: all of them in one part, else `per` each (the last ones
        // fewer, or none).
        let held = |part: usize| {
            if parts.brick_parts == 1 {
                if part == 0 {
                    capacity_slots
                } else {
                    0
                }
            } else {
                per.min(capacity_slots.saturating_sub(part * per))
            }
        };
        let cut = |words, words_per_slot| part_words(words, words_per_slot, parts, &placeholder);
        for (part, words) in cut(values, BRICK_WORDS).into_iter().enumerate() {
            let size = held(part) as u64 * SLOT_BYTES;
            contents.push(("brick values", bytemuck::cast_slice(words), size));
        }
        let label_parts = match label_words_all {
            Some(words) => cut(words, label_words),
            None => vec![&placeholder[..]; MAX_BRICK_PARTS],
        };
        for (part, words) in label_parts.into_iter().enumerate() {
            let size = (held(part) * label_words * 4) as u64;
            contents.push(("label bricks", bytemuck::cast_slice(words), size));
        }
        let mut buffers = Vec::with_capacity(contents.len());
        for (name, data, size) in contents {
            match upload_sized(ctx, name, data, size) {
                Ok(b) => buffers.push(b),
                Err(e) => {
                    // Free what was uploaded before the failure.
                    for mut b in buffers {
                        b.destroy(ctx);
                    }
                    return Err(e);
                }
            }
        }
        let pool = match pool_slots {
            Some(capacity) => {
                match BrickPool::new(ctx, layout, field.affine, label_bricks.as_ref(), capacity) {
                    Ok(p) => Some(p),
                    Err(e) => {
                        for mut b in buffers {
                            b.destroy(ctx);
                        }
                        return Err(e);
                    }
                }
            }
            None => None,
        };
        let mut it = buffers.into_iter();
        let mut next = || it.next().context("uploaded buffers");
        Ok(FieldBuffers {
            pool,
            table: next()?,
            cells: next()?,
            palette: next()?,
            values: (0..MAX_BRICK_PARTS)
                .map(|_| next())
                .collect::<Result<_>>()?,
            label_bricks: (0..MAX_BRICK_PARTS)
                .map(|_| next())
                .collect::<Result<_>>()?,
            brick_parts: parts.brick_parts,
            slots_per_part: parts.slots_per_part,
            capacity_slots,
            label_values: labels.map(|l| l.map.values.clone()),
            label_bits: label_bricks.as_ref().map_or(8, |lb| lb.bits),
            label_bytes: label_bricks.as_ref().map_or(0, |lb| lb.bytes()),
            field_dims: field.dims,
            brick_dims: layout.brick_dims,
            world_to_index: field.world_to_index(),
        })
    }

    /// `field`'s bricks through the pool of `owner` (another field's, uploaded with
    /// [`FieldBuffers::upload_pooled`]): a table and a store of its own, the device slots
    /// shared. Fields that share slots are drawn one after the other, each forgetting what the
    /// slots held first ([`FieldBuffers::forget_residency`]); the owner must outlive it.
    pub(super) fn sharing_slots(
        ctx: &GpuContext,
        field: &Field,
        layout: &BrickLayout,
        owner: &FieldBuffers,
    ) -> Result<FieldBuffers> {
        let capacity = owner.pool.as_ref().context("a pool to share")?.capacity;
        fits_one_binding(ctx, layout.table.len())?;
        let table_words = BrickPool::initial_table(layout);
        let mut table = upload(ctx, "brick table", bytemuck::cast_slice(&table_words))?;
        let pool = match BrickPool::new(ctx, layout, field.affine, None, capacity) {
            Ok(p) => p,
            Err(e) => {
                table.destroy(ctx);
                return Err(e);
            }
        };
        let views = |bufs: &[Buffer]| bufs.iter().map(Buffer::view).collect::<Vec<_>>();
        Ok(FieldBuffers {
            pool: Some(pool),
            table,
            cells: owner.cells.view(),
            palette: owner.palette.view(),
            values: views(&owner.values),
            label_bricks: views(&owner.label_bricks),
            brick_parts: owner.brick_parts,
            slots_per_part: owner.slots_per_part,
            capacity_slots: owner.capacity_slots,
            label_values: None,
            label_bits: 8,
            label_bytes: 0,
            field_dims: field.dims,
            brick_dims: layout.brick_dims,
            world_to_index: field.world_to_index(),
        })
    }

    /// Forget which bricks the pool's slots hold (another field sharing them wrote them since):
    /// the next tile copies all its bricks in.
    pub(super) fn forget_residency(&mut self) {
        if let Some(pool) = self.pool.as_mut() {
            pool.forget();
        }
    }

    /// Bytes of device memory the bricks take (values, candidate bits, label bricks): the
    /// pool's slots, or every brick and the room left for edits.
    pub(super) fn brick_bytes(&self) -> u64 {
        self.values
            .iter()
            .chain(&self.label_bricks)
            .chain([&self.cells])
            .map(|b| b.size)
            .sum()
    }

    /// Bring the buffers up to date with `layout` after a live edit ([`BrickLayout::update`]):
    /// the table, and the values, candidate bits and (with `labels`) label bricks of `slots`
    /// only, in one transfer. False, writing nothing, when the layout outgrew the buffers or
    /// the labels' palette changed (then upload it whole).
    pub(super) fn write_slots(
        &mut self,
        ctx: &GpuContext,
        layout: &BrickLayout,
        slots: &[usize],
        labels: Option<&FieldLabels>,
    ) -> Result<bool> {
        if self.pool.is_some()
            || layout.slots() > self.capacity_slots
            || layout.table.len() * 4 != self.table.size as usize
            || labels.map(|l| &l.map.values) != self.label_values.as_ref()
        {
            return Ok(false);
        }
        let cell_bytes = (4 * BRICK_BITS_WORDS) as u64;
        let mut data: Vec<u8> = bytemuck::cast_slice(&layout.table).to_vec();
        let mut copies: Vec<(vk::Buffer, vk::BufferCopy)> = vec![(
            self.table.raw,
            vk::BufferCopy {
                src_offset: 0,
                dst_offset: 0,
                size: data.len() as u64,
            },
        )];
        for &s in slots {
            let (part, local) = self.part_of(s);
            let values = &layout.values[s * BRICK_WORDS..][..BRICK_WORDS];
            let cells = &layout.cells[s * BRICK_BITS_WORDS..][..BRICK_BITS_WORDS];
            for (dst, dst_offset, words) in [
                (self.values[part].raw, local as u64 * SLOT_BYTES, values),
                (self.cells.raw, s as u64 * cell_bytes, cells),
            ] {
                copies.push((
                    dst,
                    vk::BufferCopy {
                        src_offset: data.len() as u64,
                        dst_offset,
                        size: (words.len() * 4) as u64,
                    },
                ));
                data.extend_from_slice(bytemuck::cast_slice(words));
            }
        }
        if let Some(l) = labels {
            let words = LabelBricks::slot_words(layout, l, self.label_bits, slots);
            let lw = LabelBricks::words_per_slot(self.label_bits);
            for (i, &s) in slots.iter().enumerate() {
                let (part, local) = self.part_of(s);
                copies.push((
                    self.label_bricks[part].raw,
                    vk::BufferCopy {
                        src_offset: data.len() as u64,
                        dst_offset: (local * lw * 4) as u64,
                        size: (lw * 4) as u64,
                    },
                ));
                data.extend_from_slice(bytemuck::cast_slice(&words[i * lw..][..lw]));
            }
        }
        let mut staging =
            Buffer::with_data(ctx, "staging", &data, vk::BufferUsageFlags::TRANSFER_SRC)?;
        let copied = copy_from(ctx, &staging, &copies);
        staging.destroy(ctx);
        copied.map(|()| true)
    }

    /// The part (binding) that holds slot `s` and the slot's place in it.
    fn part_of(&self, s: usize) -> (usize, usize) {
        if self.brick_parts == 1 {
            (0, s)
        } else {
            let per = self.slots_per_part.max(1) as usize;
            (s / per, s % per)
        }
    }

    /// Record the transfers that make `tile`'s bricks resident in the pool (see
    /// [`BrickPool::make_resident`]); false when nothing needed copying or there is no pool.
    pub(super) fn make_resident(
        &mut self,
        dev: &ash::Device,
        cb: vk::CommandBuffer,
        tile: &Tile,
    ) -> bool {
        let (brick_parts, per) = (self.brick_parts, self.slots_per_part.max(1) as usize);
        let part_of = move |s: usize| {
            if brick_parts == 1 {
                (0, s)
            } else {
                (s / per, s % per)
            }
        };
        let targets = PoolTargets {
            table: self.table.raw,
            values: &self.values,
            cells: self.cells.raw,
            labels: &self.label_bricks,
            part_of: &part_of,
        };
        match self.pool.as_mut() {
            Some(pool) => pool.make_resident(dev, cb, tile, &targets),
            None => false,
        }
    }

    pub(super) fn destroy(&mut self, ctx: &GpuContext) {
        if let Some(mut pool) = self.pool.take() {
            pool.destroy(ctx);
        }
        for b in [&mut self.table, &mut self.cells, &mut self.palette]
            .into_iter()
            .chain(&mut self.values)
            .chain(&mut self.label_bricks)
        {
            b.destroy(ctx);
        }
    }
}

/// How the brick values are cut into bindings of at most `max_binding` bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct ValueParts {
    /// 1, or [`MAX_BRICK_PARTS`].
    pub(super) brick_parts: u32,
    pub(super) slots_per_part: u32,
}

impl ValueParts {
    /// For `slots` brick slots: one part when their values fit one binding; else parts of as
    /// many whole slots as one binding holds; `None` when even [`MAX_BRICK_PARTS`] of them are
    /// too few.
    pub(super) fn new(slots: usize, max_binding: u64) -> Option<ValueParts> {
        let per_binding = (max_binding / (4 * BRICK_WORDS) as u64) as usize;
        if slots <= per_binding {
            return Some(ValueParts {
                brick_parts: 1,
                slots_per_part: slots.max(1) as u32,
            });
        }
        (per_binding > 0 && slots <= MAX_BRICK_PARTS * per_binding).then_some(ValueParts {
            brick_parts: MAX_BRICK_PARTS as u32,
            slots_per_part: u32::try_from(per_binding).ok()?,
        })
    }
}

/// The words of each of the [`MAX_BRICK_PARTS`] buffers `words` (`words_per_slot` per slot) are
/// cut into: all of them in the first when there is one part, else `slots_per_part` slots in
/// each; `placeholder` for the parts that hold none.
fn part_words<'w>(
    words: &'w [u32],
    words_per_slot: usize,
    parts: ValueParts,
    placeholder: &'w [u32],
) -> Vec<&'w [u32]> {
    let step = if parts.brick_parts == 1 {
        words.len()
    } else {
        parts.slots_per_part as usize * words_per_slot
    };
    let mut chunks = words.chunks(step.max(1));
    (0..MAX_BRICK_PARTS)
        .map(|_| {
            chunks
                .next()
                .filter(|c| !c.is_empty())
                .unwrap_or(placeholder)
        })
        .collect()
}

/// The palette on the device: one RGBA per palette index (a placeholder without labels).
pub(super) fn palette_data(colours: &[[f64; 3]]) -> Vec<[f32; 4]> {
    let mut out: Vec<[f32; 4]> = colours
        .iter()
        .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32, 1.0])
        .collect();
    if out.is_empty() {
        out.push([0.0; 4]);
    }
    out
}

/// The brick table and the candidate cells are one binding each: `words` (the larger's) must
/// fit one.
fn fits_one_binding(ctx: &GpuContext, words: usize) -> Result<()> {
    let max = ctx.info.max_storage_buffer_range;
    if (words * 4) as u64 > max {
        bail!(
            "volume too large for the device {}: the brick table and candidate cells need {:.0} MiB in one binding, the device binds at most {:.0} MiB",
            ctx.info.name,
            (words * 4) as f64 / 1048576.0,
            max as f64 / 1048576.0
        );
    }
    Ok(())
}

/// Bytes of one slot's brick values.
const SLOT_BYTES: u64 = (4 * BRICK_WORDS) as u64;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_cut_into_bindings_of_whole_slots() {
        let slot = (4 * BRICK_WORDS) as u64;
        let one = |slots| ValueParts {
            brick_parts: 1,
            slots_per_part: slots,
        };
        let four = |per| ValueParts {
            brick_parts: MAX_BRICK_PARTS as u32,
            slots_per_part: per,
        };
        assert_eq!(ValueParts::new(0, 128 << 20), Some(one(1)));
        assert_eq!(ValueParts::new(10, 10 * slot), Some(one(10)));
        // A binding that holds 10 slots and a half: parts of 10.
        assert_eq!(ValueParts::new(11, 10 * slot + slot / 2), Some(four(10)));
        assert_eq!(ValueParts::new(40, 10 * slot), Some(four(10)));
        assert_eq!(ValueParts::new(41, 10 * slot), None);
        assert_eq!(ValueParts::new(1, slot - 1), None);
    }
}
