//! Analytic shapes in voxel index coordinates, with exact signed distance (negative inside).

use crate::volume::Mask;
use glam::{DMat4, DVec3};
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Sphere {
        centre: DVec3,
        radius: f64,
    },
    /// Axis along z.
    Torus {
        centre: DVec3,
        major: f64,
        minor: f64,
    },
    /// All points within `radius` of the segment `a`–`b`.
    Capsule {
        a: DVec3,
        b: DVec3,
        radius: f64,
    },
    /// A box of half-size `half` with its edges rounded by `radius` (the SDF of a rounded box).
    RoundedBox {
        centre: DVec3,
        half: DVec3,
        radius: f64,
    },
    /// A box with sharp edges and faces along the orthonormal `axes`, of half-size `half` along
    /// each (a plate when one half-size is small).
    OrientedBox {
        centre: DVec3,
        axes: [DVec3; 3],
        half: DVec3,
    },
    /// An ellipsoid with semi-axes `radii` along the orthonormal `axes`.
    Ellipsoid {
        centre: DVec3,
        axes: [DVec3; 3],
        radii: DVec3,
    },
    /// The union of two disjoint spheres of one radius.
    TwoSpheres {
        a: DVec3,
        b: DVec3,
        radius: f64,
    },
}

impl Shape {
    pub fn name(&self) -> String {
        match self {
            Shape::Sphere { radius, .. } => format!("sphere R{radius}"),
            Shape::Torus { major, minor, .. } => format!("torus R{major} r{minor}"),
            Shape::Capsule { radius, .. } => format!("capsule r{radius}"),
            Shape::RoundedBox { radius, .. } => format!("rounded box r{radius}"),
            Shape::OrientedBox { half, .. } => {
                format!("box {}x{}x{}", 2.0 * half.x, 2.0 * half.y, 2.0 * half.z)
            }
            Shape::Ellipsoid { radii, .. } => {
                format!("ellipsoid {}x{}x{}", radii.x, radii.y, radii.z)
            }
            Shape::TwoSpheres { a, b, radius } => {
                format!(
                    "two spheres R{radius} gap {:.2}",
                    (b - a).length() - 2.0 * radius
                )
            }
        }
    }

    /// Exact Euclidean signed distance (in voxels).
    pub fn sdf(&self, p: DVec3) -> f64 {
        match *self {
            Shape::Sphere { centre, radius } => (p - centre).length() - radius,
            Shape::Torus {
                centre,
                major,
                minor,
            } => {
                let q = p - centre;
                let ring = (q.x * q.x + q.y * q.y).sqrt() - major;
                (ring * ring + q.z * q.z).sqrt() - minor
            }
            Shape::Capsule { a, b, radius } => {
                let ab = b - a;
                let h = ((p - a).dot(ab) / ab.dot(ab)).clamp(0.0, 1.0);
                (p - a - ab * h).length() - radius
            }
            Shape::RoundedBox {
                centre,
                half,
                radius,
            } => {
                let q = (p - centre).abs() - (half - DVec3::splat(radius));
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0) - radius
            }
            Shape::OrientedBox { centre, axes, half } => {
                let r = p - centre;
                let local = DVec3::new(r.dot(axes[0]), r.dot(axes[1]), r.dot(axes[2]));
                let q = local.abs() - half;
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
            }
            Shape::Ellipsoid {
                centre,
                axes,
                radii,
            } => {
                let r = p - centre;
                let local = DVec3::new(r.dot(axes[0]), r.dot(axes[1]), r.dot(axes[2]));
                ellipsoid_sdf(local, radii)
            }
            Shape::TwoSpheres { a, b, radius } => {
                ((p - a).length() - radius).min((p - b).length() - radius)
            }
        }
    }

    /// Unit outward normal at the closest surface point (the SDF's gradient), by central
    /// differences of the exact SDF.
    pub fn normal(&self, p: DVec3) -> DVec3 {
        let h = 1e-5;
        DVec3::new(
            self.sdf(p + DVec3::X * h) - self.sdf(p - DVec3::X * h),
            self.sdf(p + DVec3::Y * h) - self.sdf(p - DVec3::Y * h),
            self.sdf(p + DVec3::Z * h) - self.sdf(p - DVec3::Z * h),
        )
        .normalize_or_zero()
    }

    /// Exact enclosed volume (voxels³).
    pub fn volume(&self) -> f64 {
        use std::f64::consts::PI;
        match *self {
            Shape::Sphere { radius, .. } => 4.0 / 3.0 * PI * radius.powi(3),
            Shape::Torus { major, minor, .. } => 2.0 * PI * PI * major * minor * minor,
            Shape::Capsule { a, b, radius } => {
                PI * radius * radius * (a - b).length() + 4.0 / 3.0 * PI * radius.powi(3)
            }
            Shape::RoundedBox { half, radius, .. } => {
                let c = half - DVec3::splat(radius);
                let (x, y, z) = (2.0 * c.x, 2.0 * c.y, 2.0 * c.z);
                x * y * z
                    + 2.0 * radius * (x * y + y * z + x * z)
                    + PI * radius * radius * (x + y + z)
                    + 4.0 / 3.0 * PI * radius.powi(3)
            }
            Shape::OrientedBox { half, .. } => 8.0 * half.x * half.y * half.z,
            Shape::Ellipsoid { radii, .. } => 4.0 / 3.0 * PI * radii.x * radii.y * radii.z,
            Shape::TwoSpheres { radius, .. } => 2.0 * 4.0 / 3.0 * PI * radius.powi(3),
        }
    }

    /// Centre and a radius enclosing the shape.
    pub fn bounds(&self) -> (DVec3, f64) {
        match *self {
            Shape::Sphere { centre, radius } => (centre, radius),
            Shape::Torus {
                centre,
                major,
                minor,
            } => (centre, major + minor),
            Shape::Capsule { a, b, radius } => ((a + b) * 0.5, (a - b).length() * 0.5 + radius),
            Shape::RoundedBox { centre, half, .. } => (centre, half.length()),
            Shape::OrientedBox { centre, half, .. } => (centre, half.length()),
            Shape::Ellipsoid { centre, radii, .. } => (centre, radii.max_element()),
            Shape::TwoSpheres { a, b, radius } => ((a + b) * 0.5, (a - b).length() * 0.5 + radius),
        }
    }

    /// The shape a test volume's JSON sidecar describes (`shape`: sphere or torus, as in
    /// `../shared/data`), or `None` if it describes none.
    pub fn from_sidecar(json_path: &Path) -> Option<Shape> {
        let text = std::fs::read_to_string(json_path).ok()?;
        let v: serde_json::Value = serde_json::from_str(&text).ok()?;
        let c = v.get("centre_voxel_coords")?.as_array()?;
        let centre = DVec3::new(
            c.first()?.as_f64()?,
            c.get(1)?.as_f64()?,
            c.get(2)?.as_f64()?,
        );
        match v.get("shape")?.as_str()? {
            "sphere" => Some(Shape::Sphere {
                centre,
                radius: v.get("radius_voxels")?.as_f64()?,
            }),
            "torus" => Some(Shape::Torus {
                centre,
                major: v.get("major_radius_R_voxels")?.as_f64()?,
                minor: v.get("minor_radius_r_voxels")?.as_f64()?,
            }),
            _ => None,
        }
    }
}

/// Exact signed distance from `p` (in the ellipsoid's frame) to the ellipsoid with semi-axes
/// `radii`: the closest point is `x_i = r_i² y_i / (r_i² + t)` (y = |p|, by symmetry), with the
/// Lagrange multiplier `t > −min r_i²` the root of `Σ (r_i y_i / (r_i² + t))² = 1`, which
/// decreases monotonically in t: found by bisection. Written out because no crate of this
/// project's dependencies has it; the measurements only need it to ≈ 1e-12 voxel.
fn ellipsoid_sdf(p: DVec3, radii: DVec3) -> f64 {
    let y = p.abs();
    let (r, yv) = (radii.to_array(), y.to_array());
    let g = |t: f64| -> f64 {
        (0..3)
            .map(|i| {
                let v = r[i] * yv[i] / (r[i] * r[i] + t);
                v * v
            })
            .sum::<f64>()
            - 1.0
    };
    let rmin = radii.min_element();
    // Bracket: g → +∞ (or ≥ 0) near −rmin², g < 0 for t ≥ |p| · rmax.
    let mut lo = -rmin * rmin;
    let mut hi = y.length() * radii.max_element() + 1.0;
    if g(hi) > 0.0 {
        hi *= 4.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let t = 0.5 * (lo + hi);
    let closest = DVec3::new(
        r[0] * r[0] * yv[0] / (r[0] * r[0] + t),
        r[1] * r[1] * yv[1] / (r[1] * r[1] + t),
        r[2] * r[2] * yv[2] / (r[2] * r[2] + t),
    );
    let inside = (y / radii).length_squared() <= 1.0;
    let mut d = (y - closest).length();
    if inside {
        // With p's coordinate along the smallest axis zero the root lies at t = −min r_i²
        // itself (the closest point is then off that axis's plane): the surface point for that
        // t, a candidate that is exact there and never nearer than the truth elsewhere.
        let k = (0..3).min_by(|&a, &b| r[a].total_cmp(&r[b])).unwrap_or(2);
        let t0 = -rmin * rmin;
        let mut x = [0.0; 3];
        let mut rest = 1.0;
        for i in (0..3).filter(|&i| i != k && r[i] > rmin) {
            x[i] = r[i] * r[i] * yv[i] / (r[i] * r[i] + t0);
            rest -= (x[i] / r[i]).powi(2);
        }
        if rest >= 0.0 && (0..3).all(|i| i == k || r[i] > rmin) {
            x[k] = rmin * rest.sqrt();
            d = d.min((y - DVec3::from_array(x)).length());
        }
        -d
    } else {
        d
    }
}

/// Voxelize a shape: a voxel is inside when its centre is (no partial volume). Identity affine.
pub fn voxelize(shape: &Shape, dims: [usize; 3]) -> Mask {
    voxelize_spaced(shape, dims, DVec3::ONE)
}

/// [`voxelize`] on a grid of voxel size `spacing`: voxel (i, j, k) is at `(i, j, k) · spacing`,
/// which is also its world position (the affine is that scaling).
pub fn voxelize_spaced(shape: &Shape, dims: [usize; 3], spacing: DVec3) -> Mask {
    Mask::from_fn(dims, DMat4::from_scale(spacing), |i, j, k| {
        shape.sdf(DVec3::new(i as f64, j as f64, k as f64) * spacing) <= 0.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_distances() {
        let radii = DVec3::new(9.0, 6.0, 3.5);
        let e = Shape::Ellipsoid {
            centre: DVec3::new(1.0, 2.0, 3.0),
            axes: [DVec3::X, DVec3::Y, DVec3::Z],
            radii,
        };
        // On the axes: the distance along the axis.
        let c = DVec3::new(1.0, 2.0, 3.0);
        assert!((e.sdf(c + DVec3::X * 11.0) - 2.0).abs() < 1e-9);
        assert!((e.sdf(c + DVec3::Z * 5.0) - 1.5).abs() < 1e-9);
        assert!((e.sdf(c + DVec3::Y * 5.0) + 1.0).abs() < 1e-9);
        // The centre is the smallest semi-axis deep.
        assert!((e.sdf(c) + 3.5).abs() < 1e-9);
        // Off the axes: a surface point at parameter angles, moved along its normal.
        let (u, v) = (0.7f64, 1.1f64);
        let s = DVec3::new(
            radii.x * v.sin() * u.cos(),
            radii.y * v.sin() * u.sin(),
            radii.z * v.cos(),
        );
        let n = (s / (radii * radii)).normalize();
        for d in [-0.8, 0.3, 2.0] {
            let got = e.sdf(c + s + n * d);
            assert!((got - d).abs() < 1e-8, "{d}: {got}");
        }
        // A rotated copy measures the same.
        let axes = [
            DVec3::new(0.6, 0.8, 0.0),
            DVec3::new(-0.8, 0.6, 0.0),
            DVec3::Z,
        ];
        let rot = Shape::Ellipsoid {
            centre: c,
            axes,
            radii,
        };
        let q = c + axes[0] * (s.x + n.x) + axes[1] * (s.y + n.y) + axes[2] * (s.z + n.z);
        assert!((rot.sdf(q) - 1.0).abs() < 1e-8);
    }

    #[test]
    fn sdf_hand_values() {
        let s = Shape::Sphere {
            centre: DVec3::ZERO,
            radius: 2.0,
        };
        assert_eq!(s.sdf(DVec3::new(3.0, 0.0, 0.0)), 1.0);
        assert!((s.normal(DVec3::new(0.0, 5.0, 0.0)) - DVec3::Y).length() < 1e-8);
        let t = Shape::Torus {
            centre: DVec3::ZERO,
            major: 5.0,
            minor: 1.0,
        };
        assert!((t.sdf(DVec3::new(5.0, 0.0, 0.0)) + 1.0).abs() < 1e-12);
        assert!((t.sdf(DVec3::new(0.0, 0.0, 0.0)) - (5.0 - 1.0)).abs() < 1e-12);
        let b = Shape::RoundedBox {
            centre: DVec3::ZERO,
            half: DVec3::splat(3.0),
            radius: 1.0,
        };
        assert!((b.sdf(DVec3::new(4.0, 0.0, 0.0)) - 1.0).abs() < 1e-12);
        let c = Shape::Capsule {
            a: DVec3::ZERO,
            b: DVec3::X * 4.0,
            radius: 1.0,
        };
        assert!((c.sdf(DVec3::new(2.0, 3.0, 0.0)) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn voxel_count_matches_volume() {
        let s = Shape::Sphere {
            centre: DVec3::new(15.3, 16.1, 15.7),
            radius: 9.2,
        };
        let m = voxelize(&s, [32, 32, 32]);
        let rel = (m.count_inside() as f64 - s.volume()).abs() / s.volume();
        assert!(rel < 0.01, "{rel}");
        let b = Shape::RoundedBox {
            centre: DVec3::splat(15.5),
            half: DVec3::new(9.0, 7.0, 5.0),
            radius: 2.0,
        };
        let m = voxelize(&b, [32, 32, 32]);
        let rel = (m.count_inside() as f64 - b.volume()).abs() / b.volume();
        assert!(rel < 0.02, "{rel}");
    }
}
