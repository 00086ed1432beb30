//! Where a field puts the surface of a known shape, by the shape's curvature: the signed
//! distance along the true normal from points of the true surface to the field's zero set,
//! binned by the true mean curvature there. A field whose prior flattens the surface where it
//! curves tightly (the smooth field's curvature energy at an ellipsoid's tips, a capsule's caps)
//! shows displacements that fall with the curvature; an unbiased one shows the same mean in
//! every bin. Units: world (the built-in shapes' voxels), curvature in 1 / world unit; the
//! displacement is positive where the field's surface lies outside the true one.

use super::{RayProbe, Shape};
use crate::cpu::CpuRenderer;
use crate::field::PAD;
use crate::render::Filter;
use glam::DVec3;

/// Width (1 / world unit) of the mean-curvature bins.
pub const CURVATURE_BIN: f64 = 0.1;
/// How far (world units) on each side of the true surface the field's crossing is looked for.
const REACH: f64 = 1.5;

/// The displacements of one bin of mean curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvatureBin {
    /// The bin's range of mean curvature `κ₁ + κ₂` (1 / world unit; positive where the
    /// surface is convex).
    pub curvature: [f64; 2],
    /// Surface points in the bin whose normal line crosses the field's surface within
    /// ±1.5 world units.
    pub points: usize,
    /// Mean and standard deviation of the displacement (world units, positive outwards).
    pub mean: f64,
    pub sd: f64,
}

/// The displacement of `renderer`'s surface from `shape`'s at about `points` points spread
/// over the true surface (a fixed pseudo-random set: the same for every field), binned by
/// the true mean curvature ([`CURVATURE_BIN`] wide), bins in increasing curvature, empty ones
/// left out.
pub fn displacement_by_curvature(
    renderer: &CpuRenderer,
    shape: &Shape,
    filter: Filter,
    points: usize,
) -> Vec<CurvatureBin> {
    let probe = RayProbe::new(renderer, filter);
    let to_index = renderer.field.world_to_index();
    let pad = DVec3::splat(PAD as f64);
    let mut found: Vec<(f64, f64)> = Vec::new();
    for p in surface_points(shape, points) {
        let n = shape.normal(p);
        let origin = to_index.transform_point3(p - n * REACH) - pad;
        let dir = to_index.transform_vector3(n);
        // The crossing nearest the true surface.
        let best = probe
            .crossings(origin, dir, 0.0, 2.0 * REACH)
            .into_iter()
            .map(|t| t - REACH)
            .min_by(|a, b| a.abs().total_cmp(&b.abs()));
        if let Some(d) = best {
            found.push((mean_curvature(shape, p, n), d));
        }
    }
    bins(&found)
}

/// `(curvature, displacement)` pairs grouped into [`CURVATURE_BIN`]-wide bins.
fn bins(found: &[(f64, f64)]) -> Vec<CurvatureBin> {
    let mut keys: Vec<i64> = found
        .iter()
        .map(|&(h, _)| (h / CURVATURE_BIN).floor() as i64)
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter()
        .map(|k| {
            let d: Vec<f64> = found
                .iter()
                .filter(|&&(h, _)| (h / CURVATURE_BIN).floor() as i64 == k)
                .map(|&(_, d)| d)
                .collect();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64;
            CurvatureBin {
                curvature: [k as f64 * CURVATURE_BIN, (k + 1) as f64 * CURVATURE_BIN],
                points: d.len(),
                mean,
                sd: var.sqrt(),
            }
        })
        .collect()
}

/// `κ₁ + κ₂` at surface point `p` with unit normal `n`: the divergence of the normal over two
/// tangent directions, by central differences of the exact SDF's normal.
fn mean_curvature(shape: &Shape, p: DVec3, n: DVec3) -> f64 {
    let h = 0.02;
    let t1 = n.any_orthonormal_vector();
    let t2 = n.cross(t1);
    [t1, t2]
        .iter()
        .map(|&t| (shape.normal(p + t * h) - shape.normal(p - t * h)).dot(t) / (2.0 * h))
        .sum()
}

/// About `count` points of the shape's surface: points of a fixed pseudo-random sequence in
/// its bounding box within half a unit of the surface (so their density follows the area),
/// moved onto it along the normal.
fn surface_points(shape: &Shape, count: usize) -> Vec<DVec3> {
    let (centre, radius) = shape.bounds();
    let half = radius + 1.0;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        // xorshift64*: deterministic, no dependency for a sampling pattern.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = Vec::with_capacity(count);
    // Bounded: shapes whose shell is a small part of the box still stop.
    for _ in 0..count * 2000 {
        if out.len() == count {
            break;
        }
        let mut p = centre + DVec3::new(next(), next(), next()) * (2.0 * half) - DVec3::splat(half);
        if shape.sdf(p).abs() > 0.5 {
            continue;
        }
        for _ in 0..20 {
            p -= shape.normal(p) * shape.sdf(p);
        }
        if shape.sdf(p).abs() < 1e-6 {
            out.push(p);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::voxelize;
    use crate::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};

    #[test]
    fn a_surface_inside_the_probed_shape_is_displaced_inwards() {
        // The smooth field of a sphere of radius 7, probed against spheres of radius 7 and 7.25:
        // one bin each (mean curvature 2/7 and 2/7.25), displacements about 0 and −0.25.
        let centre = DVec3::new(12.3, 11.8, 12.6);
        let mask = voxelize(
            &Shape::Sphere {
                centre,
                radius: 7.0,
            },
            [26, 26, 26],
        );
        let renderer = CpuRenderer::new(Field::from_mask(
            &mask,
            FieldKind::Smooth {
                margin: DEFAULT_MARGIN,
            },
        ));
        for (radius, want) in [(7.0, 0.0), (7.25, -0.25)] {
            let shape = Shape::Sphere { centre, radius };
            let bins = displacement_by_curvature(&renderer, &shape, Filter::Tricubic, 400);
            assert_eq!(bins.len(), 1, "{bins:?}");
            let b = bins[0];
            let h = 2.0 / radius;
            assert!(b.curvature[0] <= h && h < b.curvature[1], "{b:?}");
            assert!(b.points >= 390, "{b:?}");
            assert!((b.mean - want).abs() < 0.03, "radius {radius}: {b:?}");
            assert!(b.sd < 0.06, "{b:?}");
        }
    }

    #[test]
    fn curvature_of_known_surfaces() {
        let sphere = Shape::Sphere {
            centre: DVec3::ZERO,
            radius: 4.0,
        };
        let p = DVec3::new(0.0, 0.0, 4.0);
        assert!((mean_curvature(&sphere, p, DVec3::Z) - 0.5).abs() < 1e-4);
        // A capsule's side: a cylinder of radius 2, curvature 1/2 across and 0 along.
        let capsule = Shape::Capsule {
            a: DVec3::new(-10.0, 0.0, 0.0),
            b: DVec3::new(10.0, 0.0, 0.0),
            radius: 2.0,
        };
        let q = DVec3::new(1.0, 2.0, 0.0);
        assert!((mean_curvature(&capsule, q, DVec3::Y) - 0.5).abs() < 1e-4);
        // Points on the surface, spread over it.
        let pts = surface_points(&sphere, 200);
        assert_eq!(pts.len(), 200);
        assert!(pts.iter().all(|p| (p.length() - 4.0).abs() < 1e-6));
        let mean = pts.iter().fold(DVec3::ZERO, |a, &p| a + p) / 200.0;
        assert!(mean.length() < 0.6, "{mean}");
    }

    #[test]
    fn bins_hold_their_points() {
        let b = bins(&[(0.05, 1.0), (0.07, 3.0), (0.31, -1.0), (-0.05, 0.5)]);
        assert_eq!(b.len(), 3);
        assert_eq!(b[0].curvature, [-0.1, 0.0]);
        assert_eq!((b[1].points, b[1].mean, b[1].sd), (2, 2.0, 1.0));
        assert!((b[2].curvature[0] - 0.3).abs() < 1e-12);
        assert_eq!(b[2].mean, -1.0);
    }
}
