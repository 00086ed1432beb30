//! Recording a frame: its passes (cast, the interpolating modes' fill and recast, shade, the
//! translucent layers), tile by tile when the bricks go through a pool, with the barriers
//! between them and the timestamps around them.

use super::tiled::{cast_groups_over, dispatch_groups, dispatch_tiles, pixel_groups_over};
use super::{interpolates, memory_barrier, GpuRenderer, NOT_CAST_BITS, QUERIES};
use crate::gpu::shaders::{VariantKey, CAST, FILL, RECAST, SHADE};
use crate::gpu::tiles::Tile;
use crate::render::RenderSettings;
use anyhow::{Context, Result};
use ash::vk;

impl GpuRenderer {
    /// Record the frame of `s` (its shader constants `key`; `tiles` when the bricks go through
    /// a pool) into the frame's command buffer.
    pub(super) fn record(
        &mut self,
        s: &RenderSettings,
        key: VariantKey,
        tiles: &[Tile],
    ) -> Result<()> {
        let (w, h, mode) = (s.width, s.height, s.mode);
        let root = s.drawn_rect().map(|v| v as u32);
        let interpolates = interpolates(mode);
        let cast = self.pipeline(CAST, key)?;
        let shade = self.pipeline(SHADE, key)?;
        let (fill, recast) = if interpolates {
            (self.pipeline(FILL, key)?, self.pipeline(RECAST, key)?)
        } else {
            (vk::Pipeline::null(), vk::Pipeline::null())
        };
        let layer_pipelines = match self.layers {
            Some(_) => Some(self.layer_pipelines(key.filter)?),
            None => None,
        };
        let ctx = self.ctx.clone();
        let dev = &ctx.device;
        let cb = self.command_buffer;
        let params = self.params_buffer.raw;
        let field = &mut self.field;
        let f = self.frame.as_ref().context("frame buffers")?;
        let full_grid = (w.div_ceil(8) as u32, h.div_ceil(8) as u32);
        let barrier = |src, dst, src_stage, dst_stage| {
            memory_barrier(dev, cb, src, dst, src_stage, dst_stage)
        };
        let compute = vk::PipelineStageFlags::COMPUTE_SHADER;
        let rw = vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE;
        // SAFETY: all handles are live; the command buffer is reset and not pending.
        unsafe {
            dev.reset_command_buffer(cb, vk::CommandBufferResetFlags::empty())?;
            dev.begin_command_buffer(
                cb,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )?;
            dev.cmd_reset_query_pool(cb, self.query_pool, 0, QUERIES);
            dev.cmd_fill_buffer(cb, f.counters.raw, 0, vk::WHOLE_SIZE, 0);
            dev.cmd_fill_buffer(cb, f.hits.raw, 0, vk::WHOLE_SIZE, NOT_CAST_BITS);
            if s.rows.is_some() {
                // The rows not drawn read as misses to the neighbours of those drawn.
                dev.cmd_fill_buffer(cb, f.points.raw, 0, vk::WHOLE_SIZE, 0);
            }
            dev.cmd_update_buffer(
                cb,
                f.recast_groups.raw,
                0,
                bytemuck::cast_slice(&[0u32, 1, 1, 0]),
            );
            barrier(
                vk::AccessFlags::TRANSFER_WRITE,
                rw,
                vk::PipelineStageFlags::TRANSFER,
                compute,
            );
            dev.cmd_bind_descriptor_sets(
                cb,
                vk::PipelineBindPoint::COMPUTE,
                self.pipelines.layout,
                0,
                &[self.descriptor_set],
                &[],
            );
            // Timestamp `query` (and its settling twin, see QUERIES).
            let end_of_pass = |query: u32| {
                for q in [2 * query, 2 * query + 1] {
                    dev.cmd_write_timestamp(
                        cb,
                        vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                        self.query_pool,
                        q,
                    )
                }
            };
            end_of_pass(0);
            // A pass without a pool covers the whole image.
            let rect_of = |tile: Option<&Tile>| tile.map_or([0, 0, w, h], |t| t.rect);
            dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, cast);
            dispatch_tiles(dev, cb, field, params, tiles, root, false, |tile| {
                dispatch_groups(dev, cb, cast_groups_over(mode, rect_of(tile), w, h))
            });
            end_of_pass(1);
            if interpolates {
                barrier(vk::AccessFlags::SHADER_WRITE, rw, compute, compute);
                dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, fill);
                dev.cmd_dispatch(cb, full_grid.0, full_grid.1, 1);
            }
            end_of_pass(2);
            if interpolates {
                barrier(
                    vk::AccessFlags::SHADER_WRITE,
                    rw | vk::AccessFlags::INDIRECT_COMMAND_READ,
                    compute,
                    compute | vk::PipelineStageFlags::DRAW_INDIRECT,
                );
                dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, recast);
                // Every tile runs the whole queue; its pixels outside the tile return at once.
                dispatch_tiles(dev, cb, field, params, tiles, root, true, |_| {
                    dev.cmd_dispatch_indirect(cb, f.recast_groups.raw, 0)
                });
            }
            end_of_pass(3);
            barrier(vk::AccessFlags::SHADER_WRITE, rw, compute, compute);
            dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, shade);
            // After a re-cast in reverse, the shade pass starts where it ended.
            dispatch_tiles(dev, cb, field, params, tiles, root, !interpolates, |tile| {
                dispatch_groups(dev, cb, pixel_groups_over(rect_of(tile)))
            });
            end_of_pass(4);
            if let (Some(layers), Some(pipelines)) = (self.layers.as_mut(), &layer_pipelines) {
                barrier(vk::AccessFlags::SHADER_WRITE, rw, compute, compute);
                layers.record(&ctx, cb, w, h, pipelines)?;
                end_of_pass(5);
            }
            barrier(
                vk::AccessFlags::SHADER_WRITE,
                vk::AccessFlags::HOST_READ,
                compute,
                vk::PipelineStageFlags::HOST,
            );
            dev.end_command_buffer(cb)?;
        }
        Ok(())
    }
}
