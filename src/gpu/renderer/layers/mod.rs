//! Translucent labels on the device (passes 3 and 4 of shaders/layer.wgsl and blend.wgsl):
//! each layer's field uploaded as bricks of its own, with its own `Params` (its field's index
//! space, its colour), `LayerParams` and descriptor set; the label map of every visible label
//! once, for the interfaces. Per frame, one band of image rows at a time: each layer is
//! dispatched over the pixels its grid covers and keeps its crossings in the pixels' lists
//! (nearest first), then the lists are blended over the opaque frame. The CPU twin is
//! `cpu::composite`; the lists keep a ray's [`LAYER_CROSSINGS`] nearest crossings, as it does.
//! Beyond the GPU memory budget the layers' bricks go through one brick pool they share
//! (`placement`), each layer drawn tile by tile. Files: `map_crop` (the part of the label map
//! the rays reach), `placement` (whole or pooled).

use super::*;
use crate::cpu::composite::LAYER_CROSSINGS;
use crate::field::label_layers::LabelLayer;
use crate::gpu::brick_pool::BrickPool;
use crate::gpu::params::LayerParams;
use crate::gpu::shaders::{BLEND, LAYER};
use crate::gpu::tiles::screen_rect;
use crate::volume::LabelMap;
use glam::DMat4;
use map_crop::{grid_corners, MapCrop};
use placement::placement;

mod map_crop;
mod placement;

/// Words per list entry (the shaders' LAYER_ENTRY_WORDS): t, the shaded RGBA8, the opacity.
pub(crate) const LAYER_ENTRY_WORDS: usize = 3;
/// Bytes of one pixel's crossing list and count.
const LIST_BYTES: usize = 4 * (LAYER_ENTRY_WORDS * LAYER_CROSSINGS + 1);
/// The most bytes the lists of one band take (less where the device binds less).
const LIST_BUDGET: u64 = 64 << 20;

/// One translucent label on the device.
struct GpuLayer {
    field: FieldBuffers,
    params: Buffer,
    layer_params: Buffer,
    set: vk::DescriptorSet,
    /// The corners of its grid in world space (its rays never leave that box).
    corners: [DVec3; 8],
    colour: [f64; 3],
    /// Palette index and value of its label.
    index: u16,
    value: i64,
    /// Its parameters but the band's rows (its opacity may change between frames).
    base: LayerParams,
    /// The pixels this frame's camera shows its grid in: x0, y0, x1, y1 (exclusive), or
    /// `None` when it is out of view.
    rect: Option<[usize; 4]>,
    /// When its bricks go through a pool: this frame's tiles in each band of rows.
    band_tiles: Vec<Vec<Tile>>,
}

/// The crossing lists of one band of rows.
struct Lists {
    counts: Buffer,
    entries: Buffer,
    width: usize,
    band_rows: usize,
}

/// The translucent layers on the device.
pub(super) struct GpuLayers {
    layers: Vec<GpuLayer>,
    map: Buffer,
    pool: vk::DescriptorPool,
    lists: Option<Lists>,
    /// The descriptor sets point at the frame's buffers and the lists of now (false after
    /// either is made again).
    pub(super) sets_written: bool,
    /// Bytes of the layers' fields and the map on the device.
    pub(super) bytes: usize,
    /// The pixels the frame draws (the pooled layers' tile between their tiles).
    root: [u32; 4],
    /// Layers whose bricks go through the shared pool.
    pooled_layers: usize,
    /// The last recorded frame's tiles and bricks copied into the layers' pools.
    pub(super) pooled_frame: PooledFrame,
}

/// Rows per band for an image `w` pixels wide and `h` high: a multiple of 8 (the workgroups'
/// height), as many as `budget` bytes of lists hold, at least 8, at most the image's.
fn band_rows(w: usize, h: usize, budget: u64) -> usize {
    let rows = (budget / (w * LIST_BYTES) as u64) as usize / 8 * 8;
    rows.clamp(8, h.div_ceil(8) * 8)
}

/// The pixels (x0, y0, x1, y1, exclusive) of a layer's screen rectangle `rect` within the drawn
/// pixels `root` and the band of `rows` rows from `y0`; `None` when empty.
fn band_part(rect: [usize; 4], root: [u32; 4], y0: usize, rows: usize) -> Option<[usize; 4]> {
    let root = root.map(|v| v as usize);
    let part = [
        rect[0].max(root[0]),
        rect[1].max(root[1]).max(y0),
        rect[2].min(root[2]),
        rect[3].min(root[3]).min(y0 + rows),
    ];
    (part[0] < part[2] && part[1] < part[3]).then_some(part)
}

impl GpuLayers {
    /// Upload `layers` (fields in their own index spaces), and `map` (every visible label's
    /// palette indices), whose index space is `to_map` from world; their bricks within `budget`
    /// bytes of device memory (beyond it through one shared pool: [`placement`]).
    pub(super) fn upload(
        ctx: &GpuContext,
        set_layout: vk::DescriptorSetLayout,
        layers: &[&LabelLayer],
        map: &LabelMap,
        to_map: &DMat4,
        budget: u64,
    ) -> Result<GpuLayers> {
        let dev = &ctx.device;
        let count = layers.len().max(1) as u32;
        let sizes = [vk::DescriptorPoolSize {
            ty: vk::DescriptorType::STORAGE_BUFFER,
            descriptor_count: BINDINGS * count,
        }];
        // SAFETY: object creation on a live device with valid create infos.
        let pool = unsafe {
            dev.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default()
                    .max_sets(count)
                    .pool_sizes(&sizes),
                None,
            )?
        };
        // The map where the layers' rays go (their grids): a crop of it.
        let crop = MapCrop::around(layers, map, to_map);
        let mut packed = crop.packed(map);
        packed.push(0);
        let to_map = DMat4::from_translation(-crop.start_f64()) * *to_map;
        let to_map = &to_map;
        let mut out = GpuLayers {
            layers: Vec::with_capacity(layers.len()),
            map: super::super::buffer::upload(ctx, "label map", bytemuck::cast_slice(&packed))?,
            pool,
            lists: None,
            sets_written: false,
            bytes: 4 * packed.len(),
            root: [0; 4],
            pooled_layers: 0,
            pooled_frame: PooledFrame::default(),
        };
        if let Err(e) = out.add_layers(ctx, set_layout, layers, &crop, to_map, budget) {
            out.destroy(ctx);
            return Err(e);
        }
        Ok(out)
    }

    /// Upload each of `layers` with its own parameters and descriptor set.
    fn add_layers(
        &mut self,
        ctx: &GpuContext,
        set_layout: vk::DescriptorSetLayout,
        layers: &[&LabelLayer],
        crop: &MapCrop,
        to_map: &DMat4,
        budget: u64,
    ) -> Result<()> {
        let dev = &ctx.device;
        let layouts: Vec<BrickLayout> = layers.iter().map(|l| BrickLayout::new(&l.field)).collect();
        let slot = BrickPool::slot_bytes(0);
        let needs: Vec<u64> = layouts.iter().map(|l| l.slots() as u64 * slot).collect();
        let place = placement(&needs, budget);
        let pool_slots = (place.pool_bytes / slot) as usize;
        if place.whole.contains(&false) && pool_slots == 0 {
            bail!(
                "the translucent labels' bricks ({:.1} MiB) do not fit the {:.1} MiB of the GPU memory budget left beside the opaque labels': raise --gpu-memory",
                needs.iter().sum::<u64>() as f64 / 1048576.0,
                budget as f64 / 1048576.0,
            );
        }
        // The layer whose field owns the shared pool's slots.
        let mut owner: Option<usize> = None;
        for (k, (layer, layout)) in layers.iter().zip(&layouts).enumerate() {
            // First what fails without leaving anything to free (the pool frees its sets).
            let set_layouts = [set_layout];
            // SAFETY: the pool was made for one set per layer.
            let set = unsafe {
                dev.allocate_descriptor_sets(
                    &vk::DescriptorSetAllocateInfo::default()
                        .descriptor_pool(self.pool)
                        .set_layouts(&set_layouts),
                )?[0]
            };
            let field = &layer.field;
            let small = |name, bytes: usize| {
                Buffer::new(
                    ctx,
                    name,
                    bytes as u64,
                    // Transfers write the tile of a pooled layer (`dispatch_tiles`).
                    vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
                    MemoryLocation::CpuToGpu,
                )
            };
            let mut params = small("layer params", std::mem::size_of::<Params>())?;
            let mut layer_params = match small("layer", std::mem::size_of::<LayerParams>()) {
                Ok(b) => b,
                Err(e) => {
                    params.destroy(ctx);
                    return Err(e);
                }
            };
            let uploaded = match owner {
                _ if place.whole[k] => FieldBuffers::upload(ctx, field, layout, None, needs[k]),
                None => FieldBuffers::upload_pooled(ctx, field, layout, pool_slots),
                Some(o) => FieldBuffers::sharing_slots(ctx, field, layout, &self.layers[o].field),
            };
            let buffers = match uploaded {
                Ok(b) => b,
                Err(e) => {
                    params.destroy(ctx);
                    layer_params.destroy(ctx);
                    return Err(e.context(format!("translucent label {}", layer.label.value)));
                }
            };
            if place.whole[k] || owner.is_none() {
                self.bytes += buffers.brick_bytes() as usize;
            }
            if !place.whole[k] {
                owner.get_or_insert(self.layers.len());
                self.pooled_layers += 1;
            }
            let label = layer.label;
            self.layers.push(GpuLayer {
                field: buffers,
                params,
                layer_params,
                set,
                corners: grid_corners(field),
                colour: label.colour,
                index: label.index,
                value: label.value,
                base: LayerParams::new(
                    &(*to_map * field.affine),
                    crop.dims(),
                    label.index,
                    label.opacity,
                ),
                rect: None,
                band_tiles: Vec::new(),
            });
        }
        Ok(())
    }

    /// Give label palette index `i` colour `colours[i]`.
    pub(super) fn set_colours(&mut self, colours: &[[f64; 3]]) {
        for l in &mut self.layers {
            if let Some(&c) = colours.get(l.index as usize) {
                l.colour = c;
            }
        }
    }

    /// Give each layer the opacity `opacity_of` its label's value (in (0, 1)).
    pub(super) fn set_opacity(&mut self, opacity_of: &dyn Fn(i64) -> f64) {
        for l in &mut self.layers {
            l.base.alpha = opacity_of(l.value) as f32;
        }
    }

    pub(super) fn len(&self) -> usize {
        self.layers.len()
    }

    /// Write the layers' parameters for frame `s`, and their descriptor sets when the frame's
    /// buffers (`frame_bufs`, by binding name) or the lists were made again; the lists are made
    /// for the frame's size when needed.
    pub(super) fn prepare(
        &mut self,
        ctx: &GpuContext,
        s: &RenderSettings,
        frame_bufs: &[(&str, &Buffer)],
    ) -> Result<()> {
        let (w, h) = (s.width, s.height);
        let budget = LIST_BUDGET.min(ctx.info.max_storage_buffer_range);
        let rows = band_rows(w, h, budget);
        if self
            .lists
            .as_ref()
            .is_none_or(|l| (l.width, l.band_rows) != (w, rows))
        {
            if let Some(mut old) = self.lists.take() {
                old.counts.destroy(ctx);
                old.entries.destroy(ctx);
            }
            let pixels = (w * rows) as u64;
            let st = vk::BufferUsageFlags::STORAGE_BUFFER;
            self.lists = Some(Lists {
                counts: Buffer::new(
                    ctx,
                    "layer counts",
                    4 * pixels,
                    st | vk::BufferUsageFlags::TRANSFER_DST,
                    MemoryLocation::GpuOnly,
                )?,
                entries: Buffer::new(
                    ctx,
                    "layer entries",
                    (4 * LAYER_ENTRY_WORDS * LAYER_CROSSINGS) as u64 * pixels,
                    st,
                    MemoryLocation::GpuOnly,
                )?,
                width: w,
                band_rows: rows,
            });
            self.sets_written = false;
        }
        let lists = self.lists.as_ref().context("layer lists")?;
        self.root = s.drawn_rect().map(|v| v as u32);
        for l in &mut self.layers {
            l.rect = screen_rect(&l.corners, s);
            l.band_tiles.clear();
            if let (Some(pool), Some(rect)) = (&l.field.pool, l.rect) {
                // Each band's part of the pixels the layer covers, cut into tiles whose
                // bricks fit its pool.
                let bricks = pool.screen_rects(s);
                for y0 in (0..h).step_by(rows) {
                    let tiles = match band_part(rect, self.root, y0, rows) {
                        Some(part) => pool
                            .plan_over(&bricks, part)
                            .with_context(|| format!("translucent label {}", l.value))?,
                        None => Vec::new(),
                    };
                    l.band_tiles.push(tiles);
                }
            }
            let f = &l.field;
            let mut settings = s.clone();
            settings.shading.colour = l.colour;
            let mut params = Params::new(&settings, &f.world_to_index, f.field_dims, f.brick_dims);
            params.slots_per_part = f.slots_per_part;
            l.params.write(bytemuck::bytes_of(&params))?;
            let mut lp = l.base;
            lp.band_rows = rows as u32;
            l.layer_params.write(bytemuck::bytes_of(&lp))?;
            if self.sets_written {
                continue;
            }
            let own: [(&str, &Buffer); 12] = [
                ("P", &l.params),
                ("brick_table", &f.table),
                ("brick_values", &f.values[0]),
                ("brick_cells", &f.cells),
                ("brick_values_1", &f.values[1]),
                ("brick_values_2", &f.values[2]),
                ("brick_values_3", &f.values[3]),
                ("L", &l.layer_params),
                ("layer_map", &self.map),
                ("layer_counts", &lists.counts),
                ("layer_entries", &lists.entries),
                ("label_bricks", &f.label_bricks[0]),
            ];
            let rest = [
                ("palette", &f.palette),
                ("label_bricks_1", &f.label_bricks[1]),
                ("label_bricks_2", &f.label_bricks[2]),
                ("label_bricks_3", &f.label_bricks[3]),
            ];
            let all: Vec<(&str, &Buffer)> = own
                .into_iter()
                .chain(rest)
                .chain(frame_bufs.iter().copied())
                .collect();
            write_set(ctx, l.set, &all)?;
        }
        self.sets_written = true;
        Ok(())
    }

    /// Record passes 3 and 4 for an image `w` × `h` (after the shade pass; `pipelines`:
    /// the layer pass per brick-part count 1 and [`MAX_BRICK_PARTS`], and the blend pass).
    pub(super) fn record(
        &mut self,
        ctx: &GpuContext,
        cb: vk::CommandBuffer,
        w: usize,
        h: usize,
        pipelines: &LayerPipelines,
    ) -> Result<()> {
        let dev = &ctx.device;
        let lists = self.lists.as_ref().context("layer lists")?;
        let Some(first_set) = self.layers.first().map(|l| l.set) else {
            return Ok(());
        };
        let compute = vk::PipelineStageFlags::COMPUTE_SHADER;
        let transfer = vk::PipelineStageFlags::TRANSFER;
        let rw = vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE;
        let barrier = |src, dst, src_stage, dst_stage| {
            memory_barrier(dev, cb, src, dst, src_stage, dst_stage)
        };
        let rows = lists.band_rows;
        let copied = |layers: &[GpuLayer]| -> u64 {
            layers
                .iter()
                .filter_map(|l| l.field.pool.as_ref().map(|p| p.copied))
                .sum()
        };
        let copied_before = copied(&self.layers);
        let mut tiles = 0;
        // SAFETY (this block): all handles are live and the command buffer is recording.
        unsafe {
            for (band, y0) in (0..h).step_by(rows).enumerate() {
                let y1 = (y0 + rows).min(h);
                barrier(
                    vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
                    vk::AccessFlags::TRANSFER_WRITE,
                    compute,
                    transfer,
                );
                dev.cmd_fill_buffer(cb, lists.counts.raw, 0, vk::WHOLE_SIZE, 0);
                barrier(vk::AccessFlags::TRANSFER_WRITE, rw, transfer, compute);
                for l in &mut self.layers {
                    let Some(part) = l.rect.and_then(|r| band_part(r, self.root, y0, rows)) else {
                        continue;
                    };
                    let pipeline = if l.field.brick_parts == 1 {
                        pipelines.layer_one_part
                    } else {
                        pipelines.layer_parts
                    };
                    dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, pipeline);
                    dev.cmd_bind_descriptor_sets(
                        cb,
                        vk::PipelineBindPoint::COMPUTE,
                        pipelines.layout,
                        0,
                        &[l.set],
                        &[],
                    );
                    // Whole: one dispatch over the part. Through its pool: tile by tile, each
                    // tile's bricks made resident first (the shader skips the pixels outside
                    // the tile).
                    let band_tiles = l.band_tiles.get(band).map_or(&[][..], |t| &t[..]);
                    tiles += band_tiles.len() as u64;
                    if !band_tiles.is_empty() && self.pooled_layers > 1 {
                        // The layers drawn since wrote the shared slots.
                        l.field.forget_residency();
                    }
                    let params = l.params.raw;
                    dispatch_tiles(
                        dev,
                        cb,
                        &mut l.field,
                        params,
                        band_tiles,
                        self.root,
                        false,
                        |tile| {
                            let rect = tile.map_or(part, |t| t.rect);
                            dispatch_groups(dev, cb, pixel_groups_over(rect))
                        },
                    );
                    barrier(rw, rw, compute, compute);
                }
                dev.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, pipelines.blend);
                dev.cmd_bind_descriptor_sets(
                    cb,
                    vk::PipelineBindPoint::COMPUTE,
                    pipelines.layout,
                    0,
                    &[first_set],
                    &[],
                );
                dev.cmd_dispatch_base(
                    cb,
                    0,
                    (y0 / 8) as u32,
                    0,
                    w.div_ceil(8) as u32,
                    (y1 - y0).div_ceil(8) as u32,
                    1,
                );
            }
            barrier(rw, rw, compute, compute);
        }
        self.pooled_frame = PooledFrame {
            tiles,
            bricks_streamed: copied(&self.layers) - copied_before,
        };
        Ok(())
    }

    pub(super) fn destroy(&mut self, ctx: &GpuContext) {
        for l in &mut self.layers {
            l.field.destroy(ctx);
            l.params.destroy(ctx);
            l.layer_params.destroy(ctx);
        }
        if let Some(mut lists) = self.lists.take() {
            lists.counts.destroy(ctx);
            lists.entries.destroy(ctx);
        }
        self.map.destroy(ctx);
        // SAFETY: the sets are not in use (the renderer waits for the device first).
        unsafe { ctx.device.destroy_descriptor_pool(self.pool, None) };
    }
}

/// The pipelines passes 3 and 4 use in one frame.
pub(super) struct LayerPipelines {
    pub(super) layout: vk::PipelineLayout,
    pub(super) layer_one_part: vk::Pipeline,
    pub(super) layer_parts: vk::Pipeline,
    pub(super) blend: vk::Pipeline,
}

impl GpuRenderer {
    /// The pipelines of passes 3 and 4 for `filter`.
    pub(super) fn layer_pipelines(&mut self, filter: u32) -> Result<LayerPipelines> {
        let key = |brick_parts: u32| VariantKey {
            filter,
            brick_parts,
            ..VariantKey::new(
                Mode::Full,
                crate::render::Filter::Tricubic,
                crate::render::NormalMethod::Gradient,
                false,
            )
        };
        Ok(LayerPipelines {
            layout: self.pipelines.layout,
            layer_one_part: self.pipeline(LAYER, key(1))?,
            layer_parts: self.pipeline(LAYER, key(MAX_BRICK_PARTS as u32))?,
            blend: self.pipeline(BLEND, key(1))?,
        })
    }
}

/// Point each binding of `set` at its buffer (by the WGSL's names).
pub(super) fn write_set(
    ctx: &GpuContext,
    set: vk::DescriptorSet,
    bufs: &[(&str, &Buffer)],
) -> Result<()> {
    let mut infos = Vec::with_capacity(bufs.len());
    for (name, b) in bufs {
        let binding = binding_of(name).with_context(|| format!("no binding named {name}"))?;
        let info = [vk::DescriptorBufferInfo {
            buffer: b.raw,
            offset: 0,
            range: vk::WHOLE_SIZE,
        }];
        infos.push((binding, info));
    }
    let writes: Vec<vk::WriteDescriptorSet> = infos
        .iter()
        .map(|(binding, info)| {
            vk::WriteDescriptorSet::default()
                .dst_set(set)
                .dst_binding(*binding)
                .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                .buffer_info(info)
        })
        .collect();
    // SAFETY: the set is not in use (every frame waits for its fence).
    unsafe { ctx.device.update_descriptor_sets(&writes, &[]) };
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_hold_whole_workgroups_within_the_budget() {
        assert_eq!(band_rows(300, 300, 64 << 20), 304);
        let rows = band_rows(1920, 1080, 64 << 20);
        assert_eq!(rows % 8, 0);
        assert!(rows * 1920 * LIST_BYTES <= 64 << 20 && rows >= 8, "{rows}");
        assert_eq!(band_rows(4000, 100, 1 << 10), 8);
    }
}
