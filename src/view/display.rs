//! The image egui shows in the view: the renderer's RGBA output copied on the GPU (no
//! read-back) into a sampled texture. It is allocated at the view's full size; smaller renders
//! (progressive refinement) fill its top-left corner and egui samples that part.

use super::present::colour_range;
use crate::gpu::GpuContext;
use anyhow::{Context, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

pub struct DisplayImage {
    ctx: Arc<GpuContext>,
    image: vk::Image,
    allocation: Option<Allocation>,
    view: vk::ImageView,
    sampler: vk::Sampler,
    set_layout: vk::DescriptorSetLayout,
    pool: vk::DescriptorPool,
    /// Descriptor set in egui-ash-renderer's layout, for `add_user_texture`.
    pub set: vk::DescriptorSet,
    pub width: u32,
    pub height: u32,
    /// Still in its initial layout: cleared and made readable by the first frame's commands.
    fresh: bool,
    /// Size of the render currently held (top-left corner).
    pub content: (u32, u32),
}

impl DisplayImage {
    pub fn new(ctx: Arc<GpuContext>, width: u32, height: u32) -> Result<DisplayImage> {
        let (width, height) = (width.max(1), height.max(1));
        let dev = &ctx.device;
        // SAFETY (this function): object creation on a live device with valid create infos.
        let image = unsafe {
            dev.create_image(
                &vk::ImageCreateInfo::default()
                    .image_type(vk::ImageType::TYPE_2D)
                    .format(vk::Format::R8G8B8A8_SRGB)
                    .extent(vk::Extent3D {
                        width,
                        height,
                        depth: 1,
                    })
                    .mip_levels(1)
                    .array_layers(1)
                    .samples(vk::SampleCountFlags::TYPE_1)
                    .tiling(vk::ImageTiling::OPTIMAL)
                    .usage(vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST)
                    .sharing_mode(vk::SharingMode::EXCLUSIVE)
                    .initial_layout(vk::ImageLayout::UNDEFINED),
                None,
            )
        }?;
        let requirements = unsafe { dev.get_image_memory_requirements(image) };
        let allocation = ctx
            .allocator
            .lock()
            .map_err(|_| anyhow::anyhow!("allocator lock poisoned"))?
            .allocate(&AllocationCreateDesc {
                name: "display image",
                requirements,
                location: MemoryLocation::GpuOnly,
                linear: false,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            });
        let allocation = match allocation {
            Ok(a) => a,
            Err(e) => {
                unsafe { dev.destroy_image(image, None) };
                return Err(anyhow::anyhow!("GPU memory for the display image: {e}"));
            }
        };
        unsafe { dev.bind_image_memory(image, allocation.memory(), allocation.offset()) }?;
        let view = unsafe {
            dev.create_image_view(
                &vk::ImageViewCreateInfo::default()
                    .image(image)
                    .view_type(vk::ImageViewType::TYPE_2D)
                    .format(vk::Format::R8G8B8A8_SRGB)
                    .subresource_range(colour_range()),
                None,
            )
        }?;
        let sampler = unsafe {
            dev.create_sampler(
                &vk::SamplerCreateInfo::default()
                    .mag_filter(vk::Filter::LINEAR)
                    .min_filter(vk::Filter::LINEAR)
                    .address_mode_u(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                    .address_mode_v(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                    .address_mode_w(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                    .max_lod(0.0),
                None,
            )
        }?;
        let set_layout = egui_ash_renderer::vulkan::create_vulkan_descriptor_set_layout(dev)
            .context("egui descriptor set layout")?;
        let pool = egui_ash_renderer::vulkan::create_vulkan_descriptor_pool(dev, 1)
            .context("egui descriptor pool")?;
        let set = egui_ash_renderer::vulkan::create_vulkan_descriptor_set(
            dev, set_layout, pool, view, sampler,
        )
        .context("egui descriptor set")?;
        Ok(DisplayImage {
            ctx,
            image,
            allocation: Some(allocation),
            view,
            sampler,
            set_layout,
            pool,
            set,
            width,
            height,
            fresh: true,
            content: (0, 0),
        })
    }

    fn barrier(
        &self,
        cb: vk::CommandBuffer,
        (old, new): (vk::ImageLayout, vk::ImageLayout),
        (src_access, dst_access): (vk::AccessFlags, vk::AccessFlags),
        (src_stage, dst_stage): (vk::PipelineStageFlags, vk::PipelineStageFlags),
    ) {
        let b = [vk::ImageMemoryBarrier::default()
            .src_access_mask(src_access)
            .dst_access_mask(dst_access)
            .old_layout(old)
            .new_layout(new)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(self.image)
            .subresource_range(colour_range())];
        // SAFETY: recording outside a render pass.
        unsafe {
            self.ctx.device.cmd_pipeline_barrier(
                cb,
                src_stage,
                dst_stage,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &b,
            )
        };
    }

    /// After a transfer into the image: make it readable by egui's fragment shader.
    fn readable_after_transfer(&self, cb: vk::CommandBuffer) {
        self.barrier(
            cb,
            (
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
            ),
            (
                vk::AccessFlags::TRANSFER_WRITE,
                vk::AccessFlags::SHADER_READ,
            ),
            (
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::FRAGMENT_SHADER,
            ),
        );
    }

    /// Commands before the frame's render pass: on first use, clear to `clear` and make the
    /// image readable by the fragment shader.
    pub fn prepare(&mut self, cb: vk::CommandBuffer, clear: [f32; 4]) {
        if !self.fresh {
            return;
        }
        self.barrier(
            cb,
            (
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            ),
            (vk::AccessFlags::empty(), vk::AccessFlags::TRANSFER_WRITE),
            (
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::PipelineStageFlags::TRANSFER,
            ),
        );
        // SAFETY: the image is in TRANSFER_DST layout.
        unsafe {
            self.ctx.device.cmd_clear_color_image(
                cb,
                self.image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &vk::ClearColorValue { float32: clear },
                &[colour_range()],
            )
        };
        self.readable_after_transfer(cb);
        self.fresh = false;
    }

    /// Record the copy of a finished render (`w`×`h` RGBA8 rows in `buffer`, written by
    /// compute shaders in an earlier submission) into the top-left corner.
    pub fn upload(&mut self, cb: vk::CommandBuffer, buffer: vk::Buffer, w: u32, h: u32) {
        let row_length = w;
        let (w, h) = (w.min(self.width), h.min(self.height));
        let from_compute = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE)
            .dst_access_mask(vk::AccessFlags::TRANSFER_READ)];
        // SAFETY: recording outside a render pass.
        unsafe {
            self.ctx.device.cmd_pipeline_barrier(
                cb,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(),
                &from_compute,
                &[],
                &[],
            )
        };
        self.barrier(
            cb,
            (
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            ),
            (
                vk::AccessFlags::SHADER_READ,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
            (
                vk::PipelineStageFlags::FRAGMENT_SHADER,
                vk::PipelineStageFlags::TRANSFER,
            ),
        );
        // SAFETY: the buffer holds the render's rows of `row_length` texels.
        unsafe {
            self.ctx.device.cmd_copy_buffer_to_image(
                cb,
                buffer,
                self.image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[vk::BufferImageCopy::default()
                    .buffer_row_length(row_length)
                    .image_subresource(
                        vk::ImageSubresourceLayers::default()
                            .aspect_mask(vk::ImageAspectFlags::COLOR)
                            .layer_count(1),
                    )
                    .image_extent(vk::Extent3D {
                        width: w,
                        height: h,
                        depth: 1,
                    })],
            )
        };
        self.readable_after_transfer(cb);
        self.content = (w, h);
    }

    /// The part of the texture that holds the current render, in texture coordinates.
    pub fn uv(&self) -> egui::Rect {
        egui::Rect::from_min_max(
            egui::pos2(0.0, 0.0),
            egui::pos2(
                self.content.0 as f32 / self.width as f32,
                self.content.1 as f32 / self.height as f32,
            ),
        )
    }
}

impl Drop for DisplayImage {
    fn drop(&mut self) {
        // SAFETY: the owner waits for frames that sample this image before dropping it.
        unsafe {
            let dev = &self.ctx.device;
            dev.destroy_descriptor_pool(self.pool, None);
            dev.destroy_descriptor_set_layout(self.set_layout, None);
            dev.destroy_sampler(self.sampler, None);
            dev.destroy_image_view(self.view, None);
            dev.destroy_image(self.image, None);
        }
        if let Some(a) = self.allocation.take() {
            if let Ok(mut al) = self.ctx.allocator.lock() {
                let _ = al.free(a);
            }
        }
    }
}
