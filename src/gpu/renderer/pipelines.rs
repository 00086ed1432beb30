//! The renderer's compute pipelines and the layout they share: each stage variant compiled the
//! first time a frame asks for it, or ahead of the first frame on another thread while the
//! field is being made ([`WarmDevice`]): on lavapipe compiling pass 1 takes 110–190 ms and the
//! shade pass 35–40 ms, as long as opening the device, and neither needs the field.

use super::BINDINGS;
use crate::gpu::context::{GpuContext, GpuOptions};
use crate::gpu::shaders::{
    variant_index, VariantKey, BLEND, CAST, FILL, LAYER, RECAST, SHADE, SHADER_VARIANTS,
    STAGE_NAMES,
};
use crate::render::Mode;
use anyhow::{Context, Result};
use ash::vk;
use std::collections::HashMap;
use std::sync::Arc;

/// The descriptor set layout of every stage (all bindings storage buffers), the pipeline layout
/// over it, and the pipelines compiled so far, by index in [`SHADER_VARIANTS`].
pub(super) struct Pipelines {
    pub(super) set_layout: vk::DescriptorSetLayout,
    pub(super) layout: vk::PipelineLayout,
    compiled: HashMap<usize, vk::Pipeline>,
}

impl Pipelines {
    /// The layouts, no pipeline yet.
    pub(super) fn new(ctx: &GpuContext) -> Result<Pipelines> {
        let bindings: Vec<vk::DescriptorSetLayoutBinding> = (0..BINDINGS)
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let dev = &ctx.device;
        // SAFETY: plain object creation on a live device with valid create infos.
        unsafe {
            let set_layout = dev.create_descriptor_set_layout(
                &vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings),
                None,
            )?;
            let layouts = [set_layout];
            let layout = match dev.create_pipeline_layout(
                &vk::PipelineLayoutCreateInfo::default().set_layouts(&layouts),
                None,
            ) {
                Ok(l) => l,
                Err(e) => {
                    dev.destroy_descriptor_set_layout(set_layout, None);
                    return Err(e.into());
                }
            };
            Ok(Pipelines {
                set_layout,
                layout,
                compiled: HashMap::new(),
            })
        }
    }

    /// The pipeline of `stage` for the frame's constants, compiled the first time it is asked for.
    pub(super) fn get(
        &mut self,
        ctx: &GpuContext,
        stage: usize,
        key: VariantKey,
    ) -> Result<vk::Pipeline> {
        let index = variant_index(stage, key)
            .with_context(|| format!("no {} shader for {key:?}", STAGE_NAMES[stage]))?;
        if let Some(p) = self.compiled.get(&index) {
            return Ok(*p);
        }
        let dev = &ctx.device;
        let code = ash::util::read_spv(&mut std::io::Cursor::new(SHADER_VARIANTS[index].spirv))
            .context("reading embedded SPIR-V")?;
        // SAFETY: object creation on a live device with valid create infos; the module is
        // destroyed once the pipeline holds it.
        let pipeline = unsafe {
            let module =
                dev.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&code), None)?;
            let stage_info = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(c"main");
            // Passes 3 and 4 are dispatched over parts of the image (vkCmdDispatchBase), and
            // pass 1 and the shade pass over tiles when the bricks go through a pool.
            let flags = if [LAYER, BLEND, CAST, SHADE].contains(&stage) {
                vk::PipelineCreateFlags::DISPATCH_BASE
            } else {
                vk::PipelineCreateFlags::empty()
            };
            let info = [vk::ComputePipelineCreateInfo::default()
                .flags(flags)
                .stage(stage_info)
                .layout(self.layout)];
            let p = dev
                .create_compute_pipelines(vk::PipelineCache::null(), &info, None)
                .map_err(|(_, e)| anyhow::anyhow!("creating pipeline {}: {e}", STAGE_NAMES[stage]));
            dev.destroy_shader_module(module, None);
            p?[0]
        };
        self.compiled.insert(index, pipeline);
        Ok(pipeline)
    }

    /// Destroy the pipelines and the layouts.
    ///
    /// # Safety
    /// No submitted work may still use them.
    pub(super) unsafe fn destroy(&mut self, ctx: &GpuContext) {
        let dev = &ctx.device;
        for (_, p) in self.compiled.drain() {
            dev.destroy_pipeline(p, None);
        }
        dev.destroy_pipeline_layout(self.layout, None);
        dev.destroy_descriptor_set_layout(self.set_layout, None);
    }
}

/// The stages one frame of `mode` runs: pass 1 and the shade pass, with the fill and the
/// re-cast between them where the mode interpolates skipped pixels.
pub(super) fn frame_stages(mode: Mode) -> &'static [usize] {
    if interpolates(mode) {
        &[CAST, FILL, RECAST, SHADE]
    } else {
        &[CAST, SHADE]
    }
}

/// Whether frames of `mode` interpolate the pixels pass 1 skips (passes 2a and 2b run).
pub(super) fn interpolates(mode: Mode) -> bool {
    !matches!(mode, Mode::Full | Mode::Step)
}

/// A device opened, and the pipelines of a frame compiled, before the field exists: made on
/// another thread while the field is preprocessed ([`WarmDevice::start`]), then handed to
/// [`super::GpuRenderer::on_warm_device`].
pub struct WarmDevice {
    pub(super) ctx: Arc<GpuContext>,
    pub(super) pipelines: Option<Pipelines>,
}

/// A [`WarmDevice`] being made. Dropped unfinished (the command failed before it needed the
/// device), it waits for the thread: the process must not exit while a driver call runs.
pub struct WarmingDevice(Option<std::thread::JoinHandle<Result<WarmDevice>>>);

impl WarmDevice {
    /// Open the device of `opts` and compile the stages a frame of `mode`, `filter`, `normals`
    /// (labelled or not) runs, on a thread of its own. A field whose bricks need several
    /// bindings or a pool compiles its own variants at its first frame.
    pub fn start(
        opts: &GpuOptions,
        mode: Mode,
        filter: crate::render::Filter,
        normals: crate::render::NormalMethod,
        labels: bool,
    ) -> WarmingDevice {
        let opts = opts.clone();
        WarmingDevice(Some(std::thread::spawn(move || {
            let ctx = Arc::new(GpuContext::new(&opts)?);
            let mut pipelines = Pipelines::new(&ctx)?;
            let key = VariantKey::new(mode, filter, normals, labels);
            for &stage in frame_stages(mode) {
                if let Err(e) = pipelines.get(&ctx, stage, key) {
                    // SAFETY: nothing was submitted.
                    unsafe { pipelines.destroy(&ctx) };
                    return Err(e);
                }
            }
            Ok(WarmDevice {
                ctx,
                pipelines: Some(pipelines),
            })
        })))
    }
}

impl WarmingDevice {
    /// Wait for the device (its error, if opening it or compiling failed).
    pub fn finish(mut self) -> Result<WarmDevice> {
        match self.0.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => anyhow::bail!("the thread opening the GPU device panicked"),
            None => anyhow::bail!("the GPU device was already taken"),
        }
    }
}

impl Drop for WarmingDevice {
    fn drop(&mut self) {
        if let Some(t) = self.0.take() {
            // The device (or its error) is dropped here, on this thread.
            let _ = t.join();
        }
    }
}

impl Drop for WarmDevice {
    fn drop(&mut self) {
        if let Some(mut p) = self.pipelines.take() {
            // SAFETY: a warm device's pipelines were never used in a submission.
            unsafe { p.destroy(&self.ctx) };
        }
    }
}
