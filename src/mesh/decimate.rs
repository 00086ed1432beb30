//! Fewer triangles with a bounded error: meshoptimizer's edge-collapse simplifier (the `meshopt`
//! crate) on the mesh's positions. Collapses keep a subset of the vertices, so every vertex
//! stays on the zero set with its normal; the bound is on how far the triangles move (world
//! units). Units: world coordinates, as the mesh.

use super::Mesh;
use crate::volume::smallest_spacing;
use glam::DMat4;
use meshopt::{SimplifyOptions, VertexDataAdapter};

/// The deviation a simplification may introduce by default (`tricast mesh --max-error`), in
/// voxels of the smallest spacing.
pub const DEFAULT_MAX_ERROR_VOXELS: f64 = 0.05;

/// A simplification asked for: at most `target` triangles, unless a deviation over
/// `max_error_voxels` (voxels of the smallest spacing) would be needed first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecimateTo {
    pub target: usize,
    pub max_error_voxels: f64,
}

impl DecimateTo {
    /// Errors (one line) for a largest deviation that is not a number ≥ 0.
    pub fn new(target: usize, max_error_voxels: f64) -> Result<DecimateTo, String> {
        if !(max_error_voxels.is_finite() && max_error_voxels >= 0.0) {
            return Err(format!(
                "the largest deviation must be a number of voxels ≥ 0, not {max_error_voxels}"
            ));
        }
        Ok(DecimateTo {
            target,
            max_error_voxels,
        })
    }
}

/// What [`Mesh::decimated`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decimation {
    /// Triangles before and after.
    pub before: usize,
    pub after: usize,
    /// The simplifier's estimate of the largest deviation it introduced (world units).
    pub error: f64,
}

impl Mesh {
    /// [`Mesh::decimated`] as `to` asks, its deviation in voxels of `affine` (a field's or a
    /// mask's index → world, whose world the mesh is in).
    pub fn decimated_to(&self, to: DecimateTo, affine: &DMat4) -> (Mesh, Decimation) {
        self.decimated(to.target, to.max_error_voxels * smallest_spacing(affine))
    }

    /// At most `target` triangles (fewer where the error allows, more where `max_error`, in world
    /// units, stops the simplifier first), with the vertices that are kept.
    pub fn decimated(&self, target: usize, max_error: f64) -> (Mesh, Decimation) {
        let positions: Vec<[f32; 3]> = self
            .positions
            .iter()
            .map(|p| p.as_vec3().to_array())
            .collect();
        let bytes: &[u8] = bytemuck::cast_slice(&positions);
        let indices: Vec<u32> = self.triangles.iter().flatten().copied().collect();
        let before = self.triangles.len();
        let Ok(adapter) = VertexDataAdapter::new(bytes, 12, 0) else {
            unreachable!("12-byte positions divide the buffer")
        };
        let mut error = 0.0f32;
        let kept = meshopt::simplify(
            &indices,
            &adapter,
            3 * target.min(before),
            max_error as f32,
            SimplifyOptions::ErrorAbsolute,
            Some(&mut error),
        );
        // Only the vertices still referenced, in their old order.
        let mut remap = vec![u32::MAX; self.positions.len()];
        let mut out = Mesh::default();
        for &i in &kept {
            let i = i as usize;
            if remap[i] == u32::MAX {
                remap[i] = out.positions.len() as u32;
                out.positions.push(self.positions[i]);
                out.normals.push(self.normals[i]);
            }
        }
        out.triangles = kept
            .chunks_exact(3)
            .map(|t| {
                [
                    remap[t[0] as usize],
                    remap[t[1] as usize],
                    remap[t[2] as usize],
                ]
            })
            .collect();
        let report = Decimation {
            before,
            after: out.triangles.len(),
            error: error as f64,
        };
        (out, report)
    }
}
