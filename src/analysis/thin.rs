//! Thin structures (issue 6, item 3): shapes at the limit of what a voxel grid holds, and
//! whether the rendered surface keeps them — a one-voxel-thin plate (axis-aligned and tilted),
//! rods of radius 1.2 voxels with the axis on and off the voxel grid, a cube with sharp edges and
//! two spheres almost touching.
//!
//! Each is measured with rays in the field's index space, counting the sign changes of the
//! interpolant the renderer draws (cells whose corners share a sign are skipped, as the renderer
//! skips them), sampled every 0.01 voxel and refined by bisection:
//! - plate: rays through its inner part, 20° off its normal; *closed* = the ray crosses the
//!   surface exactly twice; size = the thickness along the normal between the two crossings;
//! - rod: rays through the axis, perpendicular to it, over its middle; *closed* as for the plate;
//!   size = half the chord (the radius);
//! - two spheres: rays along the line of centres (and parallel to it near it); *closed* here
//!   means the gap stays open: the ray leaves the first sphere and enters the second; size = the
//!   gap on the line of centres;
//! - cube: rays from the centre towards the midpoints of the 12 edges; size = how far the
//!   rendered surface stays behind the sharp edge along them (0 for a perfect edge).

use super::Shape;
use crate::cpu::{interp_value, CpuRenderer};
use crate::field::{cell_coefficients, PAD};
use crate::interp::CellCoefficients;
use crate::render::Filter;
use glam::DVec3;

/// What is measured on a thin case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ThinKind {
    Plate,
    Rod,
    Gap,
    Cube,
}

/// A thin-structure test case: the shape (in mask index coordinates) and the grid it is
/// voxelized in.
#[derive(Debug, Clone, PartialEq)]
pub struct ThinCase {
    pub name: String,
    pub shape: Shape,
    pub dims: [usize; 3],
    pub kind: ThinKind,
}

/// What the rays found.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ThinMeasure {
    pub rays: usize,
    /// Share of rays with the expected crossings (see the module notes).
    pub closed: f64,
    /// Mean rendered thickness, radius, gap or edge retreat (voxels) over the rays that
    /// found the expected crossings; NaN when none did.
    pub size: f64,
    /// The true value of the same.
    pub true_size: f64,
}

fn rotation(axis: DVec3, deg: f64) -> glam::DMat3 {
    glam::DMat3::from_axis_angle(axis.normalize(), deg.to_radians())
}

/// The built-in thin cases.
pub fn thin_cases() -> Vec<ThinCase> {
    let tilt = rotation(DVec3::X, 17.0) * rotation(DVec3::Y, 9.0);
    vec![
        ThinCase {
            name: "plate 1 voxel".into(),
            shape: Shape::OrientedBox {
                centre: DVec3::new(19.6, 20.3, 20.2),
                axes: [DVec3::X, DVec3::Y, DVec3::Z],
                half: DVec3::new(13.0, 13.0, 0.5),
            },
            dims: [40, 40, 40],
            kind: ThinKind::Plate,
        },
        ThinCase {
            name: "tilted plate 1 voxel".into(),
            shape: Shape::OrientedBox {
                centre: DVec3::new(19.6, 20.3, 20.2),
                axes: [tilt * DVec3::X, tilt * DVec3::Y, tilt * DVec3::Z],
                half: DVec3::new(13.0, 13.0, 0.5),
            },
            dims: [40, 40, 40],
            kind: ThinKind::Plate,
        },
        ThinCase {
            name: "rod r1.2 on grid".into(),
            shape: Shape::Capsule {
                a: DVec3::new(20.0, 20.0, 6.0),
                b: DVec3::new(20.0, 20.0, 34.0),
                radius: 1.2,
            },
            dims: [40, 40, 40],
            kind: ThinKind::Rod,
        },
        ThinCase {
            name: "rod r1.2 off grid".into(),
            shape: Shape::Capsule {
                a: DVec3::new(20.5, 20.5, 6.0),
                b: DVec3::new(20.5, 20.5, 34.0),
                radius: 1.2,
            },
            dims: [40, 40, 40],
            kind: ThinKind::Rod,
        },
        ThinCase {
            name: "rod r1.2 oblique".into(),
            shape: Shape::Capsule {
                a: DVec3::new(8.3, 10.1, 9.6),
                b: DVec3::new(31.2, 27.7, 30.4),
                radius: 1.2,
            },
            dims: [40, 40, 40],
            kind: ThinKind::Rod,
        },
        ThinCase {
            name: "cube 18, sharp edges".into(),
            shape: Shape::OrientedBox {
                centre: DVec3::new(20.3, 19.7, 20.1),
                axes: [DVec3::X, DVec3::Y, DVec3::Z],
                half: DVec3::splat(9.0),
            },
            dims: [40, 40, 40],
            kind: ThinKind::Cube,
        },
        ThinCase {
            name: "two spheres R6, gap 1".into(),
            shape: Shape::TwoSpheres {
                a: DVec3::new(13.3, 20.2, 19.8),
                b: DVec3::new(26.3, 20.2, 19.8),
                radius: 6.0,
            },
            dims: [40, 40, 40],
            kind: ThinKind::Gap,
        },
    ]
}

/// The interpolant along rays, as the renderer sees it.
pub struct RayProbe<'a> {
    renderer: &'a CpuRenderer,
    filter: Filter,
}

impl<'a> RayProbe<'a> {
    pub fn new(renderer: &'a CpuRenderer, filter: Filter) -> RayProbe<'a> {
        RayProbe { renderer, filter }
    }

    /// Value at a point given in mask index coordinates; the corner value in cells the
    /// renderer skips.
    fn value(&self, p: DVec3, cache: &mut Option<([usize; 3], CellCoefficients)>) -> f64 {
        let field = &self.renderer.field;
        let (cell, local) = field.locate(p + DVec3::splat(PAD as f64));
        if !self.renderer.grid.is_candidate(cell) {
            return field.get(cell[0], cell[1], cell[2]);
        }
        let c = match cache {
            Some((cc, c)) if *cc == cell => *c,
            _ => {
                let c = cell_coefficients(field, cell[0], cell[1], cell[2]);
                *cache = Some((cell, c));
                c
            }
        };
        interp_value(self.filter, &c, local)
    }

    /// Parameters `t ∈ [t0, t1]` where `origin + t·dir` (mask index coordinates) crosses the
    /// surface (the sign of the value changes; inside is ≤ 0).
    pub fn crossings(&self, origin: DVec3, dir: DVec3, t0: f64, t1: f64) -> Vec<f64> {
        let step = 0.01 / dir.length();
        let mut cache = None;
        let mut out = Vec::new();
        let mut t_prev = t0;
        let mut in_prev = self.value(origin + dir * t0, &mut cache) <= 0.0;
        let n = ((t1 - t0) / step).ceil() as usize;
        for s in 1..=n {
            let t = (t0 + s as f64 * step).min(t1);
            let inside = self.value(origin + dir * t, &mut cache) <= 0.0;
            if inside != in_prev {
                let (mut a, mut b) = (t_prev, t);
                for _ in 0..30 {
                    let m = 0.5 * (a + b);
                    if (self.value(origin + dir * m, &mut cache) <= 0.0) == in_prev {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                out.push(0.5 * (a + b));
            }
            in_prev = inside;
            t_prev = t;
        }
        out
    }
}

fn finish(rays: usize, closed: usize, sizes: &[f64], true_size: f64) -> ThinMeasure {
    ThinMeasure {
        rays,
        closed: if rays == 0 {
            0.0
        } else {
            closed as f64 / rays as f64
        },
        size: if sizes.is_empty() {
            f64::NAN
        } else {
            sizes.iter().sum::<f64>() / sizes.len() as f64
        },
        true_size,
    }
}

/// Unit vectors `u`, `v` perpendicular to `n` and to each other.
fn basis(n: DVec3) -> (DVec3, DVec3) {
    let n = n.normalize();
    let helper = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let u = n.cross(helper).normalize();
    (u, n.cross(u))
}

/// Measure a thin case on a renderer built from its voxelization.
pub fn measure_thin(renderer: &CpuRenderer, case: &ThinCase, filter: Filter) -> ThinMeasure {
    let probe = RayProbe::new(renderer, filter);
    match (case.kind, case.shape) {
        (ThinKind::Plate, Shape::OrientedBox { centre, axes, half }) => {
            let n = axes[2];
            let dir = (rotation(axes[0] + axes[1], 20.0) * n).normalize();
            let (mut rays, mut closed, mut sizes) = (0, 0, Vec::new());
            let grid = 20;
            for a in 0..grid {
                for b in 0..grid {
                    let s = (a as f64 + 0.5) / grid as f64 * 2.0 - 1.0;
                    let r = (b as f64 + 0.5) / grid as f64 * 2.0 - 1.0;
                    let p = centre + axes[0] * (0.6 * half.x * s) + axes[1] * (0.6 * half.y * r);
                    let x = probe.crossings(p, dir, -5.0, 5.0);
                    rays += 1;
                    if x.len() == 2 {
                        closed += 1;
                        sizes.push((x[1] - x[0]) * dir.dot(n).abs());
                    }
                }
            }
            finish(rays, closed, &sizes, 2.0 * half.z)
        }
        (ThinKind::Rod, Shape::Capsule { a, b, radius }) => {
            let axis = (b - a).normalize();
            let (u, v) = basis(axis);
            let (mut rays, mut closed, mut sizes) = (0, 0, Vec::new());
            for i in 0..12 {
                let p = a + (b - a) * (0.3 + 0.4 * i as f64 / 11.0);
                for k in 0..8 {
                    let ang = (k as f64 + 0.37) * std::f64::consts::PI / 8.0;
                    let d = u * ang.cos() + v * ang.sin();
                    let x = probe.crossings(p, d, -5.0, 5.0);
                    rays += 1;
                    if x.len() == 2 {
                        closed += 1;
                        sizes.push(0.5 * (x[1] - x[0]));
                    }
                }
            }
            finish(rays, closed, &sizes, radius)
        }
        (ThinKind::Gap, Shape::TwoSpheres { a, b, radius }) => {
            let axis = (b - a).normalize();
            let (u, v) = basis(axis);
            let len = (b - a).length();
            let (mut rays, mut closed, mut sizes) = (0, 0, Vec::new());
            for (du, dv) in [
                (0.0, 0.0),
                (0.5, 0.0),
                (-0.5, 0.0),
                (0.0, 0.5),
                (0.0, -0.5),
                (0.35, 0.35),
                (-0.35, 0.35),
                (0.35, -0.35),
                (-0.35, -0.35),
            ] {
                let o = a + u * du + v * dv;
                let x = probe.crossings(o, axis, 0.0, len);
                rays += 1;
                if x.len() == 2 {
                    closed += 1;
                    if du == 0.0 && dv == 0.0 {
                        sizes.push(x[1] - x[0]);
                    }
                }
            }
            finish(rays, closed, &sizes, len - 2.0 * radius)
        }
        (ThinKind::Cube, Shape::OrientedBox { centre, axes, half }) => {
            let (mut rays, mut closed, mut sizes) = (0, 0, Vec::new());
            for e in 0..12 {
                // Edge midpoints: one coordinate 0, the other two ±half.
                let zero = e / 4;
                let (s1, s2) = (
                    if e & 1 == 0 { -1.0 } else { 1.0 },
                    if e & 2 == 0 { -1.0 } else { 1.0 },
                );
                let mut local = [0.0; 3];
                let (i1, i2) = ((zero + 1) % 3, (zero + 2) % 3);
                local[i1] = s1 * half[i1];
                local[i2] = s2 * half[i2];
                let target = centre + axes[0] * local[0] + axes[1] * local[1] + axes[2] * local[2];
                let d = (target - centre).normalize();
                let reach = (target - centre).length();
                let x = probe.crossings(centre, d, 0.0, reach + 3.0);
                rays += 1;
                if x.len() == 1 {
                    closed += 1;
                    sizes.push(reach - x[0]);
                }
            }
            finish(rays, closed, &sizes, 0.0)
        }
        _ => ThinMeasure::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::voxelize;
    use crate::field::{Field, FieldKind};

    #[test]
    fn thin_shapes_voxelize_as_described() {
        let cases = thin_cases();
        // The axis-aligned plate is exactly one voxel layer thick.
        let plate = &cases[0];
        let m = voxelize(&plate.shape, plate.dims);
        let layers: Vec<usize> = (0..plate.dims[2])
            .filter(|&k| (0..plate.dims[0]).any(|i| m.get(i, 20, k)))
            .collect();
        assert_eq!(layers, vec![20]);
        // The rods: a plus of 5 voxels on the grid, a 2×2 block off it.
        let on = voxelize(&cases[2].shape, cases[2].dims);
        let off = voxelize(&cases[3].shape, cases[3].dims);
        let count_slice = |m: &crate::volume::Mask| {
            (0..40)
                .flat_map(|j| (0..40).map(move |i| (i, j)))
                .filter(|&(i, j)| m.get(i, j, 20))
                .count()
        };
        assert_eq!(count_slice(&on), 5);
        assert_eq!(count_slice(&off), 4);
        // The spheres have outside voxels between them on the line of centres.
        if let Shape::TwoSpheres { .. } = cases[6].shape {
            let m = voxelize(&cases[6].shape, cases[6].dims);
            assert!(!m.get(20, 20, 20));
            assert!(m.get(19, 20, 20) && m.get(21, 20, 20));
        }
    }

    #[test]
    fn binary_field_keeps_an_axis_aligned_plate_closed() {
        let plate = &thin_cases()[0];
        let m = voxelize(&plate.shape, plate.dims);
        let r = CpuRenderer::new(Field::from_mask(&m, FieldKind::Binary));
        let t = measure_thin(&r, plate, Filter::Trilinear);
        assert_eq!(t.rays, 400);
        assert_eq!(t.closed, 1.0);
        // ±1/2 trilinear: the surface is halfway between the layers: thickness 1.
        assert!((t.size - 1.0).abs() < 1e-6, "{}", t.size);
    }
}
