//! The scalar field the surface is the zero set of (SPEC §2): signed distance `g`, neighbour
//! count `h`, their combination `f`, border padding, and the eight Hermite derivatives per voxel.
//!
//! The field lives on the *padded* grid: the mask is surrounded by [`PAD`] layers of outside
//! voxels so a mask touching the volume border still gives a closed surface. Field index
//! `p` is mask index `p - PAD`. Values are in units of the smallest voxel spacing ("voxels"),
//! outside positive, inside negative.

pub mod block_grid;
pub mod blocks;
pub mod candidates;
pub mod chunked;
mod combine;
mod derivatives;
mod distance;
pub mod edit;
pub mod gpu_layout;
pub mod label_layers;
pub mod labels;
pub mod memory;
pub(crate) mod neighbours;
pub mod share;
pub mod smooth;
pub mod store;

pub use combine::{combine, FieldKind, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
pub use derivatives::{cell_coefficients, cell_tensor, corner_derivatives};
pub use distance::{signed_distance, signed_distance_sparse, signed_distance_with};
pub use labels::{label_rule, FieldLabels};
pub use neighbours::{
    box_counts_sparse, neighbour_count, neighbour_count_from_box_grid, neighbour_count_from_boxes,
    neighbour_count_with,
};

use crate::progress::{check, Cancelled, NoProgress, Progress};
use crate::volume::Mask;
use block_grid::BlockGrid;
use blocks::{ActiveBlocks, BLOCK};
use glam::{DMat4, DVec3};
use rayon::prelude::*;

/// Layers of outside voxels added on every side.
pub const PAD: usize = 2;

/// How far (voxels of the smallest spacing) the preprocessing computes distances: `g` is exact
/// up to this and clamped to it beyond (there only its sign matters). The renderers read field
/// values in the 4×4×4 stencils of the cells the surface can cross and of their neighbours
/// (rounding at cell faces, image-space normals): voxels within 3 steps of a voxel that has an
/// opposite neighbour, so at most `½|s| + 3|s|` away (`s` the relative spacing). The smooth
/// field also needs its band (`band`, voxels) exact.
pub fn distance_cap(mask: &Mask, band: f64) -> f64 {
    let s = relative_spacing(mask);
    let step = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
    (3.5 * step).max(band + 1.0)
}

/// A preprocessed field on the padded grid, with the affine from field index to world.
#[derive(Debug, Clone)]
pub struct Field {
    pub dims: [usize; 3],
    /// Values in single precision, per voxel near the surface and per block elsewhere
    /// ([`BlockGrid`]: memory in proportion to the surface): storage only, every reader
    /// computes in double. Their rounding (6e-8 relative) is far below what the renderers
    /// resolve, and the GPU reads half floats.
    pub values: BlockGrid<f32>,
    /// Field index -> world.
    pub affine: DMat4,
    pub kind: FieldKind,
    /// The smooth field's volume-matching shift of its boundary values in each solve (voxels,
    /// [`smooth::RoundReport::shift`]), which a live edit's local solves take again; empty for
    /// the other kinds.
    pub boundary_shifts: Vec<f64>,
}

impl Field {
    /// Preprocess a mask into a field of the given kind.
    pub fn from_mask(mask: &Mask, kind: FieldKind) -> Field {
        match Field::from_mask_with(mask, kind, &NoProgress) {
            Ok(f) => f,
            Err(Cancelled) => unreachable!("NoProgress never cancels"),
        }
    }

    /// [`Field::from_mask`] reporting each stage to `progress` and stopping early when it
    /// asks to cancel.
    pub fn from_mask_with(
        mask: &Mask,
        kind: FieldKind,
        progress: &dyn Progress,
    ) -> Result<Field, Cancelled> {
        check(progress)?;
        Field::from_padded_mask(pad_mask(mask, PAD), kind, progress)
    }

    /// [`Field::from_mask_with`] taking the mask: it is dropped once padded, so the
    /// preprocessing's peak holds one mask, not two (a gigabyte at 1024³).
    pub fn from_owned_mask_with(
        mask: Mask,
        kind: FieldKind,
        progress: &dyn Progress,
    ) -> Result<Field, Cancelled> {
        check(progress)?;
        let padded = pad_mask(&mask, PAD);
        drop(mask);
        Field::from_padded_mask(padded, kind, progress)
    }

    /// The field of a mask already padded by [`PAD`] (with [`pad_mask`]).
    pub fn from_padded_mask_with(
        padded: Mask,
        kind: FieldKind,
        progress: &dyn Progress,
    ) -> Result<Field, Cancelled> {
        check(progress)?;
        Field::from_padded_mask(padded, kind, progress)
    }

    /// The field of a mask already padded by [`PAD`].
    fn from_padded_mask(
        padded: Mask,
        kind: FieldKind,
        progress: &dyn Progress,
    ) -> Result<Field, Cancelled> {
        let mut boundary_shifts = Vec::new();
        let values = match kind {
            FieldKind::Binary => {
                let half = |inside: bool| if inside { -0.5f32 } else { 0.5 };
                let blocks = ActiveBlocks::new(&padded, 1);
                let mut v = BlockGrid::new(&blocks, 0.5, |b| {
                    half(padded.get(b[0] * BLOCK, b[1] * BLOCK, b[2] * BLOCK))
                });
                v.fill_stored(|i, j, k| half(padded.get(i, j, k)));
                v
            }
            FieldKind::Gray { h_weight, h_offset } => {
                let cap = distance_cap(&padded, 0.0);
                let blocks = ActiveBlocks::new(&padded, cap.ceil() as usize);
                check(progress)?;
                let boxes = neighbours::box_counts_sparse(&padded, &blocks, progress)?;
                let mut g =
                    distance::signed_distance_sparse(&padded, &blocks, &boxes, cap, progress)?;
                let h = neighbours::neighbour_count_from_box_grid(boxes, &padded);
                check(progress)?;
                combine::combine_in_place(&mut g, &h, h_weight, h_offset);
                g
            }
            FieldKind::Smooth { margin } => {
                let opts = smooth::SmoothOptions {
                    margin,
                    ..smooth::SmoothOptions::default()
                };
                let (values, report) = smooth::smooth_field_with(&padded, &opts, progress)?;
                boundary_shifts = report.rounds.iter().map(|r| r.shift).collect();
                values
            }
        };
        Ok(Field {
            dims: padded.dims,
            values,
            affine: padded.affine,
            kind,
            boundary_shifts,
        })
    }

    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// A field from dense values (x fastest) on a grid of `dims`.
    ///
    /// # Panics
    /// When `values` does not have one entry per voxel.
    pub fn from_values(dims: [usize; 3], values: &[f32], affine: DMat4, kind: FieldKind) -> Field {
        Field {
            dims,
            values: BlockGrid::from_dense(dims, values),
            affine,
            kind,
            boundary_shifts: Vec::new(),
        }
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> f64 {
        self.values.at(i, j, k) as f64
    }

    /// Value with indices clamped to the grid (one-sided differences at the outer layer).
    #[inline]
    pub fn get_clamped(&self, i: isize, j: isize, k: isize) -> f64 {
        let c = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
        self.get(c(i, self.dims[0]), c(j, self.dims[1]), c(k, self.dims[2]))
    }

    /// Can the surface pass through cell (i, j, k)? The paper's rule: its 8 corner values do not
    /// all share one sign (outside is `f > 0`). Both renderers skip every other cell.
    pub fn is_candidate_cell(&self, i: usize, j: usize, k: usize) -> bool {
        let mut outside = 0;
        for n in 0..8 {
            if self.get(i + (n & 1), j + ((n >> 1) & 1), k + (n >> 2)) > 0.0 {
                outside += 1;
            }
        }
        outside != 0 && outside != 8
    }

    /// The cell containing field-index point `p` (clamped to the grid) and `p` in its local
    /// frame.
    pub fn locate(&self, p: DVec3) -> ([usize; 3], DVec3) {
        let cd = self.cell_dims();
        let mut cell = [0usize; 3];
        for a in 0..3 {
            cell[a] = (p[a].floor().max(0.0) as usize).min(cd[a] - 1);
        }
        let local = p - DVec3::new(cell[0] as f64, cell[1] as f64, cell[2] as f64);
        (cell, local)
    }

    /// Number of cells along each axis.
    pub fn cell_dims(&self) -> [usize; 3] {
        [self.dims[0] - 1, self.dims[1] - 1, self.dims[2] - 1]
    }

    /// World -> field index.
    pub fn world_to_index(&self) -> DMat4 {
        self.affine.inverse()
    }

    /// World position of a point given in field index coordinates.
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        self.affine.transform_point3(p)
    }

    /// Convert an index-space gradient to a unit world-space normal (inverse transpose).
    pub fn normal_to_world(&self, grad_index: DVec3) -> DVec3 {
        let lin = glam::DMat3::from_mat4(self.affine);
        (lin.inverse().transpose() * grad_index).normalize_or_zero()
    }

    /// Axis-aligned world bounds of the voxels inside the (unpadded) mask: (min, max).
    pub fn inside_bounds_world(&self) -> Option<(DVec3, DVec3)> {
        // Block by block: a block of one value is inside whole or not at all.
        let (slot, constant, entries) = self.values.parts();
        let bd = self.values.block_dims();
        let dims = self.dims;
        let (lo, hi) = (0..slot.len())
            .into_par_iter()
            .filter_map(|b| {
                let o = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])].map(|c| c * BLOCK);
                let n: [usize; 3] = std::array::from_fn(|a| BLOCK.min(dims[a] - o[a]));
                if slot[b] == block_grid::NO_SLOT {
                    return (constant[b] <= 0.0)
                        .then(|| (o, std::array::from_fn(|a| o[a] + n[a] - 1)));
                }
                let e = &entries[slot[b] as usize * block_grid::BLOCK_VOXELS..];
                let mut lo = [usize::MAX; 3];
                let mut hi = [0usize; 3];
                for k in 0..n[2] {
                    for j in 0..n[1] {
                        for i in 0..n[0] {
                            if e[i + BLOCK * (j + BLOCK * k)] <= 0.0 {
                                for (a, v) in [i, j, k].into_iter().enumerate() {
                                    lo[a] = lo[a].min(o[a] + v);
                                    hi[a] = hi[a].max(o[a] + v);
                                }
                            }
                        }
                    }
                }
                (lo[0] != usize::MAX).then_some((lo, hi))
            })
            .reduce_with(|(l1, h1), (l2, h2)| {
                (
                    std::array::from_fn(|a| l1[a].min(l2[a])),
                    std::array::from_fn(|a| h1[a].max(h2[a])),
                )
            })?;
        let mut bmin = DVec3::splat(f64::INFINITY);
        let mut bmax = DVec3::splat(f64::NEG_INFINITY);
        for c in 0..8 {
            let p = DVec3::new(
                if c & 1 == 0 { lo[0] } else { hi[0] } as f64,
                if c & 2 == 0 { lo[1] } else { hi[1] } as f64,
                if c & 4 == 0 { lo[2] } else { hi[2] } as f64,
            );
            let w = self.to_world(p);
            bmin = bmin.min(w);
            bmax = bmax.max(w);
        }
        Some((bmin, bmax))
    }
}

/// The mask surrounded by `pad` layers of outside voxels; the affine is shifted to match.
pub fn pad_mask(mask: &Mask, pad: usize) -> Mask {
    let [nx, ny, nz] = mask.dims;
    let dims = [nx + 2 * pad, ny + 2 * pad, nz + 2 * pad];
    let mut inside = vec![false; dims[0] * dims[1] * dims[2]];
    // z-slabs of the padded grid in parallel; slab k + pad holds mask slab k.
    inside
        .par_chunks_mut(dims[0] * dims[1])
        .enumerate()
        .filter(|(kp, _)| (pad..pad + nz).contains(kp))
        .for_each(|(kp, slab)| {
            let k = kp - pad;
            for j in 0..ny {
                let src = mask.index(0, j, k);
                let dst = pad + dims[0] * (j + pad);
                slab[dst..dst + nx].copy_from_slice(&mask.inside[src..src + nx]);
            }
        });
    let shift = DMat4::from_translation(DVec3::splat(-(pad as f64)));
    Mask {
        dims,
        inside,
        affine: mask.affine * shift,
    }
}

/// Spacing of each axis divided by the smallest: the field's step lengths in "voxels".
pub fn relative_spacing(mask: &Mask) -> [f64; 3] {
    let s = mask.spacing();
    let m = s[0].min(s[1]).min(s[2]);
    [s[0] / m, s[1] / m, s[2] / m]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_bounds_are_those_of_the_inside_voxels() {
        let aff = DMat4::from_scale(DVec3::new(0.5, 1.0, 2.0));
        // Blocks stored near the surface and a block of one value inside it (a ball of 11).
        let m = Mask::from_fn([41, 30, 33], aff, |i, j, k| {
            DVec3::new(i as f64 - 19.0, j as f64 - 14.0, k as f64 - 17.0).length() < 11.3
        });
        for kind in [FieldKind::default(), FieldKind::Binary] {
            let f = Field::from_mask(&m, kind);
            let mut lo = [usize::MAX; 3];
            let mut hi = [0; 3];
            for k in 0..f.dims[2] {
                for j in 0..f.dims[1] {
                    for i in 0..f.dims[0] {
                        if f.get(i, j, k) <= 0.0 {
                            for (a, v) in [i, j, k].into_iter().enumerate() {
                                lo[a] = lo[a].min(v);
                                hi[a] = hi[a].max(v);
                            }
                        }
                    }
                }
            }
            let to = |c: [usize; 3]| f.to_world(DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64));
            assert_eq!(f.inside_bounds_world(), Some((to(lo), to(hi))));
        }
        let empty = Field::from_values([9, 9, 9], &[0.5; 729], aff, FieldKind::Binary);
        assert_eq!(empty.inside_bounds_world(), None);
    }

    #[test]
    fn padding_keeps_world_positions() {
        let aff = DMat4::from_scale_rotation_translation(
            DVec3::new(0.5, 1.0, 2.0),
            glam::DQuat::IDENTITY,
            DVec3::new(10.0, -3.0, 1.0),
        );
        let m = Mask::from_fn([3, 4, 5], aff, |i, j, k| i == 1 && j == 2 && k == 3);
        let p = pad_mask(&m, PAD);
        assert_eq!(p.dims, [7, 8, 9]);
        assert!(p.get(1 + PAD, 2 + PAD, 3 + PAD));
        assert_eq!(p.count_inside(), 1);
        let w0 = m.affine.transform_point3(DVec3::new(1.0, 2.0, 3.0));
        let w1 = p.affine.transform_point3(DVec3::new(3.0, 4.0, 5.0));
        assert!((w0 - w1).length() < 1e-12);
    }

    #[test]
    fn from_mask_with_reports_every_stage_and_cancels() {
        use crate::progress::testing::Recorder;
        let m = Mask::from_fn([18, 16, 14], DMat4::IDENTITY, |i, j, k| {
            (DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(8.6, 7.7, 6.9)).length() < 5.2
        });
        let rec = Recorder::new(None);
        let f = Field::from_mask_with(&m, FieldKind::default(), &rec).unwrap();
        assert_eq!(f.values, Field::from_mask(&m, FieldKind::default()).values);
        let names: Vec<String> = rec.stages().into_iter().map(|s| s.0).collect();
        assert_eq!(names, ["box counts", "distance seeds", "distance sweeps"]);
        for (name, total, done) in rec.stages() {
            assert_eq!(total, done, "{name}");
        }
        // The smooth field reports its solves; cancelled inside the first one, it stops.
        let kind = FieldKind::Smooth {
            margin: smooth::DEFAULT_MARGIN,
        };
        let rec = Recorder::new(None);
        Field::from_mask_with(&m, kind, &rec).unwrap();
        let st = rec.stages();
        let solves = st
            .iter()
            .filter(|s| s.0.starts_with("smooth field: solve"))
            .count();
        assert_eq!(solves, smooth::DEFAULT_ROUNDS + 1);
        let before_solve: u64 = st
            .iter()
            .take_while(|s| !s.0.contains("solve"))
            .map(|s| s.2)
            .sum();
        let rec = Recorder::new(Some(before_solve + 3));
        assert_eq!(
            Field::from_mask_with(&m, kind, &rec).unwrap_err(),
            Cancelled
        );
        let last = rec.stages().pop().unwrap();
        let first_solve = format!("smooth field: solve 1/{}", smooth::DEFAULT_ROUNDS + 1);
        assert_eq!((last.0.as_str(), last.2), (first_solve.as_str(), 3));
        // The brick layout too.
        let rec = Recorder::new(Some(2));
        assert!(gpu_layout::BrickLayout::new_with(&f, &rec).is_err());
        assert!(rec.stages()[0].2 <= 3);
    }

    #[test]
    fn mask_touching_border_gives_closed_surface() {
        // Every voxel inside: after padding the field is negative inside, positive in the pad.
        let m = Mask::from_fn([4, 4, 4], DMat4::IDENTITY, |_, _, _| true);
        let f = Field::from_mask(&m, FieldKind::Binary);
        assert!(f.get(PAD, PAD, PAD) < 0.0);
        assert!(f.get(PAD - 1, PAD, PAD) > 0.0);
        let f = Field::from_mask(&m, FieldKind::default());
        assert!(f.get(0, 0, 0) > 0.0);
        // (The gray field rounds the cube's corner voxels off; face voxels stay inside.)
        // The surface lies halfway between the border voxel and the first pad voxel.
        let a = f.get(PAD, PAD + 1, PAD + 1);
        let b = f.get(PAD - 1, PAD + 1, PAD + 1);
        assert!(a < 0.0 && b > 0.0);
    }
}
