//! The per-frame buffers (hits, points, normals, colours, counters, the re-cast list), made
//! for the frame's size on first use and when it changes.

use super::layers::write_set;
use super::*;

pub(super) struct FrameBuffers {
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) hits: Buffer,
    pub(super) points: Buffer,
    pub(super) normals: Buffer,
    pub(super) rgba: Buffer,
    pub(super) counters: Buffer,
    pub(super) recast_list: Buffer,
    pub(super) recast_groups: Buffer,
}

impl FrameBuffers {
    /// The frame's buffers by the WGSL's binding names.
    pub(super) fn by_name(&self) -> [(&'static str, &Buffer); 7] {
        [
            ("hits", &self.hits),
            ("points", &self.points),
            ("normals", &self.normals),
            ("rgba", &self.rgba),
            ("counters", &self.counters),
            ("recast_list", &self.recast_list),
            ("recast_groups", &self.recast_groups),
        ]
    }

    pub(super) fn destroy(&mut self, ctx: &GpuContext) {
        for b in [
            &mut self.hits,
            &mut self.points,
            &mut self.normals,
            &mut self.rgba,
            &mut self.counters,
            &mut self.recast_list,
            &mut self.recast_groups,
        ] {
            b.destroy(ctx);
        }
    }
}

impl GpuRenderer {
    pub(super) fn ensure_frame_buffers(&mut self, w: usize, h: usize) -> Result<()> {
        if self
            .frame
            .as_ref()
            .is_some_and(|f| f.width == w && f.height == h)
        {
            return Ok(());
        }
        if let Some(mut old) = self.frame.take() {
            old.destroy(&self.ctx);
        }
        let n = (w * h) as u64;
        let ctx = &self.ctx;
        let st = vk::BufferUsageFlags::STORAGE_BUFFER;
        let f = FrameBuffers {
            width: w,
            height: h,
            hits: Buffer::new(
                ctx,
                "hits",
                4 * n,
                st | vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuOnly,
            )?,
            // Cleared by a transfer when the frame draws only some rows.
            points: Buffer::new(
                ctx,
                "points",
                16 * n,
                st | vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuToCpu,
            )?,
            normals: Buffer::new(ctx, "normals", 16 * n, st, MemoryLocation::GpuToCpu)?,
            rgba: Buffer::new(
                ctx,
                "rgba",
                4 * n,
                st | vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::GpuToCpu,
            )?,
            counters: Buffer::new(
                ctx,
                "counters",
                4 * COUNTERS as u64,
                st | vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuToCpu,
            )?,
            recast_list: Buffer::new(ctx, "recast list", 4 * n, st, MemoryLocation::GpuOnly)?,
            recast_groups: Buffer::new(
                ctx,
                "recast groups",
                16,
                st | vk::BufferUsageFlags::INDIRECT_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuOnly,
            )?,
        };
        // By the names the WGSL gives them (`shaders::BINDING_NAMES`); the layers' bindings
        // hold a placeholder here (passes 3 and 4 run with each layer's own set).
        let mut bufs: Vec<(&str, &Buffer)> = vec![
            ("P", &self.params_buffer),
            ("brick_table", &self.field.table),
            ("brick_values", &self.field.values[0]),
            ("brick_cells", &self.field.cells),
            ("label_bricks", &self.field.label_bricks[0]),
            ("palette", &self.field.palette),
            ("brick_values_1", &self.field.values[1]),
            ("brick_values_2", &self.field.values[2]),
            ("brick_values_3", &self.field.values[3]),
            ("label_bricks_1", &self.field.label_bricks[1]),
            ("label_bricks_2", &self.field.label_bricks[2]),
            ("label_bricks_3", &self.field.label_bricks[3]),
            ("L", &self.spare),
            ("layer_map", &self.spare),
            ("layer_counts", &self.spare),
            ("layer_entries", &self.spare),
        ];
        bufs.extend(f.by_name());
        write_set(&self.ctx, self.descriptor_set, &bufs)?;
        if let Some(layers) = self.layers.as_mut() {
            // Their sets point at the old frame's buffers.
            layers.sets_written = false;
        }
        self.frame = Some(f);
        Ok(())
    }
}
