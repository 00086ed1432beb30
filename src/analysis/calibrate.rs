//! Least-squares calibration of the gray field's h term on shapes with known distance.
//!
//! For a boundary voxel (|g| ≤ √3/2) with true signed distance `d`, the combination
//! `f = g + w·sign(g)·(h/26 − c)` equals `d` when `sign(g)·(d − g) = w·(h/26) − w·c`: a line in
//! `h/26`. Fitting it over many voxels of many shapes gives `w` and `c`.

use super::{voxelize, Shape};
use crate::field::{neighbour_count, pad_mask, signed_distance, PAD};
use glam::DVec3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HFit {
    pub h_weight: f64,
    pub h_offset: f64,
    /// RMS of `f − d` over the fitted voxels, with the fit and with w = 0.
    pub rms_fit: f64,
    pub rms_pure_g: f64,
    pub voxels: usize,
}

/// Fit `w` and `c` over the boundary voxels of the given shapes, voxelized in `dims`.
pub fn fit_h_term(shapes: &[Shape], dims: [usize; 3]) -> HFit {
    let (mut sx, mut sy, mut sxx, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut samples = Vec::new();
    for shape in shapes {
        let mask = pad_mask(&voxelize(shape, dims), PAD);
        let g = signed_distance(&mask);
        let h = neighbour_count(&mask);
        let [nx, ny, _] = mask.dims;
        for (idx, (&gv, &hv)) in g.iter().zip(&h).enumerate() {
            let gv = gv as f64;
            if gv.abs() > 0.8661 {
                continue;
            }
            let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
            let p = DVec3::new(i as f64, j as f64, k as f64) - DVec3::splat(PAD as f64);
            let d = shape.sdf(p);
            let x = hv as f64 / 26.0;
            let y = gv.signum() * (d - gv);
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
            n += 1.0;
            samples.push((gv, x, d));
        }
    }
    let w = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    let b = (sy - w * sx) / n;
    let c = -b / w;
    let rms = |w: f64, c: f64| {
        (samples
            .iter()
            .map(|&(g, x, d)| (g + w * g.signum() * (x - c) - d).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    HFit {
        h_weight: w,
        h_offset: c,
        rms_fit: rms(w, c),
        rms_pure_g: rms(0.0, 0.0),
        voxels: samples.len(),
    }
}

/// The calibration shapes: spheres of several radii and tori, all off the grid, none of them the
/// shared test volumes.
pub fn calibration_shapes() -> Vec<Shape> {
    let mut v = Vec::new();
    for (i, r) in [4.7, 6.1, 8.4, 12.9, 16.6, 21.2].into_iter().enumerate() {
        let o = 0.13 * i as f64;
        v.push(Shape::Sphere {
            centre: DVec3::new(31.7 + o, 32.29 - o, 31.9 + 0.5 * o),
            radius: r,
        });
    }
    v.push(Shape::Torus {
        centre: DVec3::new(31.6, 32.4, 31.85),
        major: 14.2,
        minor: 5.3,
    });
    v.push(Shape::Torus {
        centre: DVec3::new(32.35, 31.55, 32.1),
        major: 20.1,
        minor: 9.6,
    });
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_planted_line() {
        // Fitting is exact when the data lie on the model: check on the plane x = 10.3, where
        // every boundary voxel has h = 17 ... (only one x value: the fit is degenerate), so use
        // the calibration shapes and check the fit improves on pure g.
        let fit = fit_h_term(&calibration_shapes()[..3], [64, 64, 64]);
        assert!(fit.rms_fit < fit.rms_pure_g);
        assert!(
            fit.h_weight > 0.5 && fit.h_offset > 0.3 && fit.h_offset < 0.9,
            "{fit:?}"
        );
    }
}
