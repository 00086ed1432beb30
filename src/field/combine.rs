//! `f = combine(g, h)`: the gray value of each voxel (SPEC §2).
//!
//! `f = g + w · sign(g) · (h/26 − c)`. The `h` term pulls isolated voxels towards the other side
//! (a lone inside voxel, h = 0, becomes positive and vanishes) and bends the field near edges and
//! corners of the mask so that the zero set of the tricubic interpolant comes closer to the
//! smooth surface the mask was cut from. Because the term carries the sign of `g`, a flat wall
//! (h = 17 on both sides of it) stays exactly halfway between its two voxel layers.
//!
//! `w` and `c` were fitted by least squares of `sign(g)·(d − g)` against `h/26` over the
//! boundary voxels (|g| ≤ √3/2) of voxelized spheres and tori whose true signed distance `d` is
//! known (`tricast calibrate`; shapes distinct from the test volumes). See README.md.

/// Weight of the `h` term; 0 gives the pure distance field `g`.
pub const DEFAULT_H_WEIGHT: f64 = 2.08;
/// The neighbour share at which the `h` term is zero.
pub const DEFAULT_H_OFFSET: f64 = 0.694;

/// Which field the surface is the zero set of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldKind {
    /// The raw mask as ±1/2 (the paper's Fig. 5a).
    Binary,
    /// Distance `g` combined with the neighbour count `h` (the paper's Fig. 5b).
    Gray { h_weight: f64, h_offset: f64 },
    /// The sign-constrained smooth field (`field::smooth`): minimal curvature energy subject to
    /// f ≤ −margin at inside and f ≥ +margin at outside voxel centres.
    Smooth { margin: f64 },
}

impl Default for FieldKind {
    fn default() -> Self {
        FieldKind::Gray {
            h_weight: DEFAULT_H_WEIGHT,
            h_offset: DEFAULT_H_OFFSET,
        }
    }
}

impl FieldKind {
    pub fn name(&self) -> &'static str {
        match self {
            FieldKind::Binary => "binary",
            FieldKind::Gray { .. } => "gray",
            FieldKind::Smooth { .. } => "smooth",
        }
    }
}

/// [`combine`] in place on block grids of one layout: `g` becomes `f` (saves the
/// preprocessing peak a second grid).
pub fn combine_in_place(g: &mut BlockGrid<f32>, h: &BlockGrid<u8>, h_weight: f64, h_offset: f64) {
    g.zip_in_place(h, |g, h| combined(g, h, h_weight, h_offset));
}

use super::block_grid::BlockGrid;

/// Combine distance and neighbour count voxel by voxel.
pub fn combine(g: &[f32], h: &[u8], h_weight: f64, h_offset: f64) -> Vec<f32> {
    use rayon::prelude::*;
    g.par_iter()
        .zip(h)
        .map(|(&g, &h)| combined(g, h, h_weight, h_offset))
        .collect()
}

/// One voxel's `f`, computed in double and stored in single precision.
#[inline]
fn combined(g: f32, h: u8, h_weight: f64, h_offset: f64) -> f32 {
    let g = g as f64;
    (g + h_weight * g.signum() * (h as f64 / 26.0 - h_offset)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Field, PAD};
    use crate::volume::Mask;
    use glam::DMat4;

    #[test]
    fn lone_voxels_vanish() {
        // A lone inside voxel in empty space and a lone outside voxel in a solid block.
        let m = Mask::from_fn([9, 9, 9], DMat4::IDENTITY, |i, j, k| (i, j, k) == (4, 4, 4));
        let f = Field::from_mask(&m, FieldKind::default());
        assert!(
            f.values.to_dense().iter().all(|&v| v > 0.0),
            "a lone inside voxel must vanish"
        );
        let m = Mask::from_fn([9, 9, 9], DMat4::IDENTITY, |i, j, k| (i, j, k) != (4, 4, 4));
        let f = Field::from_mask(&m, FieldKind::default());
        let p = PAD + 4;
        assert!(f.get(p, p, p) < 0.0, "a lone outside voxel must fill in");
    }

    #[test]
    fn flat_wall_stays_halfway() {
        let m = Mask::from_fn([10, 8, 8], DMat4::IDENTITY, |i, _, _| i < 5);
        let f = Field::from_mask(&m, FieldKind::default());
        let (j, k) = (PAD + 4, PAD + 4);
        // Symmetric about the plane between x = 4 and x = 5 (mask index).
        for d in 0..3 {
            let a = f.get(PAD + 4 - d, j, k);
            let b = f.get(PAD + 5 + d, j, k);
            assert!((a + b).abs() < 1e-12, "layer {d}: {a} vs {b}");
        }
        // Hand value: g = 1/2, h = 17: f = 1/2 + 2.1 (17/26 - 0.7), stored in single precision.
        let want = 0.5 + DEFAULT_H_WEIGHT * (17.0 / 26.0 - DEFAULT_H_OFFSET);
        assert_eq!(f.get(PAD + 5, j, k), want as f32 as f64);
    }

    #[test]
    fn weight_zero_is_pure_distance() {
        let g = [-1.5, -0.5, 0.5, 2.0];
        let h = [26, 17, 9, 26];
        assert_eq!(combine(&g, &h, 0.0, 0.7), g.to_vec());
        let f = combine(&g, &h, 1.0, 0.5);
        let mut in_place = BlockGrid::from_dense([4, 1, 1], &g);
        combine_in_place(
            &mut in_place,
            &BlockGrid::from_dense([4, 1, 1], &h),
            1.0,
            0.5,
        );
        assert_eq!(in_place.to_dense(), f);
        assert_eq!(f[0], -2.0);
        assert_eq!(f[2], (0.5 + (9.0 / 26.0 - 0.5)) as f32);
    }
}
