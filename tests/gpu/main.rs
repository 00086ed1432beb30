//! GPU tests: the Vulkan backend against the CPU reference, with the Khronos validation layer on
//! (a validation error fails the test). Without a Vulkan device these tests FAIL, unless they were
//! built with `TRICAST_SKIP_GPU=1` (build.rs): then they are ignored and counted as such.
//!
//! `frames`: whole frames against the CPU renderer and the commands that draw them; `bricks`: the
//! bricks beyond one binding and beyond the memory budget, and live edits' uploads; `labels`:
//! label maps on the GPU. The helpers the three share are here.

mod bricks;
mod frames;
mod labels;

use std::path::{Path, PathBuf};
use tricast::field::{Field, FieldKind};
use tricast::gpu::{GpuOptions, GpuRenderer};
use tricast::render::{Camera, Frame, RenderSettings};
use tricast::volume::{self, MaskRule};

pub fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

pub fn field_of(path: &str, kind: FieldKind) -> Field {
    let vol = volume::load(&data(path)).expect("load");
    Field::from_mask(&vol.mask(MaskRule::NonZero).expect("mask"), kind)
}

pub fn gpu(field: &Field) -> GpuRenderer {
    gpu_with_labels(field, None)
}

/// The options of every GPU test: the validation layer on.
pub fn validating() -> GpuOptions {
    GpuOptions {
        validation: true,
        ..GpuOptions::default()
    }
}

/// A validating renderer of `field` whose hits take `labels`' colours.
pub fn gpu_with_labels(field: &Field, labels: Option<&tricast::field::FieldLabels>) -> GpuRenderer {
    GpuRenderer::with_labels(field, labels, &validating())
        .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)")
}

pub fn framed(field: &Field, size: usize) -> RenderSettings {
    let (lo, hi) = field.inside_bounds_world().expect("inside");
    RenderSettings::new(size, size, Camera::framing(lo, hi, 1.0))
}

/// A validating context whose largest storage binding is `limit` bytes (the device's own when
/// `None` or when that is smaller).
pub fn context_with_binding_limit(limit: Option<u64>) -> tricast::gpu::GpuContext {
    let mut ctx = tricast::gpu::GpuContext::new(&validating())
    .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)");
    if let Some(limit) = limit {
        let max = &mut ctx.info.max_storage_buffer_range;
        *max = (*max).min(limit);
    }
    ctx
}

/// The atlas's field of the labels `set` (`all`, or a list), each label coloured by the default
/// palette.
pub fn atlas_with_labels(set: &str) -> (Field, tricast::field::FieldLabels) {
    use tricast::volume::{palette_for, LabelSet};
    let vol = volume::load(&data("tests/data/dk_atlas_labels_1mm.nii.gz")).expect("load");
    let map = vol
        .label_map(&set.parse::<LabelSet>().expect("set"))
        .expect("labels");
    let mask = map.mask(vol.affine);
    let field = Field::from_mask(&mask, FieldKind::default());
    let colours = palette_for(&map, None, [0.9, 0.9, 0.9]);
    let labels = tricast::field::FieldLabels::new(map, colours).expect("labels");
    (field, labels)
}

/// Pixels whose colour, normal, hit distance or label differ between `a` and `b`.
pub fn differing_pixels(a: &Frame, b: &Frame) -> usize {
    (0..a.rgba.len())
        .filter(|&i| {
            a.rgba[i] != b.rgba[i]
                || a.normals[i] != b.normals[i]
                || a.hits[i].map(|h| h.t) != b.hits[i].map(|h| h.t)
                || a.labels.get(i) != b.labels.get(i)
        })
        .count()
}
