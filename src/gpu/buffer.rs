//! Storage and uniform buffers through gpu-allocator.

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
