//! The GPU backend: uploads the brick layout once, then records the three passes per frame.

use super::buffer::Buffer;
use super::context::{GpuContext, GpuOptions};
use super::field_buffers::FieldBuffers;
use super::params::Params;
use super::shaders::{
    binding_of, VariantKey, BINDING_NAMES, COUNTERS, COUNTER_CANDIDATES, COUNTER_EVALUATIONS,
    COUNTER_RAYS, MAX_BRICK_PARTS, STAGE_NAMES,
};
use super::tiles::Tile;
use crate::field::edit::VoxelBox;
use crate::field::gpu_layout::BrickLayout;
use crate::field::label_layers::LabelLayer;
use crate::field::{Field, FieldLabels};
use crate::render::{Frame, Hit, Mode, RenderSettings, RenderStats, Renderer};
use crate::volume::LabelMap;
use anyhow::{bail, Context, Result};
use ash::vk;
use glam::{DMat4, DVec3};
use gpu_allocator::MemoryLocation;
use std::sync::Arc;
use std::time::Instant;

mod field_updates;
mod frame_buffers;
mod layers;
mod pipelines;
mod readback;
mod record;
mod tiled;
use frame_buffers::FrameBuffers;
use layers::GpuLayers;
#[cfg(test)]
pub(crate) use layers::LAYER_ENTRY_WORDS;
use pipelines::{interpolates, Pipelines};
pub use pipelines::{WarmDevice, WarmingDevice};
pub use tiled::PoolSize;
use tiled::{dispatch_groups, dispatch_tiles, pixel_groups_over, PooledFrame};

const BINDINGS: u32 = BINDING_NAMES.len() as u32;
/// Timestamps: before pass 1 and after each of the passes 1, 2a, 2b, 2c and 3–4 (passes 3
/// and 4 alternate band by band, so they are timed together).
const TIMED_PASSES: usize = 5;
const TIMESTAMPS: u32 = TIMED_PASSES as u32 + 1;
/// Queries in the pool: each timestamp is followed by a second one, whose value is not read.
/// lavapipe records a timestamp only when the next one (or the end of the submission) flushes
/// its queue of deferred work, and in a context that also draws (the viewer's) the queue holds
/// the timestamp until then: without the second one every pass's time lands on the next pass
/// (the viewer read 0.0 ms for pass 1 and the whole frame for the shade pass). On other drivers
/// the second write costs nothing.
const QUERIES: u32 = 2 * TIMESTAMPS;
/// The f32 bit pattern of the shader's NOT_CAST (−2.0).
const NOT_CAST_BITS: u32 = 0xC000_0000;

/// What one finished frame measured, without reading the per-pixel buffers back.
#[derive(Debug, Clone, Default)]
pub struct FrameReport {
    pub stats: RenderStats,
    /// GPU time per pass in milliseconds (empty when the queue has no timestamps).
    pub pass_ms: Vec<(&'static str, f64)>,
}

pub struct GpuRenderer {
    field: FieldBuffers,
    params_buffer: Buffer,
    frame: Option<FrameBuffers>,
    pipelines: Pipelines,
    descriptor_pool: vk::DescriptorPool,
    descriptor_set: vk::DescriptorSet,
    command_pool: vk::CommandPool,
    command_buffer: vk::CommandBuffer,
    fence: vk::Fence,
    query_pool: vk::QueryPool,
    /// A frame has been submitted and its fence not yet consumed by [`GpuRenderer::finish`].
    in_flight: bool,
    /// Bytes of the field on the device.
    pub field_bytes: usize,
    /// Bytes of the label bricks on the device (0 without labels).
    pub label_bytes: usize,
    /// Bytes of the translucent layers' fields and label map on the device.
    pub layer_bytes: usize,
    /// The translucent labels drawn over each frame (passes 3 and 4), if any.
    layers: Option<GpuLayers>,
    /// Bound where a frame's descriptor set needs a buffer no pass of it reads.
    spare: Buffer,
    pub ctx: Arc<GpuContext>,
    /// The brick layout on the device, kept for live edits ([`GpuRenderer::keep_layout`]):
    /// an edit then rebuilds only the bricks that read what changed.
    edit_layout: Option<BrickLayout>,
    /// How many bricks the last live edit wrote into the buffers on the device, or `None` when
    /// it uploaded the field whole (a new label value, a layout that outgrew the buffers, no
    /// kept layout).
    pub last_edit_bricks: Option<usize>,
    /// The last recorded frame's tiles and bricks copied, when the bricks go through a pool.
    pooled_frame: PooledFrame,
    /// The field's bricks take at most half the memory budget, the layers the rest: from the
    /// context's [`GpuOptions::layers_beside_field`], or since
    /// [`GpuRenderer::make_room_for_layers`].
    layers_beside_field: bool,
}

/// Record a global memory barrier into `cb` (in the recording state).
fn memory_barrier(
    dev: &ash::Device,
    cb: vk::CommandBuffer,
    src: vk::AccessFlags,
    dst: vk::AccessFlags,
    src_stage: vk::PipelineStageFlags,
    dst_stage: vk::PipelineStageFlags,
) {
    let mb = [vk::MemoryBarrier::default()
        .src_access_mask(src)
        .dst_access_mask(dst)];
    // SAFETY: the caller records into a command buffer in the recording state.
    unsafe {
        dev.cmd_pipeline_barrier(
            cb,
            src_stage,
            dst_stage,
            vk::DependencyFlags::empty(),
            &mb,
            &[],
            &[],
        )
    };
}

impl GpuRenderer {
    /// Open the device and upload the field's brick layout.
    pub fn new(field: &Field, opts: &GpuOptions) -> Result<GpuRenderer> {
        Self::with_labels(field, None, opts)
    }

    /// Open the device and upload the field, and the labels that colour its hits when given.
    pub fn with_labels(
        field: &Field,
        labels: Option<&FieldLabels>,
        opts: &GpuOptions,
    ) -> Result<GpuRenderer> {
        let ctx = Arc::new(GpuContext::new(opts)?);
        let layout = BrickLayout::new(field);
        Self::with_layout_and_labels(ctx, field, &layout, labels)
    }

    /// Keep `layout` (the one on the device) for live edits ([`Renderer::update_field`]).
    pub fn keep_layout(&mut self, layout: BrickLayout) {
        self.edit_layout = Some(layout);
    }

    /// A renderer on an open context (the viewer shares its context with the window).
    pub fn with_layout(
        ctx: Arc<GpuContext>,
        field: &Field,
        layout: &BrickLayout,
    ) -> Result<GpuRenderer> {
        Self::with_layout_and_labels(ctx, field, layout, None)
    }

    /// A renderer on an open context, with the labels that colour the hits when given.
    pub fn with_layout_and_labels(
        ctx: Arc<GpuContext>,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
    ) -> Result<GpuRenderer> {
        let pipelines = Pipelines::new(&ctx)?;
        Self::with_pipelines(ctx, pipelines, field, layout, labels)
    }

    /// A renderer on a device opened, and with pipelines compiled, while the field was made
    /// ([`WarmDevice::start`]).
    pub fn on_warm_device(
        mut warm: WarmDevice,
        field: &Field,
        labels: Option<&FieldLabels>,
    ) -> Result<GpuRenderer> {
        let ctx = warm.ctx.clone();
        let pipelines = match warm.pipelines.take() {
            Some(p) => p,
            None => Pipelines::new(&ctx)?,
        };
        Self::with_pipelines(ctx, pipelines, field, &BrickLayout::new(field), labels)
    }

    fn with_pipelines(
        ctx: Arc<GpuContext>,
        pipelines: Pipelines,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
    ) -> Result<GpuRenderer> {
        let beside = ctx.info.layers_beside_field;
        let field_buffers =
            FieldBuffers::upload(&ctx, field, layout, labels, ctx.info.field_budget(beside))?;
        let label_bytes = field_buffers.label_bytes;
        let dev = &ctx.device;
        let params_buffer = Buffer::new(
            &ctx,
            "params",
            std::mem::size_of::<Params>() as u64,
            // Transfers write the tile of a pooled frame (`dispatch_tiles`).
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::CpuToGpu,
        )?;
        // SAFETY (this block): plain object creation on a live device with valid create infos.
        unsafe {
            let layouts = [pipelines.set_layout];
            let sizes = [vk::DescriptorPoolSize {
                ty: vk::DescriptorType::STORAGE_BUFFER,
                descriptor_count: BINDINGS,
            }];
            let descriptor_pool = dev.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default()
                    .max_sets(1)
                    .pool_sizes(&sizes),
                None,
            )?;
            let descriptor_set = dev.allocate_descriptor_sets(
                &vk::DescriptorSetAllocateInfo::default()
                    .descriptor_pool(descriptor_pool)
                    .set_layouts(&layouts),
            )?[0];
            let (command_pool, command_buffer) = ctx.command_buffer()?;
            let fence = dev.create_fence(&vk::FenceCreateInfo::default(), None)?;
            let query_pool = dev.create_query_pool(
                &vk::QueryPoolCreateInfo::default()
                    .query_type(vk::QueryType::TIMESTAMP)
                    .query_count(QUERIES),
                None,
            )?;
            let spare = Buffer::new(
                &ctx,
                "spare",
                64,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                MemoryLocation::GpuOnly,
            )?;
            Ok(GpuRenderer {
                layers_beside_field: beside,
                field: field_buffers,
                layers: None,
                spare,
                edit_layout: None,
                last_edit_bricks: None,
                pooled_frame: PooledFrame::default(),
                params_buffer,
                frame: None,
                pipelines,
                descriptor_pool,
                descriptor_set,
                command_pool,
                command_buffer,
                fence,
                query_pool,
                in_flight: false,
                field_bytes: layout.bytes(),
                label_bytes,
                layer_bytes: 0,
                ctx,
            })
        }
    }

    /// The translucent labels' opacity from now on: `opacity_of` each label value (in (0, 1):
    /// a label that becomes hidden or opaque needs its fields made again).
    pub fn set_translucent_opacity(&mut self, opacity_of: &dyn Fn(i64) -> f64) {
        if let Some(layers) = self.layers.as_mut() {
            layers.set_opacity(opacity_of);
        }
    }

    /// Draw no translucent labels from now on.
    pub fn clear_translucent(&mut self) -> Result<()> {
        if self.layers.is_some() && self.in_flight {
            self.finish()?;
        }
        if let Some(mut old) = self.layers.take() {
            // SAFETY: no frame is in flight.
            unsafe { self.ctx.device.device_wait_idle()? };
            old.destroy(&self.ctx);
        }
        self.layer_bytes = 0;
        Ok(())
    }

    /// Bytes of the brick pool on the device, and its slots, when the bricks exceed the memory
    /// budget (or the bindings) and are streamed through it.
    pub fn pool(&self) -> Option<PoolSize> {
        self.field.pool.as_ref().map(|p| PoolSize {
            bytes: p.bytes(),
            slots: p.capacity,
        })
    }

    /// Bytes of the memory budget the field's bricks may take before they go through a pool.
    fn field_budget(&self) -> u64 {
        self.ctx.info.field_budget(self.layers_beside_field)
    }

    /// Whether the field leaves the translucent labels their half of the memory budget: its
    /// bricks were placed within half of it, or fit there whole.
    pub fn leaves_room_for_layers(&self) -> bool {
        self.layers_beside_field
            || (self.field.pool.is_none()
                && self.field.brick_bytes() <= self.ctx.info.field_budget(true))
    }

    /// Where the next field's bricks go: within half the memory budget when `beside` (translucent
    /// labels are drawn beside it), else within all of it.
    pub fn set_layers_beside_field(&mut self, beside: bool) {
        self.layers_beside_field = beside;
    }

    /// Place the field's bricks within half the memory budget from now on, so that translucent
    /// labels drawn later get the other half (a viewer whose labels turn translucent): `field`
    /// (with `layout` and `labels`, what the renderer draws) is uploaded again where its
    /// bricks took more.
    pub fn make_room_for_layers(
        &mut self,
        field: &Field,
        layout: &BrickLayout,
        labels: Option<&FieldLabels>,
    ) -> Result<()> {
        let placed = self.leaves_room_for_layers();
        self.layers_beside_field = true;
        if placed {
            Ok(())
        } else {
            self.replace_field(field, layout, labels)
        }
    }

    /// How many translucent labels the renderer draws.
    pub fn translucent_count(&self) -> usize {
        self.layers.as_ref().map_or(0, |l| l.len())
    }

    /// The pipeline of `stage` for the frame's constants, compiled the first time it is asked for.
    fn pipeline(&mut self, stage: usize, key: VariantKey) -> Result<vk::Pipeline> {
        self.pipelines.get(&self.ctx, stage, key)
    }

    /// Record and submit a frame without waiting for it; [`GpuRenderer::is_done`] polls it and
    /// [`GpuRenderer::finish`] collects it. One frame at a time.
    pub fn submit(&mut self, s: &RenderSettings) -> Result<()> {
        if self.in_flight {
            bail!("a frame is already in flight");
        }
        let (w, h) = (s.width, s.height);
        if w == 0 || h == 0 || w * h > u32::MAX as usize / 16 {
            bail!("image {w}x{h} is not a size the GPU backend can draw");
        }
        self.ensure_frame_buffers(w, h)?;
        let f = &self.field;
        let mut params = Params::new(s, &f.world_to_index, f.field_dims, f.brick_dims);
        if f.label_values.is_some() {
            params.label_bits = f.label_bits;
        }
        params.slots_per_part = f.slots_per_part;
        self.params_buffer.write(bytemuck::bytes_of(&params))?;
        if let (Some(layers), Some(frame)) = (self.layers.as_mut(), self.frame.as_ref()) {
            layers.prepare(&self.ctx, s, &frame.by_name())?;
        }
        let key = VariantKey {
            brick_parts: f.brick_parts,
            ..VariantKey::new(s.mode, s.filter, s.normals, f.label_values.is_some())
        };
        let tiles = match &self.field.pool {
            Some(pool) => pool.plan(s)?,
            None => Vec::new(),
        };
        let copied = |r: &Self| r.field.pool.as_ref().map_or(0, |p| p.copied);
        let before = copied(self);
        self.record(s, key, &tiles)?;
        // The layers' pools count with the field's.
        let layers = self
            .layers
            .as_ref()
            .map(|l| l.pooled_frame)
            .unwrap_or_default();
        self.pooled_frame = PooledFrame {
            tiles: tiles.len() as u64 + layers.tiles,
            bricks_streamed: copied(self) - before + layers.bricks_streamed,
        };
        let cbs = [self.command_buffer];
        // SAFETY: the command buffer is fully recorded; the fence is unsignalled (reset by
        // `finish` or never used).
        unsafe {
            self.ctx.device.queue_submit(
                self.ctx.queue,
                &[vk::SubmitInfo::default().command_buffers(&cbs)],
                self.fence,
            )?;
        }
        self.in_flight = true;
        Ok(())
    }

    /// Has the submitted frame finished? (False when none is in flight.)
    pub fn is_done(&self) -> Result<bool> {
        if !self.in_flight {
            return Ok(false);
        }
        // SAFETY: the fence belongs to this device.
        Ok(unsafe { self.ctx.device.get_fence_status(self.fence) }?)
    }

    pub fn in_flight(&self) -> bool {
        self.in_flight
    }

    /// Wait for the submitted frame and collect its counters and pass times.
    pub fn finish(&mut self) -> Result<FrameReport> {
        if !self.in_flight {
            bail!("no frame in flight");
        }
        // SAFETY: the fence was submitted with the frame.
        unsafe {
            self.ctx
                .device
                .wait_for_fences(&[self.fence], true, u64::MAX)?;
            self.ctx.device.reset_fences(&[self.fence])?;
        }
        self.in_flight = false;
        self.ctx.check_validation()?;
        let f = self.frame.as_ref().context("frame buffers")?;
        let counters: &[u32] = bytemuck::cast_slice(&f.counters.read()?[..4 * COUNTERS]);
        let stats = RenderStats {
            rays_cast: counters[COUNTER_RAYS] as u64,
            evaluations: counters[COUNTER_EVALUATIONS] as u64,
            candidate_cells: counters[COUNTER_CANDIDATES] as u64,
            pool_tiles: self.pooled_frame.tiles,
            bricks_streamed: self.pooled_frame.bricks_streamed,
        };
        let mut pass_ms = Vec::new();
        if let Some(ms) = self.pass_times() {
            for (name, ms) in STAGE_NAMES.iter().zip(ms) {
                pass_ms.push((*name, ms));
            }
        }
        Ok(FrameReport { stats, pass_ms })
    }

    /// The shaded image of the last finished frame on the device: RGBA8, row 0 at the top, with
    /// its width and height (for copying into an image without a read-back).
    pub fn rgba_buffer(&self) -> Option<(vk::Buffer, usize, usize)> {
        self.frame.as_ref().map(|f| (f.rgba.raw, f.width, f.height))
    }
}

impl Renderer for GpuRenderer {
    fn replace_field(&mut self, field: &Field) -> Result<()> {
        if self.field.label_values.is_some() {
            bail!("live edits of a scene with labels are not supported");
        }
        self.edit_layout = None;
        GpuRenderer::replace_field(self, field, &BrickLayout::new(field), None)
    }
    fn update_field(
        &mut self,
        field: &Field,
        changed: &VoxelBox,
        labels: Option<&FieldLabels>,
    ) -> Result<()> {
        self.edit_field(field, changed, labels)
    }
    fn set_label_colours(&mut self, colours: &[[f64; 3]]) -> Result<()> {
        self.replace_palette(colours)?;
        if let Some(layers) = self.layers.as_mut() {
            layers.set_colours(colours);
        }
        Ok(())
    }
    fn draw_translucent(
        &mut self,
        layers: &[&LabelLayer],
        map: &LabelMap,
        to_map: &DMat4,
    ) -> Result<Option<usize>> {
        self.clear_translucent()?;
        // The layers' bricks share the memory budget with the field's.
        let budget = self
            .ctx
            .info
            .memory_budget
            .saturating_sub(self.field.brick_bytes());
        let uploaded = GpuLayers::upload(
            &self.ctx,
            self.pipelines.set_layout,
            layers,
            map,
            to_map,
            budget,
        )?;
        self.layer_bytes = uploaded.bytes;
        self.layers = Some(uploaded);
        Ok(Some(self.layer_bytes))
    }

    fn name(&self) -> String {
        format!(
            "gpu: {} ({})",
            self.ctx.info.name,
            self.ctx.info.kind_name()
        )
    }

    fn render(&mut self, s: &RenderSettings) -> Result<Frame> {
        let t = Instant::now();
        if self.in_flight {
            self.finish()?;
        }
        self.submit(s)?;
        let report = self.finish()?;
        let mut frame = self.read_frame(s, report)?;
        frame
            .timings
            .push(("frame", t.elapsed().as_secs_f64() * 1e3));
        Ok(frame)
    }
}

impl Drop for GpuRenderer {
    fn drop(&mut self) {
        let ctx = &self.ctx;
        // SAFETY: wait for the device, then destroy what this renderer created; the context
        // (declared last) is dropped after this.
        unsafe {
            let _ = ctx.device.device_wait_idle();
            if let Some(mut f) = self.frame.take() {
                f.destroy(ctx);
            }
            self.field.destroy(ctx);
            if let Some(mut layers) = self.layers.take() {
                layers.destroy(ctx);
            }
            self.spare.destroy(ctx);
            self.params_buffer.destroy(ctx);
            ctx.device.destroy_query_pool(self.query_pool, None);
            ctx.device.destroy_fence(self.fence, None);
            ctx.device.destroy_command_pool(self.command_pool, None);
            ctx.device
                .destroy_descriptor_pool(self.descriptor_pool, None);
            self.pipelines.destroy(ctx);
        }
    }
}
