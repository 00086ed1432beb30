//! Storage and uniform buffers through gpu-allocator, and device-local buffers filled through
//! staging buffers.

use super::context::GpuContext;
use anyhow::{Context, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

pub struct Buffer {
    pub raw: vk::Buffer,
    pub size: u64,
    allocation: Option<Allocation>,
}

impl Buffer {
    /// A buffer of `size` bytes (at least 16) in `location`.
    pub fn new(
        ctx: &GpuContext,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        let size = size.max(16);
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info.
        let raw = unsafe { ctx.device.create_buffer(&info, None) }
            .with_context(|| format!("creating buffer {name}"))?;
        // SAFETY: raw is a live buffer.
        let requirements = unsafe { ctx.device.get_buffer_memory_requirements(raw) };
        let alloc = ctx
            .allocator
            .lock()
            .map_err(|_| anyhow::anyhow!("allocator lock poisoned"))?
            .allocate(&AllocationCreateDesc {
                name,
                requirements,
                location,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            });
        let allocation = match alloc {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: not bound, not in use.
                unsafe { ctx.device.destroy_buffer(raw, None) };
                return Err(anyhow::anyhow!("GPU memory for {name} ({size} bytes): {e}"));
            }
        };
        // SAFETY: the allocation satisfies the requirements.
        unsafe {
            ctx.device
                .bind_buffer_memory(raw, allocation.memory(), allocation.offset())
        }?;
        Ok(Buffer {
            raw,
            size,
            allocation: Some(allocation),
        })
    }

    /// A host-visible buffer holding `data`.
    pub fn with_data(
        ctx: &GpuContext,
        name: &str,
        data: &[u8],
        usage: vk::BufferUsageFlags,
    ) -> Result<Buffer> {
        let mut b = Buffer::new(
            ctx,
            name,
            data.len() as u64,
            usage,
            MemoryLocation::CpuToGpu,
        )?;
        b.write(data)?;
        Ok(b)
    }

    pub fn write(&mut self, data: &[u8]) -> Result<()> {
        let slice = self
            .allocation
            .as_mut()
            .and_then(|a| a.mapped_slice_mut())
            .context("buffer is not host visible")?;
        slice[..data.len()].copy_from_slice(data);
        Ok(())
    }

    pub fn read(&self) -> Result<&[u8]> {
        self.allocation
            .as_ref()
            .and_then(|a| a.mapped_slice())
            .context("buffer is not host visible")
    }

    /// A second handle to this buffer that does not own it: its `destroy` frees nothing (the
    /// buffer must outlive it).
    pub fn view(&self) -> Buffer {
        Buffer {
            raw: self.raw,
            size: self.size,
            allocation: None,
        }
    }

    pub fn destroy(&mut self, ctx: &GpuContext) {
        if let Some(a) = self.allocation.take() {
            // SAFETY: the caller has waited for the GPU to finish with the buffer.
            unsafe { ctx.device.destroy_buffer(self.raw, None) };
            if let Ok(mut al) = ctx.allocator.lock() {
                let _ = al.free(a);
            }
        }
    }
}

/// A device-local buffer filled through a staging buffer.
pub(super) fn upload(ctx: &GpuContext, name: &str, data: &[u8]) -> Result<Buffer> {
    upload_sized(ctx, name, data, 0)
}

/// [`upload`] into a buffer of `size` bytes (at least the data's; the rest left undefined).
pub(super) fn upload_sized(ctx: &GpuContext, name: &str, data: &[u8], size: u64) -> Result<Buffer> {
    let mut dst = Buffer::new(
        ctx,
        name,
        size.max(data.len() as u64),
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
        MemoryLocation::GpuOnly,
    )?;
    if data.is_empty() {
        // Room only (a field with no stored brick yet): nothing to copy.
        return Ok(dst);
    }
    let mut staging = Buffer::with_data(ctx, "staging", data, vk::BufferUsageFlags::TRANSFER_SRC)?;
    let whole = vk::BufferCopy {
        src_offset: 0,
        dst_offset: 0,
        size: staging.size.min(data.len() as u64),
    };
    let copied = copy_from(ctx, &staging, &[(dst.raw, whole)]);
    staging.destroy(ctx);
    if let Err(e) = copied {
        dst.destroy(ctx);
        return Err(e);
    }
    Ok(dst)
}

/// Copy regions of `staging` into device buffers, then make them visible to the compute
/// shaders; waits for the transfer.
pub(super) fn copy_from(
    ctx: &GpuContext,
    staging: &Buffer,
    copies: &[(vk::Buffer, vk::BufferCopy)],
) -> Result<()> {
    let dev = &ctx.device;
    // SAFETY: one-shot command buffer, waited on before anything is freed.
    unsafe {
        let (pool, cb) = ctx.command_buffer()?;
        dev.begin_command_buffer(
            cb,
            &vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
        )?;
        for (dst, region) in copies {
            dev.cmd_copy_buffer(cb, staging.raw, *dst, std::slice::from_ref(region));
        }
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
    Ok(())
}
