//! Recording a pass over the image or tile by tile (the brick pool, `gpu::brick_pool`): the
//! workgroups that cover a rectangle of pixels, and the loop that makes each tile's bricks
//! resident and writes its rectangle into the parameters before its dispatch.

use super::{memory_barrier, FieldBuffers};
use crate::gpu::params::TILE_OFFSET;
use crate::gpu::tiles::Tile;
use crate::render::Mode;
use ash::vk;

/// What a frame drawn through the brick pool did.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct PooledFrame {
    pub(super) tiles: u64,
    pub(super) bricks_streamed: u64,
}

/// The brick pool on the device, when the bricks exceed the memory budget or the bindings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolSize {
    pub bytes: usize,
    /// Bricks it holds at once.
    pub slots: usize,
}

/// Workgroups of pass 1 for a mode: only the pixels it casts.
fn cast_groups(mode: Mode, w: usize, h: usize) -> (u32, u32) {
    let (gw, gh) = match mode {
        Mode::Step | Mode::Full => (w, h),
        Mode::HitInterp | Mode::HitInterpEdges => (w.div_ceil(2), h),
        Mode::Coarse3 => (w.div_ceil(3), h.div_ceil(3)),
    };
    (gw.div_ceil(8) as u32, gh.div_ceil(8) as u32)
}

/// The workgroups (x0, y0, x1, y1, exclusive) of pass 1's grid for a mode whose pixels lie in
/// `rect` (and a few more: the passes skip pixels outside their tile).
pub(super) fn cast_groups_over(mode: Mode, rect: [usize; 4], w: usize, h: usize) -> [u32; 4] {
    let [x0, y0, x1, y1] = rect;
    let (gx0, gx1, gy0, gy1) = match mode {
        Mode::Step | Mode::Full => (x0, x1, y0, y1),
        Mode::HitInterp | Mode::HitInterpEdges => (x0 / 2, x1.div_ceil(2), y0, y1),
        // A block's centre is 3b + 1, or the last pixel.
        Mode::Coarse3 => (
            (x0 / 3).saturating_sub(1),
            x1 / 3 + 2,
            (y0 / 3).saturating_sub(1),
            y1 / 3 + 2,
        ),
    };
    let all = cast_groups(mode, w, h);
    [
        (gx0 / 8) as u32,
        (gy0 / 8) as u32,
        (gx1.div_ceil(8) as u32).min(all.0),
        (gy1.div_ceil(8) as u32).min(all.1),
    ]
}

/// Record `dispatch` once (`None`: no pool, the whole image), or once per tile, each tile's
/// bricks made resident and its rectangle written into the parameters first; the tiles in
/// reverse when `reverse` (the last tile's bricks are then still in the pool). Then the
/// parameters' tile is `root` again (the drawn rows), for the passes that follow.
#[allow(clippy::too_many_arguments)]
pub(super) fn dispatch_tiles(
    dev: &ash::Device,
    cb: vk::CommandBuffer,
    field: &mut FieldBuffers,
    params: vk::Buffer,
    tiles: &[Tile],
    root: [u32; 4],
    reverse: bool,
    dispatch: impl Fn(Option<&Tile>),
) {
    if tiles.is_empty() {
        dispatch(None);
        return;
    }
    let compute = vk::PipelineStageFlags::COMPUTE_SHADER;
    let transfer = vk::PipelineStageFlags::TRANSFER;
    let read = vk::AccessFlags::SHADER_READ;
    let write = vk::AccessFlags::TRANSFER_WRITE;
    for k in 0..tiles.len() {
        let tile = &tiles[if reverse { tiles.len() - 1 - k } else { k }];
        memory_barrier(dev, cb, read, write, compute, transfer);
        field.make_resident(dev, cb, tile);
        let rect = tile.rect.map(|v| v as u32);
        // SAFETY: recording; the parameters' buffer allows transfers into it.
        unsafe { dev.cmd_update_buffer(cb, params, TILE_OFFSET, bytemuck::bytes_of(&rect)) };
        memory_barrier(dev, cb, write, read, transfer, compute);
        dispatch(Some(tile));
    }
    memory_barrier(dev, cb, read, write, compute, transfer);
    // SAFETY: as above.
    unsafe { dev.cmd_update_buffer(cb, params, TILE_OFFSET, bytemuck::bytes_of(&root)) };
    memory_barrier(dev, cb, write, read, transfer, compute);
}

/// The workgroups (8×8 pixels; x0, y0, x1, y1, exclusive) of a pass over every pixel that cover
/// `rect`.
pub(super) fn pixel_groups_over(rect: [usize; 4]) -> [u32; 4] {
    let [x0, y0, x1, y1] = rect;
    [
        (x0 / 8) as u32,
        (y0 / 8) as u32,
        x1.div_ceil(8) as u32,
        y1.div_ceil(8) as u32,
    ]
}

/// Record a dispatch of the workgroups `g` (x0, y0, x1, y1, exclusive): a plain one from the
/// origin, else one with a base (the pipeline has DISPATCH_BASE).
pub(super) fn dispatch_groups(dev: &ash::Device, cb: vk::CommandBuffer, g: [u32; 4]) {
    let [x0, y0, x1, y1] = g;
    // SAFETY: the caller records into a command buffer in the recording state, with a compute
    // pipeline bound.
    unsafe {
        if x0 == 0 && y0 == 0 {
            dev.cmd_dispatch(cb, x1, y1, 1);
        } else {
            dev.cmd_dispatch_base(cb, x0, y0, 0, x1 - x0, y1 - y0, 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_whole_image_is_the_whole_grid() {
        for mode in Mode::ALL {
            for (w, h) in [(300, 300), (97, 61), (8, 8), (1, 3)] {
                let (gw, gh) = cast_groups(mode, w, h);
                assert_eq!(cast_groups_over(mode, [0, 0, w, h], w, h), [0, 0, gw, gh]);
                let full = (w.div_ceil(8) as u32, h.div_ceil(8) as u32);
                assert_eq!(pixel_groups_over([0, 0, w, h]), [0, 0, full.0, full.1]);
            }
        }
    }
}
