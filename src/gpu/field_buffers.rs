//! The field on the device: the brick table, values and cells, the label bricks and the
//! palette, uploaded once through staging buffers; the palette can be replaced alone.

use super::buffer::Buffer;
use super::context::GpuContext;
use crate::field::gpu_layout::{BrickLayout, LabelBricks};
use crate::field::{Field, FieldLabels};
use anyhow::{bail, Context, Result};
use ash::vk;
use glam::DMat4;
use gpu_allocator::MemoryLocation;

/// The field on the device: the brick table, the brick values and the candidate-cell bits, and
/// the labels that colour the hits.
pub(super) struct FieldBuffers {
    pub(super) table: Buffer,
    pub(super) values: Buffer,
    pub(super) cells: Buffer,
    /// Packed label indices per brick and the palette (16-byte placeholders without labels).
    pub(super) label_bricks: Buffer,
    pub(super) palette: Buffer,
    /// Label value per palette index, and bits per index, when rendering with labels.
    pub(super) label_values: Option<Vec<i64>>,
    pub(super) label_bits: u32,
    pub(super) label_bytes: usize,
    pub(super) field_dims: [usize; 3],
    pub(super) brick_dims: [usize; 3],
    pub(super) world_to_index: DMat4,
}

impl FieldBuffers {
    pub(super) fn upload(
        ctx: &GpuContext,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
    ) -> Result<FieldBuffers> {
        let max = ctx.info.max_storage_buffer_range;
        let value_bytes = (layout.values.len() * 4) as u64;
        if value_bytes > max || (layout.table.len() * 4) as u64 > max {
            bail!(
                "volume too large for the device {}: the field needs {:.0} MiB of bricks in one binding, the device binds at most {:.0} MiB",
                ctx.info.name,
                value_bytes as f64 / 1048576.0,
                max as f64 / 1048576.0
            );
        }
        let label_bricks = labels.map(|l| LabelBricks::new(layout, l));
        if let Some(lb) = &label_bricks {
            if lb.bytes() as u64 > max {
                bail!(
                    "volume too large for the device {}: the labels need {:.0} MiB of bricks in one binding, the device binds at most {:.0} MiB",
                    ctx.info.name,
                    lb.bytes() as f64 / 1048576.0,
                    max as f64 / 1048576.0
                );
            }
        }
        let placeholder = [0u32; 4];
        let label_words: &[u32] = match &label_bricks {
            Some(lb) if !lb.words.is_empty() => &lb.words,
            _ => &placeholder,
        };
        let colours = palette_data(labels.map_or(&[], |l| &l.colours));
        let contents: [(&str, &[u8]); 5] = [
            ("brick table", bytemuck::cast_slice(&layout.table)),
            ("brick values", bytemuck::cast_slice(&layout.values)),
            ("brick cells", bytemuck::cast_slice(&layout.cells)),
            ("label bricks", bytemuck::cast_slice(label_words)),
            ("palette", bytemuck::cast_slice(&colours)),
        ];
        let mut buffers = Vec::with_capacity(contents.len());
        for (name, data) in contents {
            match upload(ctx, name, data) {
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
        let mut it = buffers.into_iter();
        let mut next = || it.next().context("uploaded buffers");
        Ok(FieldBuffers {
            table: next()?,
            values: next()?,
            cells: next()?,
            label_bricks: next()?,
            palette: next()?,
            label_values: labels.map(|l| l.map.values.clone()),
            label_bits: label_bricks.as_ref().map_or(8, |lb| lb.bits),
            label_bytes: label_bricks.as_ref().map_or(0, |lb| lb.bytes()),
            field_dims: field.dims,
            brick_dims: layout.brick_dims,
            world_to_index: field.world_to_index(),
        })
    }

    pub(super) fn destroy(&mut self, ctx: &GpuContext) {
        for b in [
            &mut self.table,
            &mut self.values,
            &mut self.cells,
            &mut self.label_bricks,
            &mut self.palette,
        ] {
            b.destroy(ctx);
        }
    }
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

/// A device-local buffer filled through a staging buffer.
pub(super) fn upload(ctx: &GpuContext, name: &str, data: &[u8]) -> Result<Buffer> {
    let dst = Buffer::new(
        ctx,
        name,
        data.len() as u64,
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
        MemoryLocation::GpuOnly,
    )?;
    let mut staging = Buffer::with_data(ctx, "staging", data, vk::BufferUsageFlags::TRANSFER_SRC)?;
    let dev = &ctx.device;
    // SAFETY: one-shot command buffer, waited on before anything is freed.
    unsafe {
        let (pool, cb) = ctx.command_buffer()?;
        dev.begin_command_buffer(
            cb,
            &vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
        )?;
        dev.cmd_copy_buffer(
            cb,
            staging.raw,
            dst.raw,
            &[vk::BufferCopy {
                src_offset: 0,
                dst_offset: 0,
                size: staging.size.min(dst.size),
            }],
        );
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::SHADER_READ)];
        dev.cmd_pipeline_barrier(
            cb,
            vk::PipelineStageFlags::TRANSFER,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::DependencyFlags::empty(),
            &mb,
            &[],
            &[],
        );
        dev.end_command_buffer(cb)?;
        let fence = dev.create_fence(&vk::FenceCreateInfo::default(), None)?;
        let cbs = [cb];
        dev.queue_submit(
            ctx.queue,
            &[vk::SubmitInfo::default().command_buffers(&cbs)],
            fence,
        )?;
        dev.wait_for_fences(&[fence], true, u64::MAX)?;
        dev.destroy_fence(fence, None);
        dev.destroy_command_pool(pool, None);
    }
    staging.destroy(ctx);
    Ok(dst)
}
