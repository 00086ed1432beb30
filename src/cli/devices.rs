//! `tricast devices`: the Vulkan devices present.

use anyhow::Result;
use std::process::ExitCode;

pub fn run() -> Result<ExitCode> {
    let devices = tricast::gpu::list_devices()?;
    if devices.is_empty() {
        println!("no Vulkan devices");
    }
    for d in devices {
        println!(
            "{}: {} ({}, Vulkan {}, max storage binding {} MiB, device memory {} MiB: bricks beyond {} MiB are streamed, see --gpu-memory)",
            d.index,
            d.name,
            d.kind_name(),
            d.api_version,
            d.max_storage_buffer_range / 1048576,
            d.device_heap / 1048576,
            d.default_budget() / 1048576
        );
    }
    Ok(ExitCode::SUCCESS)
}
