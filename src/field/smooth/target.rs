//! The curvature source: a linear term that makes the distance field of a surface whose
//! curvature varies slowly the energy's optimum, not only that of a sphere.
//!
//! Why: the energy `Σ (Δf)²` is least for a biharmonic `f`. The distance field of a sphere is
//! biharmonic (`Δd = 2/ρ`, and `1/ρ` is harmonic in 3D), that of a cylinder or a tip is not
//! (`Δ²d = H (κ₁ − κ₂)² + Δ_s H` at the surface), so without a source the solve pulls
//! capsules' sides out and their caps and ellipsoids' tips in (BENCHMARKS.md, session 19).
//! The energy `Σ (Δf − τ)²` with `τ = Σᵢ κᵢ / (1 + κᵢ d)` — the Laplacian of the distance `d`
//! to a surface with principal curvatures κᵢ at the foot point — has that distance field as
//! its optimum; its linear part is the source `c = Δᵀτ` on the unknowns.
//!
//! What keeps the mask's terraces from being an optimum too:
//! - the curvatures are those of the last zero set averaged along the surface
//!   ([`SMOOTHING_PASSES`] passes over each sample's surface neighbours), so curvature that
//!   flips from one voxel to the next is mostly gone from τ;
//! - what is left of it is small, and a source entry is kept only beyond
//!   [`SOURCE_THRESHOLD`] (soft thresholding: `sign(c) max(|c| − θ, 0)`). A sphere's source is
//!   zero but for that noise; a cylinder of radius 3.2 has `Δ²d ≈ 0.03`, a tip more.
//!
//! Near a centre of curvature the distance field has a kink no smooth field follows; there
//! `1 + κd` (the distance to the centre over the radius) is held at [`MIN_CENTRE_DISTANCE`]
//! voxels over the radius (on thin tubes a stronger τ deep inside pulls the surface in).
//!
//! Units as in the parent module: curvatures in 1 / voxel (smallest spacing), positive where
//! the inside is convex; the source in the units of the operator's image.

use super::band::{Band, NONE};
use super::samples::Sample;
use crate::field::block_grid::BlockGrid;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Passes of neighbour averages over the samples' curvatures (each reaches about 1.5 voxels
/// along the surface). `tricast accuracy --builtin`: 3 passes keep the terraces' curvature
/// (shared sphere 0.44° → 0.76° without the threshold), 20 smooth a tip away (BENCHMARKS.md,
/// session 33).
const SMOOTHING_PASSES: usize = 8;

/// Source entries smaller than this are noise of the curvature estimate (1 / voxel³).
const SOURCE_THRESHOLD: f64 = 0.01;

/// The distance (voxels) to a centre of curvature below which τ stops growing.
const MIN_CENTRE_DISTANCE: f64 = 1.0;

/// A level set's curvature is carried to the zero level along the normal (`κ₀ = κ / (1 − κ c)`
/// at level `c`); the divisor is held at least this.
const MIN_CARRY: f64 = 0.5;

/// The principal curvatures (larger first) of the level set of `grid` through voxel `c`,
/// carried along the normal to the zero level (`f / |∇f|` away), from central differences;
/// `None` at the grid border or where the gradient vanishes.
fn voxel_curvatures(grid: &BlockGrid<f32>, c: [usize; 3], s: [f64; 3]) -> Option<[f64; 2]> {
    let dims = grid.dims();
    if (0..3).any(|a| c[a] == 0 || c[a] + 1 >= dims[a]) {
        return None;
    }
    let f = |o: [isize; 3]| {
        f64::from(grid.at(
            c[0].wrapping_add_signed(o[0]),
            c[1].wrapping_add_signed(o[1]),
            c[2].wrapping_add_signed(o[2]),
        ))
    };
    let offset = |a: usize, u: isize, b: usize, v: isize| {
        let mut o = [0isize; 3];
        o[a] += u;
        o[b] += v;
        o
    };
    let f0 = f([0; 3]);
    let mut grad = DVec3::ZERO;
    let mut hess = DMat3::ZERO;
    for a in 0..3 {
        let (p, m) = (f(offset(a, 1, a, 0)), f(offset(a, -1, a, 0)));
        grad[a] = (p - m) / (2.0 * s[a]);
        hess.col_mut(a)[a] = (p - 2.0 * f0 + m) / (s[a] * s[a]);
        for b in a + 1..3 {
            let at = |u, v| f(offset(a, u, b, v));
            let fab = (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1)) / (4.0 * s[a] * s[b]);
            hess.col_mut(a)[b] = fab;
            hess.col_mut(b)[a] = fab;
        }
    }
    let len = grad.length();
    if len < 1e-6 {
        return None;
    }
    let n = grad / len;
    let across = DMat3::IDENTITY - DMat3::from_cols(n * n.x, n * n.y, n * n.z);
    let shape = across * hess * across * (1.0 / len);
    let square = shape * shape;
    let trace = |m: DMat3| m.x_axis.x + m.y_axis.y + m.z_axis.z;
    // The shape operator's eigenvalues are 0 (along the normal), κ₁ and κ₂, with
    // κ₁ + κ₂ = tr S and κ₁² + κ₂² = tr S².
    let (h, sq) = (trace(shape), trace(square));
    let half_gap = (0.5 * sq - 0.25 * h * h).max(0.0).sqrt();
    let level = f0 / len;
    let carry = |k: f64| k / (1.0 - k * level).max(MIN_CARRY);
    Some([carry(0.5 * h + half_gap), carry(0.5 * h - half_gap)])
}

/// Each sample's principal curvatures: those of its edge's voxel nearer the crossing
/// ([`voxel_curvatures`]), then `passes` averages over the samples' surface neighbours; NaN
/// where the voxel has none, and on thin structures (a one-voxel plate or rod: its level sets
/// are not parallel surfaces, and the edge term places its crossings). Single precision: the
/// passes read each sample's ≈ 30 neighbours, and 8 bytes a sample keep them in the cache.
fn sample_curvatures(
    band: &Band,
    grid: &BlockGrid<f32>,
    samples: &[Sample],
    passes: usize,
) -> Vec<[f32; 2]> {
    const UNKNOWN: [f32; 2] = [f32::NAN; 2];
    let s = band.s;
    let thin: Vec<bool> = samples
        .par_iter()
        .map(|smp| {
            smp.ends
                .iter()
                .any(|&u| band.thin.get(u as usize).is_some_and(|&t| t > 0.0))
        })
        .collect();
    let mut k: Vec<[f32; 2]> = samples
        .par_iter()
        .zip(&thin)
        .map(|(smp, &thin)| {
            if thin {
                return UNKNOWN;
            }
            let a = smp.axis as usize;
            let [u, w] = smp.ends.map(|e| e as usize);
            let t = (smp.pos[a] - band.position(u)[a]) / s[a];
            let near = if t <= 0.5 { u } else { w };
            voxel_curvatures(grid, band.coords(near), s).map_or(UNKNOWN, |k| k.map(|v| v as f32))
        })
        .collect();
    for _ in 0..passes {
        k = (0..samples.len())
            .into_par_iter()
            .map(|e| {
                if thin[e] {
                    return UNKNOWN;
                }
                let around = band.boundary_neighbours.of(e as u32);
                let (mut sum, mut n) = ([0.0f32; 2], 0u32);
                for v in std::iter::once(&k[e]).chain(around.iter().map(|&id| &k[id as usize])) {
                    if !v[0].is_nan() {
                        sum = [sum[0] + v[0], sum[1] + v[1]];
                        n += 1;
                    }
                }
                if n == 0 {
                    UNKNOWN
                } else {
                    sum.map(|v| v / n as f32)
                }
            })
            .collect();
    }
    k
}

/// `τ = Σᵢ κᵢ / (1 + κᵢ d)` at signed distance `d` from a foot point of principal curvatures
/// `k`, `1 + κᵢ d` held at `|κᵢ|` [`MIN_CENTRE_DISTANCE`] near a centre of curvature.
fn distance_laplacian(k: [f64; 2], d: f64) -> f64 {
    k.iter()
        .map(|&ki| ki / (1.0 + ki * d).max(ki.abs() * MIN_CENTRE_DISTANCE).max(1e-3))
        .sum()
}

/// The curvature source on the unknowns (see the module doc), times `gain`: from the zero set
/// of `grid` (its `samples`, each region voxel's `nearest` one and signed distance `dist`).
pub(super) fn curvature_source(
    band: &Band,
    grid: &BlockGrid<f32>,
    samples: &[Sample],
    nearest: &[u32],
    dist: &[f64],
    gain: f64,
) -> Vec<f64> {
    let k = sample_curvatures(band, grid, samples, SMOOTHING_PASSES);
    let values: Vec<f64> = (0..band.n_term)
        .into_par_iter()
        .map(|u| match nearest[u] {
            NONE => 0.0,
            id => match k[id as usize] {
                [k1, _] if k1.is_nan() => 0.0,
                k => distance_laplacian(k.map(f64::from), dist[u]),
            },
        })
        .collect();
    let mut tau = vec![0.0; band.stencil.raster_len];
    for (u, v) in values.into_iter().enumerate() {
        tau[band.stencil.raster_of[u] as usize] = v;
    }
    let mut source = vec![0.0; band.n_unknown];
    let no_edges = vec![0.0; band.stencil.raster_len];
    band.stencil
        .laplacian_t(&tau, &no_edges, &mut source, |_, _| ());
    source.par_iter_mut().for_each(|c| {
        *c = gain * c.signum() * (c.abs() - SOURCE_THRESHOLD).max(0.0);
    });
    source
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(dims: [usize; 3], value: impl Fn(f64, f64, f64) -> f64) -> BlockGrid<f32> {
        let mut v = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    v.push(value(i as f64, j as f64, k as f64) as f32);
                }
            }
        }
        BlockGrid::from_dense(dims, &v)
    }

    /// The Laplacian of the distance to a sphere and to a cylinder, by the formula.
    #[test]
    fn the_distance_laplacian_is_that_of_spheres_and_cylinders() {
        // Sphere of radius 4 at d = 1 (ρ = 5): Δd = 2/ρ; inside at d = −2 (ρ = 2): 1.
        assert!((distance_laplacian([0.25, 0.25], 1.0) - 0.4).abs() < 1e-12);
        assert!((distance_laplacian([0.25, 0.25], -2.0) - 1.0).abs() < 1e-12);
        // Cylinder of radius 4: Δd = 1/ρ.
        assert!((distance_laplacian([0.25, 0.0], 2.0) - 1.0 / 6.0).abs() < 1e-12);
        // Within one voxel of the axis it stops growing: 1/ρ at ρ = 1.
        assert!((distance_laplacian([0.25, 0.0], -3.5) - 1.0).abs() < 1e-12);
        // A concave cylinder (a hole of radius 4), outside: the centre is on the outside.
        assert!((distance_laplacian([-0.25, 0.0], 2.0) + 0.5).abs() < 1e-12);
        // A plane: 0.
        assert_eq!(distance_laplacian([0.0, 0.0], 2.0), 0.0);
    }

    /// A sphere's and a cylinder's distance fields, sampled on a grid: the curvatures of their
    /// level sets, carried to the surface, are the surface's.
    #[test]
    fn voxel_curvatures_of_distance_fields_are_the_surfaces() {
        let dims = [40, 40, 40];
        let centre = DVec3::new(19.6, 20.3, 20.1);
        let sphere = grid(dims, |i, j, k| {
            (DVec3::new(i, j, k) - centre).length() - 9.0
        });
        for c in [[28, 20, 20], [20, 11, 21], [14, 14, 26]] {
            let k = voxel_curvatures(&sphere, c, [1.0; 3]).unwrap();
            for ki in k {
                assert!((ki - 1.0 / 9.0).abs() < 0.004, "{c:?}: {k:?}");
            }
        }
        // A cylinder along z of radius 6, with spacing 1 × 1 × 2 (its distance in units of
        // the smallest spacing).
        let cylinder = grid(dims, |i, j, _| (i - 19.6).hypot(j - 20.3) - 6.0);
        for c in [[26, 20, 20], [20, 14, 9], [15, 16, 30]] {
            let k = voxel_curvatures(&cylinder, c, [1.0, 1.0, 2.0]).unwrap();
            assert!((k[0] - 1.0 / 6.0).abs() < 0.006, "{c:?}: {k:?}");
            assert!(k[1].abs() < 0.003, "{c:?}: {k:?}");
        }
        assert_eq!(voxel_curvatures(&sphere, [0, 20, 20], [1.0; 3]), None);
    }
}
