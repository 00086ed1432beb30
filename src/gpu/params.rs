//! The per-frame parameter block of `shaders/common.wgsl` (`Params`): 26 rows of 16 bytes, 13 of
//! them a vector of three and a named scalar, then the clipping planes and the tile (the same layout in
//! std140 and std430; pinned against naga's layout by a test). It is bound as a read-only storage buffer, not a uniform buffer:
//! lavapipe (Mesa 22.3) inlines uniform-buffer values into the shaders and keeps a compiled
//! variant per set of values, so a uniform block that changes every frame made memory grow by
//! about 1.3 MiB per dispatch (measured; see BENCHMARKS.md).

use crate::render::{RenderSettings, MAX_CLIP_PLANES};
use glam::{DMat4, DVec3};

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Params {
    pub eye_world: [f32; 3],
    /// Sample spacing of the stepped mode (voxels).
    pub step_size: f32,
    pub eye_index: [f32; 3],
    /// The fill pass's edge test (`render::EDGE_FACTOR`).
    pub edge_factor: f32,
    pub cam_fwd: [f32; 3],
    /// A pixel's footprint per unit of t (world).
    pub footprint: f32,
    /// Pre-scaled by tan(fov/2)·aspect.
    pub cam_right: [f32; 3],
    /// 1: the light comes from the eye; 0: from `light_dir`.
    pub headlight: u32,
    /// Pre-scaled by tan(fov/2).
    pub cam_up: [f32; 3],
    pub ambient: f32,
    /// Columns of the world → field-index linear map.
    pub w2i_x: [f32; 3],
    pub diffuse: f32,
    pub w2i_y: [f32; 3],
    pub specular: f32,
    pub w2i_z: [f32; 3],
    pub shininess: f32,
    pub field_dims: [u32; 3],
    pub width: u32,
    pub brick_dims: [u32; 3],
    pub height: u32,
    pub light_dir: [f32; 3],
    /// How many of the clipping planes are in use.
    pub clip_planes: u32,
    pub colour: [f32; 3],
    /// Slots per brick-value binding (`BRICK_PARTS` > 1; set by the renderer).
    pub slots_per_part: u32,
    pub background: [f32; 3],
    /// Bits per label index in the label bricks (set by the renderer).
    pub label_bits: u32,
    /// The clipping planes in index space (normal xyz, offset; `clip_planes` of them) and in
    /// world space (unit normal, offset), for the cast and the caps.
    pub clip_index: [[f32; 4]; MAX_CLIP_PLANES],
    pub clip_world: [[f32; 4]; MAX_CLIP_PLANES],
    /// The pixels (x0, y0, x1, y1, exclusive) the passes draw: the whole image, or one tile of
    /// it when the bricks go through a pool (`gpu::tiles`).
    pub tile: [u32; 4],
}

fn v3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn u3(v: [usize; 3]) -> [u32; 3] {
    v.map(|x| x as u32)
}

fn v4(v: DVec3, w: f32) -> [f32; 4] {
    [v.x as f32, v.y as f32, v.z as f32, w]
}

impl Params {
    pub fn new(
        s: &RenderSettings,
        world_to_index: &DMat4,
        field_dims: [usize; 3],
        brick_dims: [usize; 3],
    ) -> Params {
        let cam = s.camera;
        let (fwd, right, up) = cam.basis();
        let tan = (cam.fov_y_deg.to_radians() * 0.5).tan();
        let aspect = s.width as f64 / s.height as f64;
        let lin = glam::DMat3::from_mat4(*world_to_index);
        let sh = s.shading;
        let mut clip_index = [[0.0; 4]; MAX_CLIP_PLANES];
        let mut clip_world = [[0.0; 4]; MAX_CLIP_PLANES];
        for (k, p) in s.clip.iter().take(MAX_CLIP_PLANES).enumerate() {
            let ip = p.to_index(world_to_index);
            clip_index[k] = v4(ip.normal, ip.offset as f32);
            clip_world[k] = v4(p.normal, p.offset as f32);
        }
        Params {
            eye_world: v3(cam.eye),
            step_size: s.step_size as f32,
            eye_index: v3(world_to_index.transform_point3(cam.eye)),
            edge_factor: crate::render::EDGE_FACTOR as f32,
            cam_fwd: v3(fwd),
            footprint: (2.0 * tan / s.height as f64) as f32,
            cam_right: v3(right * tan * aspect),
            headlight: u32::from(sh.light_dir.is_none()),
            cam_up: v3(up * tan),
            ambient: sh.ambient as f32,
            w2i_x: v3(lin.x_axis),
            diffuse: sh.diffuse as f32,
            w2i_y: v3(lin.y_axis),
            specular: sh.specular as f32,
            w2i_z: v3(lin.z_axis),
            shininess: sh.shininess as f32,
            field_dims: u3(field_dims),
            width: s.width as u32,
            brick_dims: u3(brick_dims),
            height: s.height as u32,
            light_dir: v3(sh.light_dir.unwrap_or(DVec3::Z)),
            clip_planes: s.clip.len().min(MAX_CLIP_PLANES) as u32,
            colour: sh.colour.map(|c| c as f32),
            slots_per_part: 0,
            background: sh.background.map(|c| c as f32),
            label_bits: 0,
            clip_index,
            clip_world,
            tile: s.drawn_rect().map(|v| v as u32),
        }
    }
}

/// Byte offset of [`Params::tile`], which the renderer rewrites between tiles.
pub const TILE_OFFSET: u64 = std::mem::offset_of!(Params, tile) as u64;

/// A translucent layer's own parameters (`LayerParams` in shaders/common.wgsl): its field
/// index space → the label map's index space (rows of the affine), the map's size, the layer's
/// palette index, its opacity and the rows per band of the crossing lists. Pinned against
/// naga's layout by a test.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LayerParams {
    pub to_map_x: [f32; 4],
    pub to_map_y: [f32; 4],
    pub to_map_z: [f32; 4],
    pub map_dims: [u32; 3],
    pub label: u32,
    pub alpha: f32,
    pub band_rows: u32,
    /// WGSL rounds the struct up to its 16-byte alignment.
    pub _end: [u32; 2],
}

impl LayerParams {
    /// For a layer whose field index → map index is `to_map`, in a map of `map_dims`.
    pub fn new(to_map: &DMat4, map_dims: [usize; 3], label: u16, alpha: f64) -> LayerParams {
        let row = |r: usize| {
            let r = to_map.row(r);
            [r.x as f32, r.y as f32, r.z as f32, r.w as f32]
        };
        LayerParams {
            to_map_x: row(0),
            to_map_y: row(1),
            to_map_z: row(2),
            map_dims: u3(map_dims),
            label: label as u32,
            alpha: alpha as f32,
            band_rows: 0,
            _end: [0; 2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The member names and byte offsets of `Params`, in declaration order.
    macro_rules! members {
        ($($field:ident),* $(,)?) => {
            [$((stringify!($field), std::mem::offset_of!(Params, $field) as u32)),*]
        };
    }

    /// The Rust struct has the WGSL struct's members, in its order, at the offsets naga gives
    /// them (build.rs), and its size.
    #[test]
    fn the_layout_is_the_wgsl_one() {
        let rust = members!(
            eye_world,
            step_size,
            eye_index,
            edge_factor,
            cam_fwd,
            footprint,
            cam_right,
            headlight,
            cam_up,
            ambient,
            w2i_x,
            diffuse,
            w2i_y,
            specular,
            w2i_z,
            shininess,
            field_dims,
            width,
            brick_dims,
            height,
            light_dir,
            clip_planes,
            colour,
            slots_per_part,
            background,
            label_bits,
            clip_index,
            clip_world,
            tile,
        );
        assert_eq!(
            rust.as_slice(),
            crate::gpu::shaders::interface::WGSL_PARAMS_MEMBERS
        );
        assert_eq!(
            std::mem::size_of::<Params>() as u32,
            crate::gpu::shaders::interface::WGSL_PARAMS_SIZE
        );
        let wgsl = include_str!("../../shaders/common.wgsl");
        assert!(wgsl.contains(&format!("array<vec4<f32>, {MAX_CLIP_PLANES}>")));
    }

    #[test]
    fn the_layer_layout_is_the_wgsl_one() {
        let rust = [
            (
                "to_map_x",
                std::mem::offset_of!(LayerParams, to_map_x) as u32,
            ),
            (
                "to_map_y",
                std::mem::offset_of!(LayerParams, to_map_y) as u32,
            ),
            (
                "to_map_z",
                std::mem::offset_of!(LayerParams, to_map_z) as u32,
            ),
            (
                "map_dims",
                std::mem::offset_of!(LayerParams, map_dims) as u32,
            ),
            ("label", std::mem::offset_of!(LayerParams, label) as u32),
            ("alpha", std::mem::offset_of!(LayerParams, alpha) as u32),
            (
                "band_rows",
                std::mem::offset_of!(LayerParams, band_rows) as u32,
            ),
        ];
        assert_eq!(
            rust.as_slice(),
            crate::gpu::shaders::interface::WGSL_LAYER_PARAMS_MEMBERS
        );
        assert_eq!(
            std::mem::size_of::<LayerParams>() as u32,
            crate::gpu::shaders::interface::WGSL_LAYER_PARAMS_SIZE
        );
    }
}
