//! Enclosed volume and sign consistency of a field (issue 6, item 4).
//!
//! - **Volume**: the volume inside the zero set of the interpolant the renderer draws, by sign
//!   counts at `n³` points per cell (the centres of an `n × n × n` split of the cell). A cell
//!   whose eight corner values share one sign is skipped by the renderer (SPEC §4), so it counts
//!   as wholly inside or outside. Units: voxels³ of the mask's index space (multiply by the voxel
//!   volume for physical units), comparable with the count of inside voxels.
//! - **Sign consistency**: whether every voxel centre keeps the mask's sign (f < 0 inside,
//!   f > 0 outside). At a voxel centre every interpolant equals the voxel's value, so this is
//!   whether the rendered surface puts every inside voxel centre inside.

use crate::cpu::{interp_value, CellGrid};
use crate::field::{cell_coefficients, Field, PAD};
use crate::render::Filter;
use crate::volume::Mask;
use glam::DVec3;
use rayon::prelude::*;

/// Enclosed volume (index voxels³) of the zero set of `filter`'s interpolant of `field`, by sign
/// counts at `samples³` points per candidate cell.
pub fn enclosed_volume(field: &Field, filter: Filter, samples: usize) -> f64 {
    let grid = CellGrid::new(field);
    let [cx, cy, cz] = field.cell_dims();
    let n = samples.max(1);
    let per_cell = (n * n * n) as f64;
    let offsets: Vec<DVec3> = (0..n * n * n)
        .map(|s| {
            let (a, b, c) = (s % n, (s / n) % n, s / (n * n));
            (DVec3::new(a as f64, b as f64, c as f64) + DVec3::splat(0.5)) / n as f64
        })
        .collect();
    (0..cz)
        .into_par_iter()
        .map(|k| {
            let mut vol = 0.0;
            for j in 0..cy {
                for i in 0..cx {
                    if grid.is_candidate([i, j, k]) {
                        let c = cell_coefficients(field, i, j, k);
                        let inside = offsets
                            .iter()
                            .filter(|&&p| interp_value(filter, &c, p) < 0.0)
                            .count();
                        vol += inside as f64 / per_cell;
                    } else if field.get(i, j, k) <= 0.0 {
                        // All eight corners share the sign (outside is f > 0).
                        vol += 1.0;
                    }
                }
            }
            vol
        })
        .sum()
}

/// How many voxel centres keep the mask's sign.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SignConsistency {
    /// Voxels of the mask (unpadded).
    pub voxels: usize,
    /// Voxels whose field value does not have the mask's sign (inside: f < 0, outside: f > 0).
    pub inconsistent: usize,
    /// Boundary voxels: those with a 26-neighbour of the other value.
    pub boundary_voxels: usize,
    pub boundary_inconsistent: usize,
}

impl SignConsistency {
    /// Share of boundary voxels with the mask's sign (1 when there are none).
    pub fn boundary_share(&self) -> f64 {
        if self.boundary_voxels == 0 {
            1.0
        } else {
            1.0 - self.boundary_inconsistent as f64 / self.boundary_voxels as f64
        }
    }

    /// Share of all voxels with the mask's sign.
    pub fn share(&self) -> f64 {
        if self.voxels == 0 {
            1.0
        } else {
            1.0 - self.inconsistent as f64 / self.voxels as f64
        }
    }
}

/// Compare the signs of `field` (built from `mask` by [`Field::from_mask`], so on the padded
/// grid) with the mask at every voxel centre.
pub fn sign_consistency(field: &Field, mask: &Mask) -> SignConsistency {
    let [nx, ny, nz] = mask.dims;
    let per: Vec<SignConsistency> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut s = SignConsistency::default();
            for j in 0..ny {
                for i in 0..nx {
                    let inside = mask.get(i, j, k);
                    let f = field.get(i + PAD, j + PAD, k + PAD);
                    let ok = if inside { f < 0.0 } else { f > 0.0 };
                    let boundary = is_boundary(mask, i, j, k);
                    s.voxels += 1;
                    s.inconsistent += usize::from(!ok);
                    if boundary {
                        s.boundary_voxels += 1;
                        s.boundary_inconsistent += usize::from(!ok);
                    }
                }
            }
            s
        })
        .collect();
    per.into_iter()
        .fold(SignConsistency::default(), |a, b| SignConsistency {
            voxels: a.voxels + b.voxels,
            inconsistent: a.inconsistent + b.inconsistent,
            boundary_voxels: a.boundary_voxels + b.boundary_voxels,
            boundary_inconsistent: a.boundary_inconsistent + b.boundary_inconsistent,
        })
}

/// A voxel with a 26-neighbour of the other value (beyond the volume counts as outside).
fn is_boundary(mask: &Mask, i: usize, j: usize, k: usize) -> bool {
    let me = mask.get(i, j, k);
    for dk in -1i64..=1 {
        for dj in -1i64..=1 {
            for di in -1i64..=1 {
                let (a, b, c) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                let other = if a < 0
                    || b < 0
                    || c < 0
                    || a >= mask.dims[0] as i64
                    || b >= mask.dims[1] as i64
                    || c >= mask.dims[2] as i64
                {
                    false
                } else {
                    mask.get(a as usize, b as usize, c as usize)
                };
                if other != me {
                    return true;
                }
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{voxelize, Shape};
    use crate::field::FieldKind;

    #[test]
    fn binary_block_volume_and_signs() {
        // A 4×4×4 block as ±1/2: the trilinear zero set runs halfway between voxel layers, so
        // the enclosed volume is the voxel count up to the rounded edges and corners.
        let m = Mask::from_fn([10, 10, 10], glam::DMat4::IDENTITY, |i, j, k| {
            (3..7).contains(&i) && (3..7).contains(&j) && (3..7).contains(&k)
        });
        let f = Field::from_mask(&m, FieldKind::Binary);
        let v = enclosed_volume(&f, Filter::Trilinear, 4);
        assert!(v > 0.85 * 64.0 && v <= 64.0, "{v}");
        let s = sign_consistency(&f, &m);
        assert_eq!(s.inconsistent, 0);
        assert_eq!(s.voxels, 1000);
        assert_eq!(s.boundary_voxels, 6 * 6 * 6 - 8);
        assert_eq!(s.boundary_share(), 1.0);
    }

    #[test]
    fn gray_sphere_volume_is_close() {
        let s = Shape::Sphere {
            centre: DVec3::new(15.3, 16.1, 15.7),
            radius: 8.2,
        };
        let m = voxelize(&s, [32, 32, 32]);
        let f = Field::from_mask(&m, FieldKind::default());
        let v = enclosed_volume(&f, Filter::Tricubic, 3);
        let rel = (v - s.volume()) / s.volume();
        assert!(rel.abs() < 0.05, "{rel}");
    }
}
