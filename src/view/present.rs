//! The window's swapchain, its render pass and framebuffers, one frame in flight, and the
//! capture of a presented image (the `--screenshot` of the whole window). Vulkan plumbing only.

use crate::gpu::{Buffer, GpuContext};
use anyhow::{bail, Context, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

/// The swapchain and everything sized by it.
struct Chain {
    swapchain: vk::SwapchainKHR,
    extent: vk::Extent2D,
    images: Vec<vk::Image>,
    views: Vec<vk::ImageView>,
    framebuffers: Vec<vk::Framebuffer>,
    /// Signalled when an image's drawing is done; one per image, as present waits on it.
    render_finished: Vec<vk::Semaphore>,
}

pub struct Presenter {
    ctx: Arc<GpuContext>,
    loader: ash::khr::swapchain::Device,
    pub format: vk::SurfaceFormatKHR,
    pub render_pass: vk::RenderPass,
    chain: Option<Chain>,
    command_pool: vk::CommandPool,
    pub command_buffer: vk::CommandBuffer,
    image_available: vk::Semaphore,
    fence: vk::Fence,
    /// The swapchain must be rebuilt before the next frame (resize, out of date).
    stale: bool,
    /// Swapchain images can be copied out (for captures).
    capturable: bool,
    capture: Option<Buffer>,
}

/// A frame being recorded: its swapchain image and the command buffer (begun).
pub struct FrameTarget {
    pub image_index: u32,
    pub extent: vk::Extent2D,
    pub command_buffer: vk::CommandBuffer,
}

/// Why no frame could be started now.
#[derive(Debug, PartialEq, Eq)]
pub enum NotReady {
    /// The previous frame is still on the GPU.
    Busy,
    /// The window has no area (minimized) or the swapchain is being rebuilt.
    NoSurface,
}

impl Presenter {
    pub fn new(ctx: Arc<GpuContext>, width: u32, height: u32) -> Result<Presenter> {
        let p = ctx
            .presentation
            .as_ref()
            .context("the GPU context was not opened for a window")?;
        // SAFETY: surface and physical device belong to this instance.
        let formats = unsafe {
            p.surface_loader
                .get_physical_device_surface_formats(ctx.physical, p.surface)
        }?;
        // A UNORM format: the render's bytes are already display values, and egui's renderer
        // writes display values when told the framebuffer is not sRGB.
        let format = formats
            .iter()
            .copied()
            .find(|f| {
                matches!(
                    f.format,
                    vk::Format::B8G8R8A8_UNORM | vk::Format::R8G8B8A8_UNORM
                )
            })
            .or_else(|| formats.first().copied())
            .context("the window surface offers no formats")?;
        let dev = &ctx.device;
        // SAFETY (this block): object creation on a live device with valid create infos.
        let (render_pass, command_pool, command_buffer, image_available, fence) = unsafe {
            let attachment = [vk::AttachmentDescription::default()
                .format(format.format)
                .samples(vk::SampleCountFlags::TYPE_1)
                .load_op(vk::AttachmentLoadOp::CLEAR)
                .store_op(vk::AttachmentStoreOp::STORE)
                .initial_layout(vk::ImageLayout::UNDEFINED)
                .final_layout(vk::ImageLayout::PRESENT_SRC_KHR)];
            let colour_ref = [vk::AttachmentReference::default()
                .attachment(0)
                .layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)];
            let subpass = [vk::SubpassDescription::default()
                .pipeline_bind_point(vk::PipelineBindPoint::GRAPHICS)
                .color_attachments(&colour_ref)];
            let dependency = [vk::SubpassDependency::default()
                .src_subpass(vk::SUBPASS_EXTERNAL)
                .dst_subpass(0)
                .src_stage_mask(vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT)
                .dst_stage_mask(vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT)
                .dst_access_mask(vk::AccessFlags::COLOR_ATTACHMENT_WRITE)];
            let render_pass = dev.create_render_pass(
                &vk::RenderPassCreateInfo::default()
                    .attachments(&attachment)
                    .subpasses(&subpass)
                    .dependencies(&dependency),
                None,
            )?;
            let (command_pool, command_buffer) = ctx.command_buffer()?;
            let image_available =
                dev.create_semaphore(&vk::SemaphoreCreateInfo::default(), None)?;
            let fence = dev.create_fence(
                &vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED),
                None,
            )?;
            (
                render_pass,
                command_pool,
                command_buffer,
                image_available,
                fence,
            )
        };
        let mut presenter = Presenter {
            loader: ash::khr::swapchain::Device::new(&ctx.instance, &ctx.device),
            ctx,
            format,
            render_pass,
            chain: None,
            command_pool,
            command_buffer,
            image_available,
            fence,
            stale: true,
            capturable: false,
            capture: None,
        };
        presenter.rebuild(width, height)?;
        Ok(presenter)
    }

    /// The pool of the frame's command buffer (egui uploads its textures with it).
    pub fn command_pool(&self) -> vk::CommandPool {
        self.command_pool
    }

    /// Mark the swapchain for rebuilding at the next frame (after a resize).
    pub fn invalidate(&mut self) {
        self.stale = true;
    }

    /// Has the previous frame finished on the GPU?
    pub fn idle(&self) -> bool {
        // SAFETY: our fence.
        unsafe { self.ctx.device.get_fence_status(self.fence) }.unwrap_or(false)
    }

    /// Wait for the previous frame (before tearing down what it uses).
    pub fn wait(&self) -> Result<()> {
        // SAFETY: our fence.
        unsafe {
            self.ctx
                .device
                .wait_for_fences(&[self.fence], true, u64::MAX)
        }?;
        Ok(())
    }

    fn destroy_chain(&mut self, keep_swapchain: bool) -> vk::SwapchainKHR {
        let Some(c) = self.chain.take() else {
            return vk::SwapchainKHR::null();
        };
        let dev = &self.ctx.device;
        // SAFETY: the caller waited for the device to finish with these objects.
        unsafe {
            for &f in &c.framebuffers {
                dev.destroy_framebuffer(f, None);
            }
            for &v in &c.views {
                dev.destroy_image_view(v, None);
            }
            for &s in &c.render_finished {
                dev.destroy_semaphore(s, None);
            }
            if keep_swapchain {
                c.swapchain
            } else {
                self.loader.destroy_swapchain(c.swapchain, None);
                vk::SwapchainKHR::null()
            }
        }
    }

    /// (Re)create the swapchain for a window of `width`×`height` pixels. A zero-area window
    /// (minimized) leaves no swapchain until it has area again.
    pub fn rebuild(&mut self, width: u32, height: u32) -> Result<()> {
        let ctx = self.ctx.clone();
        let p = ctx.presentation.as_ref().context("no window surface")?;
        // SAFETY: waiting for the queue before replacing what in-flight frames use.
        unsafe { self.ctx.device.queue_wait_idle(self.ctx.queue) }?;
        // SAFETY: as above.
        let caps = unsafe {
            p.surface_loader
                .get_physical_device_surface_capabilities(self.ctx.physical, p.surface)
        }?;
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width: width.clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: height.clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        };
        if extent.width == 0 || extent.height == 0 {
            self.destroy_chain(false);
            self.stale = true;
            return Ok(());
        }
        let old = self.destroy_chain(true);
        let mut count = caps.min_image_count + 1;
        if caps.max_image_count > 0 {
            count = count.min(caps.max_image_count);
        }
        self.capturable = caps
            .supported_usage_flags
            .contains(vk::ImageUsageFlags::TRANSFER_SRC);
        let mut usage = vk::ImageUsageFlags::COLOR_ATTACHMENT;
        if self.capturable {
            usage |= vk::ImageUsageFlags::TRANSFER_SRC;
        }
        let alpha = [
            vk::CompositeAlphaFlagsKHR::OPAQUE,
            vk::CompositeAlphaFlagsKHR::INHERIT,
            vk::CompositeAlphaFlagsKHR::PRE_MULTIPLIED,
            vk::CompositeAlphaFlagsKHR::POST_MULTIPLIED,
        ]
        .into_iter()
        .find(|a| caps.supported_composite_alpha.contains(*a))
        .unwrap_or(vk::CompositeAlphaFlagsKHR::OPAQUE);
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(p.surface)
            .min_image_count(count)
            .image_format(self.format.format)
            .image_color_space(self.format.color_space)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(usage)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(caps.current_transform)
            .composite_alpha(alpha)
            // FIFO is always there, and paces the loop to the display.
            .present_mode(vk::PresentModeKHR::FIFO)
            .clipped(true)
            .old_swapchain(old);
        // SAFETY: valid create info; the old swapchain is retired by this call.
        let swapchain = unsafe { self.loader.create_swapchain(&info, None) };
        if old != vk::SwapchainKHR::null() {
            // SAFETY: nothing in flight uses the old swapchain (queue idle).
            unsafe { self.loader.destroy_swapchain(old, None) };
        }
        let swapchain = swapchain.context("creating the swapchain")?;
        let dev = &self.ctx.device;
        // SAFETY: images of the live swapchain; views and framebuffers for them.
        let chain = unsafe {
            let images = self.loader.get_swapchain_images(swapchain)?;
            let mut views = Vec::new();
            let mut framebuffers = Vec::new();
            let mut render_finished = Vec::new();
            for &image in &images {
                let view = dev.create_image_view(
                    &vk::ImageViewCreateInfo::default()
                        .image(image)
                        .view_type(vk::ImageViewType::TYPE_2D)
                        .format(self.format.format)
                        .subresource_range(colour_range()),
                    None,
                )?;
                views.push(view);
                let attachments = [view];
                framebuffers.push(
                    dev.create_framebuffer(
                        &vk::FramebufferCreateInfo::default()
                            .render_pass(self.render_pass)
                            .attachments(&attachments)
                            .width(extent.width)
                            .height(extent.height)
                            .layers(1),
                        None,
                    )?,
                );
                render_finished
                    .push(dev.create_semaphore(&vk::SemaphoreCreateInfo::default(), None)?);
            }
            Chain {
                swapchain,
                extent,
                images,
                views,
                framebuffers,
                render_finished,
            }
        };
        self.chain = Some(chain);
        self.stale = false;
        Ok(())
    }

    /// Start a frame: wait-free check of the previous one, acquire an image, begin the command
    /// buffer. `window_size` is used when the swapchain must be rebuilt first.
    pub fn begin(&mut self, window_size: (u32, u32)) -> Result<Result<FrameTarget, NotReady>> {
        if !self.idle() {
            return Ok(Err(NotReady::Busy));
        }
        if self.stale || self.chain.is_none() {
            self.rebuild(window_size.0, window_size.1)?;
        }
        let Some(chain) = self.chain.as_ref() else {
            return Ok(Err(NotReady::NoSurface));
        };
        // SAFETY: the semaphore is unsignalled: its last wait (the previous submit) finished.
        let acquired = unsafe {
            self.loader.acquire_next_image(
                chain.swapchain,
                100_000_000,
                self.image_available,
                vk::Fence::null(),
            )
        };
        let image_index = match acquired {
            Ok((i, suboptimal)) => {
                if suboptimal {
                    self.stale = true;
                }
                i
            }
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                self.stale = true;
                return Ok(Err(NotReady::NoSurface));
            }
            Err(vk::Result::TIMEOUT) | Err(vk::Result::NOT_READY) => {
                return Ok(Err(NotReady::Busy))
            }
            Err(e) => bail!("acquiring a swapchain image: {e}"),
        };
        let dev = &self.ctx.device;
        let cb = self.command_buffer;
        // SAFETY: the fence is signalled, so the command buffer is not pending.
        unsafe {
            dev.reset_fences(&[self.fence])?;
            dev.reset_command_buffer(cb, vk::CommandBufferResetFlags::empty())?;
            dev.begin_command_buffer(
                cb,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )?;
        }
        Ok(Ok(FrameTarget {
            image_index,
            extent: chain.extent,
            command_buffer: cb,
        }))
    }

    pub fn begin_render_pass(&self, t: &FrameTarget, clear: [f32; 4]) -> Result<()> {
        let chain = self.chain.as_ref().context("no swapchain")?;
        let clear = [vk::ClearValue {
            color: vk::ClearColorValue { float32: clear },
        }];
        // SAFETY: recording; the framebuffer matches the render pass and extent.
        unsafe {
            self.ctx.device.cmd_begin_render_pass(
                t.command_buffer,
                &vk::RenderPassBeginInfo::default()
                    .render_pass(self.render_pass)
                    .framebuffer(chain.framebuffers[t.image_index as usize])
                    .render_area(vk::Rect2D {
                        offset: vk::Offset2D { x: 0, y: 0 },
                        extent: t.extent,
                    })
                    .clear_values(&clear),
                vk::SubpassContents::INLINE,
            );
        }
        Ok(())
    }

    /// End the render pass, optionally copy the image out for [`Presenter::take_capture`],
    /// submit and present.
    pub fn end(&mut self, t: FrameTarget, capture: bool) -> Result<()> {
        let dev = self.ctx.device.clone();
        let cb = t.command_buffer;
        let (image, swapchain, finished) = {
            let chain = self.chain.as_ref().context("no swapchain")?;
            (
                chain.images[t.image_index as usize],
                chain.swapchain,
                chain.render_finished[t.image_index as usize],
            )
        };
        // SAFETY: recording inside the render pass begun by `begin_render_pass`.
        unsafe { dev.cmd_end_render_pass(cb) };
        if capture {
            self.record_capture(cb, image, t.extent)?;
        }
        // SAFETY: the command buffer is complete; semaphores and fence are ours.
        unsafe {
            dev.end_command_buffer(cb)?;
            let waits = [self.image_available];
            let stages = [vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT];
            let cbs = [cb];
            let signals = [finished];
            dev.queue_submit(
                self.ctx.queue,
                &[vk::SubmitInfo::default()
                    .wait_semaphores(&waits)
                    .wait_dst_stage_mask(&stages)
                    .command_buffers(&cbs)
                    .signal_semaphores(&signals)],
                self.fence,
            )?;
            let swapchains = [swapchain];
            let indices = [t.image_index];
            match self.loader.queue_present(
                self.ctx.queue,
                &vk::PresentInfoKHR::default()
                    .wait_semaphores(&signals)
                    .swapchains(&swapchains)
                    .image_indices(&indices),
            ) {
                Ok(false) => {}
                Ok(true) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => self.stale = true,
                Err(e) => bail!("presenting: {e}"),
            }
        }
        Ok(())
    }

    fn record_capture(
        &mut self,
        cb: vk::CommandBuffer,
        image: vk::Image,
        extent: vk::Extent2D,
    ) -> Result<()> {
        if !self.capturable {
            bail!("this window surface does not allow reading its images back (no TRANSFER_SRC usage)");
        }
        let bytes = 4 * extent.width as u64 * extent.height as u64;
        if self.capture.as_ref().is_none_or(|b| b.size < bytes) {
            if let Some(mut old) = self.capture.take() {
                old.destroy(&self.ctx);
            }
            self.capture = Some(Buffer::new(
                &self.ctx,
                "window capture",
                bytes,
                vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuToCpu,
            )?);
        }
        let buffer = self.capture.as_ref().context("capture buffer")?.raw;
        let dev = &self.ctx.device;
        let to_src = [vk::ImageMemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::COLOR_ATTACHMENT_WRITE)
            .dst_access_mask(vk::AccessFlags::TRANSFER_READ)
            .old_layout(vk::ImageLayout::PRESENT_SRC_KHR)
            .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(colour_range())];
        let back = [vk::ImageMemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_READ)
            .dst_access_mask(vk::AccessFlags::empty())
            .old_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
            .new_layout(vk::ImageLayout::PRESENT_SRC_KHR)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(colour_range())];
        let host = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ)];
        // SAFETY: recording outside a render pass; the image is in PRESENT_SRC after the pass.
        unsafe {
            dev.cmd_pipeline_barrier(
                cb,
                vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT,
                vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &to_src,
            );
            dev.cmd_copy_image_to_buffer(
                cb,
                image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                buffer,
                &[vk::BufferImageCopy::default()
                    .image_subresource(
                        vk::ImageSubresourceLayers::default()
                            .aspect_mask(vk::ImageAspectFlags::COLOR)
                            .layer_count(1),
                    )
                    .image_extent(vk::Extent3D {
                        width: extent.width,
                        height: extent.height,
                        depth: 1,
                    })],
            );
            dev.cmd_pipeline_barrier(
                cb,
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE | vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &host,
                &[],
                &back,
            );
        }
        Ok(())
    }

    /// The window image copied by the last `end(.., capture: true)`, as RGBA rows (top first).
    /// Waits for that frame.
    pub fn take_capture(&self, extent: vk::Extent2D) -> Result<Vec<u8>> {
        self.wait()?;
        let buf = self.capture.as_ref().context("no capture was recorded")?;
        let n = 4 * extent.width as usize * extent.height as usize;
        let mut rgba = buf.read()?[..n].to_vec();
        if matches!(
            self.format.format,
            vk::Format::B8G8R8A8_UNORM | vk::Format::B8G8R8A8_SRGB
        ) {
            for px in rgba.chunks_exact_mut(4) {
                px.swap(0, 2);
            }
        }
        for px in rgba.chunks_exact_mut(4) {
            px[3] = 255;
        }
        Ok(rgba)
    }
}

pub fn colour_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .level_count(1)
        .layer_count(1)
}

impl Drop for Presenter {
    fn drop(&mut self) {
        // SAFETY: wait for the queue, then destroy what this presenter created (before the
        // context, which outlives it through the Arc).
        unsafe {
            let _ = self.ctx.device.queue_wait_idle(self.ctx.queue);
            self.destroy_chain(false);
            if let Some(mut b) = self.capture.take() {
                b.destroy(&self.ctx);
            }
            let dev = &self.ctx.device;
            dev.destroy_fence(self.fence, None);
            dev.destroy_semaphore(self.image_available, None);
            dev.destroy_command_pool(self.command_pool, None);
            dev.destroy_render_pass(self.render_pass, None);
        }
    }
}
