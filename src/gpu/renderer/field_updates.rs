//! What changes the field on the device after the renderer is made: a new field, a live edit
//! (only the rewritten bricks written when they fit), new label colours.

use super::GpuRenderer;
use crate::field::edit::VoxelBox;
use crate::field::gpu_layout::{BrickLayout, LabelBricks};
use crate::field::{Field, FieldLabels};
use crate::gpu::buffer::upload;
use crate::gpu::field_buffers::{palette_data, FieldBuffers};
use crate::gpu::shaders::binding_of;
use anyhow::{bail, Context, Result};
use ash::vk;

impl GpuRenderer {
    /// Replace the field (a new mask, field kind or h weight) keeping the pipelines. Waits for
    /// the device; the old field is freed only once the new one is uploaded.
    pub fn replace_field(
        &mut self,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
    ) -> Result<()> {
        if self.in_flight {
            self.finish()?;
        }
        let new = FieldBuffers::upload(&self.ctx, field, layout, labels, self.field_budget())?;
        // SAFETY: no frame is in flight; wait for anything else queued that reads the buffers.
        unsafe { self.ctx.device.queue_wait_idle(self.ctx.queue) }?;
        let mut old = std::mem::replace(&mut self.field, new);
        old.destroy(&self.ctx);
        self.field_bytes = layout.bytes();
        self.label_bytes = self.field.label_bytes;
        // Re-point the descriptors at the new buffers (frame buffers are rebuilt on demand).
        if let Some(mut f) = self.frame.take() {
            f.destroy(&self.ctx);
        }
        Ok(())
    }

    /// [`Renderer::update_field`]: the kept layout brought up to date and only its rewritten
    /// bricks written to the device where they fit; otherwise the field uploaded whole.
    pub(super) fn edit_field(
        &mut self,
        field: &Field,
        changed: &VoxelBox,
        labels: Option<&FieldLabels>,
    ) -> Result<()> {
        if self.field.label_values.is_some() != labels.is_some() {
            bail!("an edit cannot add or remove the labels of a scene");
        }
        let (layout, written) = match self.edit_layout.take() {
            Some(mut kept) => match kept.update(field, changed) {
                Some(slots) => (kept, Some(slots)),
                None => (BrickLayout::new(field), None),
            },
            None => (BrickLayout::new(field), None),
        };
        // Only the bricks the edit rewrote go up (with their labels: a brick's labels are
        // read from the voxels its values are), into the buffers on the device, while they
        // have room and the palette is the same.
        let in_place = match &written {
            Some(slots) => {
                if self.in_flight {
                    self.finish()?;
                }
                // SAFETY: no frame is in flight; nothing else queued reads the buffers after.
                unsafe { self.ctx.device.queue_wait_idle(self.ctx.queue) }?;
                self.field.write_slots(&self.ctx, &layout, slots, labels)?
            }
            None => false,
        };
        self.last_edit_bricks = written.filter(|_| in_place).map(|w| w.len());
        if in_place {
            self.field_bytes = layout.bytes();
            if labels.is_some() {
                let per = LabelBricks::words_per_slot(self.field.label_bits);
                self.field.label_bytes = 4 * per * layout.slots();
                self.label_bytes = self.field.label_bytes;
            }
        } else {
            GpuRenderer::replace_field(self, field, &layout, labels)?;
        }
        self.edit_layout = Some(layout);
        Ok(())
    }

    /// [`Renderer::set_label_colours`]: a new palette buffer, the descriptor re-pointed.
    pub(super) fn replace_palette(&mut self, colours: &[[f64; 3]]) -> Result<()> {
        let current = self.field.label_values.as_ref().map(Vec::len);
        crate::render::check_palette(current, colours)?;
        if self.in_flight {
            bail!("a frame is in flight: finish it before changing the label colours");
        }
        let data = palette_data(colours);
        let new = upload(&self.ctx, "palette", bytemuck::cast_slice(&data))?;
        let mut old = std::mem::replace(&mut self.field.palette, new);
        // SAFETY: no frame is in flight (every frame waits for its fence), so neither the old
        // palette nor the descriptor set is in use.
        unsafe {
            old.destroy(&self.ctx);
            if self.frame.is_some() {
                let info = [vk::DescriptorBufferInfo {
                    buffer: self.field.palette.raw,
                    offset: 0,
                    range: vk::WHOLE_SIZE,
                }];
                let write = vk::WriteDescriptorSet::default()
                    .dst_set(self.descriptor_set)
                    .dst_binding(binding_of("palette").context("the palette binding")?)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(&info);
                self.ctx.device.update_descriptor_sets(&[write], &[]);
            }
        }
        Ok(())
    }
}
