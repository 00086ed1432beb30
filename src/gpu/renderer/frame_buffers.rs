//! The per-frame buffers (hits, points, normals, colours, counters, the re-cast list), made
//! for the frame's size on first use and when it changes.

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
            points: Buffer::new(ctx, "points", 16 * n, st, MemoryLocation::GpuToCpu)?,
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
        // By the names the WGSL gives them (`shaders::BINDING_NAMES`).
        let bufs: [(&str, &Buffer); BINDINGS as usize] = [
            ("P", &self.params_buffer),
            ("brick_table", &self.field.table),
            ("brick_values", &self.field.values[0]),
            ("brick_cells", &self.field.cells),
            ("hits", &f.hits),
            ("points", &f.points),
            ("normals", &f.normals),
            ("rgba", &f.rgba),
            ("counters", &f.counters),
            ("recast_list", &f.recast_list),
            ("recast_groups", &f.recast_groups),
            ("label_bricks", &self.field.label_bricks[0]),
            ("palette", &self.field.palette),
            ("brick_values_1", &self.field.values[1]),
            ("brick_values_2", &self.field.values[2]),
            ("brick_values_3", &self.field.values[3]),
            ("label_bricks_1", &self.field.label_bricks[1]),
            ("label_bricks_2", &self.field.label_bricks[2]),
            ("label_bricks_3", &self.field.label_bricks[3]),
        ];
        let mut infos = Vec::with_capacity(bufs.len());
        for (name, b) in bufs {
            let binding = binding_of(name).with_context(|| format!("no binding named {name}"))?;
            let info = [vk::DescriptorBufferInfo {
                buffer: b.raw,
                offset: 0,
                range: vk::WHOLE_SIZE,
            }];
            infos.push((binding, info));
        }
        let writes: Vec<vk::WriteDescriptorSet> = infos
            .iter()
            .map(|(binding, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(self.descriptor_set)
                    .dst_binding(*binding)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(info)
            })
            .collect();
        // SAFETY: the set is not in use (every frame waits for its fence).
        unsafe { self.ctx.device.update_descriptor_sets(&writes, &[]) };
        self.frame = Some(f);
        Ok(())
    }
}
