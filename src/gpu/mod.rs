//! The Vulkan compute renderer: the field's brick layout in storage buffers; pass 1 casts the
//! rays, pass 2 fills skipped pixels (hit interpolation, edge re-casts), then normals and
//! shading. The Vulkan plumbing (`context`, `buffer`) is kept apart from the technique
//! (`renderer`, `params`, and the shaders in `shaders/`); a field beyond the device memory budget
//! is drawn tile by tile through a pool of bricks (`brick_pool`, `tiles`).

mod brick_pool;
pub mod buffer;
mod context;
mod field_buffers;
mod params;
mod renderer;
mod shaders;
mod tiles;
#[cfg(test)]
mod twin_kernels;
#[cfg(test)]
mod twin_list;

pub use buffer::Buffer;
pub use context::{list_devices, DeviceInfo, GpuContext, GpuOptions, Presentation, WindowHandles};
pub use renderer::{FrameReport, GpuRenderer, PoolSize, WarmDevice, WarmingDevice};

/// Is the validation layer requested by the environment (`TRICAST_VALIDATION=1`)?
pub fn validation_from_env() -> bool {
    std::env::var("TRICAST_VALIDATION")
        .map(|v| v == "1")
        .unwrap_or(false)
}
