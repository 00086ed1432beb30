//! The per-frame parameter block of `shaders/common.wgsl` (`Params`), 29 vec4s (the same layout
//! in std140 and std430). It is bound as a read-only storage buffer, not a uniform buffer:
//! lavapipe (Mesa 22.3) inlines uniform-buffer values into the shaders and keeps a compiled
//! variant per set of values, so a uniform block that changes every frame made memory grow by
//! about 1.3 MiB per dispatch (measured; see BENCHMARKS.md).

use crate::render::{RenderSettings, MAX_CLIP_PLANES};
use glam::{DMat4, DVec3};

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Params {
    pub eye_world: [f32; 4],
    pub eye_index: [f32; 4],
    pub cam_fwd: [f32; 4],
    pub cam_right: [f32; 4],
    pub cam_up: [f32; 4],
    pub w2i_x: [f32; 4],
    pub w2i_y: [f32; 4],
    pub w2i_z: [f32; 4],
    pub field_dims: [u32; 4],
    pub brick_dims: [u32; 4],
    /// Width, height, slots per brick-value binding (`BRICK_PARTS` > 1), unused.
    pub image: [u32; 4],
    pub flags: [u32; 4],
    pub misc: [f32; 4],
    pub light: [f32; 4],
    pub material: [f32; 4],
    pub colour: [f32; 4],
    pub background: [f32; 4],
    /// The clipping planes in index space (normal xyz, offset; `flags[0]` of them) and in world
    /// space (unit normal, offset), for the cast and the caps.
    pub clip_index: [[f32; 4]; MAX_CLIP_PLANES],
    pub clip_world: [[f32; 4]; MAX_CLIP_PLANES],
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
            eye_world: v4(cam.eye, 1.0),
            eye_index: v4(world_to_index.transform_point3(cam.eye), 1.0),
            cam_fwd: v4(fwd, 0.0),
            cam_right: v4(right * tan * aspect, 0.0),
            cam_up: v4(up * tan, 0.0),
            w2i_x: v4(lin.x_axis, 0.0),
            w2i_y: v4(lin.y_axis, 0.0),
            w2i_z: v4(lin.z_axis, 0.0),
            field_dims: [
                field_dims[0] as u32,
                field_dims[1] as u32,
                field_dims[2] as u32,
                0,
            ],
            brick_dims: [
                brick_dims[0] as u32,
                brick_dims[1] as u32,
                brick_dims[2] as u32,
                (s.width * s.height) as u32,
            ],
            // The mode, filter, normals and labels are pipeline constants (shaders.rs), not
            // parameters.
            image: [s.width as u32, s.height as u32, 0, 0],
            flags: [s.clip.len().min(MAX_CLIP_PLANES) as u32, 0, 0, 0],
            misc: [
                s.step_size as f32,
                crate::render::EDGE_FACTOR as f32,
                (2.0 * tan / s.height as f64) as f32,
                if sh.light_dir.is_none() { 1.0 } else { 0.0 },
            ],
            light: v4(sh.light_dir.unwrap_or(DVec3::Z), 0.0),
            material: [
                sh.ambient as f32,
                sh.diffuse as f32,
                sh.specular as f32,
                sh.shininess as f32,
            ],
            colour: [
                sh.colour[0] as f32,
                sh.colour[1] as f32,
                sh.colour[2] as f32,
                1.0,
            ],
            background: [
                sh.background[0] as f32,
                sh.background[1] as f32,
                sh.background[2] as f32,
                1.0,
            ],
            clip_index,
            clip_world,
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
            eye_world, eye_index, cam_fwd, cam_right, cam_up, w2i_x, w2i_y, w2i_z, field_dims,
            brick_dims, image, flags, misc, light, material, colour, background, clip_index,
            clip_world,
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
}
