//! A scene's GPU renderer: which constructor its options call for (a share of the bricks, a
//! warm device, live edits), and what it put on the device.

use super::{SceneError, SceneOptions};
use crate::field::gpu_layout::BrickLayout;
use crate::field::{Field, FieldLabels};
use crate::gpu::{GpuContext, GpuRenderer, WarmingDevice};
use crate::progress::{Cancelled, NoProgress};
use std::sync::Arc;

/// The GPU's share of a scene, for messages.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceSummary {
    pub name: String,
    pub kind: String,
    pub field_bytes: usize,
    pub label_bytes: usize,
    /// The translucent labels' bricks and label map, when the GPU draws them.
    pub layer_bytes: usize,
    /// The brick pool's bytes and slots, when the bricks exceed the device memory budget and
    /// are streamed through it.
    pub pool: Option<crate::gpu::PoolSize>,
}

/// The GPU renderer of `field` (with `labels`) for `opts`, and what it put on the device.
pub(super) fn gpu_renderer(
    field: &Field,
    labels: Option<&FieldLabels>,
    opts: &SceneOptions,
    warm: Option<WarmingDevice>,
) -> Result<(GpuRenderer, DeviceSummary), SceneError> {
    let gpu_opts = opts.gpu_options();
    let device = |e: anyhow::Error| SceneError::Device(format!("{e:#}"));
    let r = if let Some(share) = &opts.share {
        // Only the bricks near the share's candidate cells go to the device.
        let ctx = Arc::new(GpuContext::new(&gpu_opts).map_err(device)?);
        let layout = match BrickLayout::new_in(field, Some(share), &NoProgress) {
            Ok(l) => l,
            Err(Cancelled) => unreachable!("NoProgress never cancels"),
        };
        GpuRenderer::with_layout_and_labels(ctx, field, &layout, labels).map_err(device)?
    } else if let Some(warm) = warm.filter(|_| !opts.editable) {
        let warm = warm.finish().map_err(device)?;
        GpuRenderer::on_warm_device(warm, field, labels).map_err(device)?
    } else if opts.editable {
        // Live edits rebuild only the bricks they change: keep the layout.
        let ctx = Arc::new(GpuContext::new(&gpu_opts).map_err(device)?);
        let layout = BrickLayout::new(field);
        let mut r =
            GpuRenderer::with_layout_and_labels(ctx, field, &layout, labels).map_err(device)?;
        r.keep_layout(layout);
        r
    } else {
        GpuRenderer::with_labels(field, labels, &gpu_opts).map_err(device)?
    };
    let summary = DeviceSummary {
        name: r.ctx.info.name.clone(),
        kind: r.ctx.info.kind_name().to_string(),
        field_bytes: r.field_bytes,
        label_bytes: r.label_bytes,
        layer_bytes: 0,
        pool: r.pool(),
    };
    Ok((r, summary))
}
