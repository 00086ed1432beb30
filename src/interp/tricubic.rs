//! Tricubic Hermite interpolation: the tensor product of the 1D cubic Hermite basis over the 8
//! corners and the 8 derivative orders `f, f_x, f_y, f_z, f_xy, f_xz, f_yz, f_xyz` (64 terms).

use super::{CellCoefficients, ORDERS};
use glam::DVec3;

/// 1D Hermite weights at `t`: `w[corner][order]`, corner 0 or 1, order 0 (value) or 1 (derivative):
/// `[[H0, K0], [H1, K1]]` with H0 = 2t³−3t²+1, H1 = −2t³+3t², K0 = t³−2t²+t, K1 = t³−t².
#[inline]
pub fn hermite_weights(t: f64) -> [[f64; 2]; 2] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        [2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + t],
        [-2.0 * t3 + 3.0 * t2, t3 - t2],
    ]
}

/// d/dt of [`hermite_weights`].
#[inline]
pub fn hermite_weights_derivative(t: f64) -> [[f64; 2]; 2] {
    let t2 = t * t;
    [
        [6.0 * t2 - 6.0 * t, 3.0 * t2 - 4.0 * t + 1.0],
        [-6.0 * t2 + 6.0 * t, 3.0 * t2 - 2.0 * t],
    ]
}

#[inline]
fn tensor_sum(
    c: &CellCoefficients,
    wx: &[[f64; 2]; 2],
    wy: &[[f64; 2]; 2],
    wz: &[[f64; 2]; 2],
) -> f64 {
    let mut sum = 0.0;
    for (n, rec) in c.iter().enumerate() {
        let (a, b, d) = (n & 1, (n >> 1) & 1, n >> 2);
        for (slot, o) in ORDERS.iter().enumerate() {
            sum += rec[slot] * wx[a][o[0]] * wy[b][o[1]] * wz[d][o[2]];
        }
    }
    sum
}

/// Value of the tricubic Hermite interpolant at local point `p`.
#[inline]
pub fn tricubic_value(c: &CellCoefficients, p: DVec3) -> f64 {
    tensor_sum(
        c,
        &hermite_weights(p.x),
        &hermite_weights(p.y),
        &hermite_weights(p.z),
    )
}

/// Value and gradient (with respect to local = field index coordinates) at `p`.
#[inline]
pub fn tricubic_gradient(c: &CellCoefficients, p: DVec3) -> (f64, DVec3) {
    let (wx, wy, wz) = (
        hermite_weights(p.x),
        hermite_weights(p.y),
        hermite_weights(p.z),
    );
    let (dx, dy, dz) = (
        hermite_weights_derivative(p.x),
        hermite_weights_derivative(p.y),
        hermite_weights_derivative(p.z),
    );
    (
        tensor_sum(c, &wx, &wy, &wz),
        DVec3::new(
            tensor_sum(c, &dx, &wy, &wz),
            tensor_sum(c, &wx, &dy, &wz),
            tensor_sum(c, &wx, &wy, &dz),
        ),
    )
}

/// A cell's Hermite data as a 4×4×4 tensor `t[z][y][x]`, each index `2 · corner + order` along
/// its axis, so that [`HermiteTensor::value_gradient`] contracts one axis at a time: ≈ 200
/// multiplications for the value and gradient against [`tricubic_gradient`]'s ≈ 800. For many
/// evaluations in one cell (the mesh's projections, `mesh`); CPU only, no shader twin, equal to
/// [`tricubic_gradient`] to rounding (tested).
#[derive(Debug, Clone, Copy)]
pub struct HermiteTensor([[[f64; 4]; 4]; 4]);

impl HermiteTensor {
    pub fn new(c: &CellCoefficients) -> HermiteTensor {
        let mut t = [[[0.0; 4]; 4]; 4];
        for (n, rec) in c.iter().enumerate() {
            let (a, b, d) = (n & 1, (n >> 1) & 1, n >> 2);
            for (slot, o) in ORDERS.iter().enumerate() {
                t[2 * d + o[2]][2 * b + o[1]][2 * a + o[0]] = rec[slot];
            }
        }
        HermiteTensor(t)
    }

    /// From the tensor itself, `t[z][y][x]` (see the type's doc).
    pub fn from_array(t: [[[f64; 4]; 4]; 4]) -> HermiteTensor {
        HermiteTensor(t)
    }

    /// Entry `x + 4 (y + 4 z)`.
    pub fn entry(&self, n: usize) -> f64 {
        self.0[n / 16][(n / 4) % 4][n % 4]
    }

    /// [`tricubic_gradient`]: the value and gradient at local point `p`.
    #[inline]
    pub fn value_gradient(&self, p: DVec3) -> (f64, DVec3) {
        let flat = |w: [[f64; 2]; 2]| [w[0][0], w[0][1], w[1][0], w[1][1]];
        let (wx, wy, wz) = (
            flat(hermite_weights(p.x)),
            flat(hermite_weights(p.y)),
            flat(hermite_weights(p.z)),
        );
        let (dx, dy, dz) = (
            flat(hermite_weights_derivative(p.x)),
            flat(hermite_weights_derivative(p.y)),
            flat(hermite_weights_derivative(p.z)),
        );
        // Over z: the plane weighted by the basis and by its derivative.
        let mut plane = [[0.0; 4]; 4];
        let mut plane_dz = [[0.0; 4]; 4];
        for (z, slab) in self.0.iter().enumerate() {
            for y in 0..4 {
                for x in 0..4 {
                    plane[y][x] += slab[y][x] * wz[z];
                    plane_dz[y][x] += slab[y][x] * dz[z];
                }
            }
        }
        // Over y: rows for the value (and d/dx), d/dy and d/dz.
        let (mut row, mut row_dy, mut row_dz) = ([0.0; 4], [0.0; 4], [0.0; 4]);
        for y in 0..4 {
            for x in 0..4 {
                row[x] += plane[y][x] * wy[y];
                row_dy[x] += plane[y][x] * dy[y];
                row_dz[x] += plane_dz[y][x] * wy[y];
            }
        }
        let dot =
            |a: &[f64; 4], b: &[f64; 4]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
        (
            dot(&row, &wx),
            DVec3::new(dot(&row, &dx), dot(&row_dy, &wx), dot(&row_dz, &wx)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{cell_coefficients, Field, FieldKind};
    use glam::DMat4;

    /// A deterministic pseudo-random sequence (no dependency needed for tests).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// A random polynomial of degree ≤ 3 in each variable: 64 coefficients a[i][j][k] x^i y^j z^k.
    fn random_tricubic(rng: &mut Lcg) -> [f64; 64] {
        let mut a = [0.0; 64];
        for v in a.iter_mut() {
            *v = rng.next();
        }
        a
    }

    fn poly_eval(a: &[f64; 64], p: DVec3, d: [usize; 3]) -> f64 {
        // Partial derivative of order d of sum a_ijk x^i y^j z^k.
        let term = |e: usize, o: usize, x: f64| -> f64 {
            if o > e {
                return 0.0;
            }
            let mut c = 1.0;
            for m in 0..o {
                c *= (e - m) as f64;
            }
            c * x.powi((e - o) as i32)
        };
        let mut s = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                for k in 0..4 {
                    s += a[i + 4 * j + 16 * k]
                        * term(i, d[0], p.x)
                        * term(j, d[1], p.y)
                        * term(k, d[2], p.z);
                }
            }
        }
        s
    }

    fn exact_coefficients(a: &[f64; 64]) -> CellCoefficients {
        let mut c = [[0.0; 8]; 8];
        for (n, rec) in c.iter_mut().enumerate() {
            let corner = DVec3::new((n & 1) as f64, ((n >> 1) & 1) as f64, (n >> 2) as f64);
            for (slot, o) in ORDERS.iter().enumerate() {
                rec[slot] = poly_eval(a, corner, *o);
            }
        }
        c
    }

    #[test]
    fn basis_hand_values() {
        let w = hermite_weights(0.5);
        assert_eq!(w, [[0.5, 0.125], [0.5, -0.125]]);
        assert_eq!(hermite_weights(0.0), [[1.0, 0.0], [0.0, 0.0]]);
        assert_eq!(hermite_weights(1.0), [[0.0, 0.0], [1.0, 0.0]]);
        assert_eq!(hermite_weights_derivative(0.0), [[0.0, 1.0], [0.0, 0.0]]);
        assert_eq!(hermite_weights_derivative(1.0), [[0.0, 0.0], [0.0, 1.0]]);
    }

    #[test]
    fn reproduces_random_tricubic_polynomials() {
        let mut rng = Lcg(7);
        for _ in 0..20 {
            let a = random_tricubic(&mut rng);
            let c = exact_coefficients(&a);
            for _ in 0..20 {
                let p = DVec3::new(
                    rng.next() * 0.5 + 0.5,
                    rng.next() * 0.5 + 0.5,
                    rng.next() * 0.5 + 0.5,
                );
                let (v, g) = tricubic_gradient(&c, p);
                assert!((v - poly_eval(&a, p, [0, 0, 0])).abs() < 1e-12);
                assert!((tricubic_value(&c, p) - v).abs() < 1e-14);
                let want = DVec3::new(
                    poly_eval(&a, p, [1, 0, 0]),
                    poly_eval(&a, p, [0, 1, 0]),
                    poly_eval(&a, p, [0, 0, 1]),
                );
                assert!((g - want).length() < 1e-11);
            }
        }
    }

    #[test]
    fn the_tensor_gives_the_gradient_of_the_interpolant() {
        let mut rng = Lcg(13);
        for _ in 0..20 {
            let mut c = [[0.0; 8]; 8];
            for rec in c.iter_mut() {
                for v in rec.iter_mut() {
                    *v = rng.next();
                }
            }
            let t = HermiteTensor::new(&c);
            for _ in 0..20 {
                let p = DVec3::new(
                    rng.next() * 0.5 + 0.5,
                    rng.next() * 0.5 + 0.5,
                    rng.next() * 0.5 + 0.5,
                );
                let (v, g) = t.value_gradient(p);
                let (want_v, want_g) = tricubic_gradient(&c, p);
                assert!((v - want_v).abs() < 1e-13, "{v} vs {want_v}");
                assert!((g - want_g).length() < 1e-12, "{g} vs {want_g}");
            }
        }
    }

    #[test]
    fn corner_values_and_derivatives_reproduced() {
        let mut rng = Lcg(3);
        let mut c = [[0.0; 8]; 8];
        for rec in c.iter_mut() {
            for v in rec.iter_mut() {
                *v = rng.next();
            }
        }
        for (n, rec) in c.iter().enumerate() {
            let p = DVec3::new((n & 1) as f64, ((n >> 1) & 1) as f64, (n >> 2) as f64);
            let (v, g) = tricubic_gradient(&c, p);
            assert!((v - rec[0]).abs() < 1e-14);
            assert!((g - DVec3::new(rec[1], rec[2], rec[3])).length() < 1e-13);
            // Mixed derivative f_xy by a central difference of the gradient.
            let h = 1e-5;
            let q = |dy: f64| {
                let pp = DVec3::new(p.x, (p.y + dy).clamp(0.0, 1.0), p.z);
                (tricubic_gradient(&c, pp).1.x, pp.y)
            };
            let ((a, ya), (b, yb)) = (q(-h), q(h));
            assert!(((b - a) / (yb - ya) - rec[4]).abs() < 1e-4); // one-sided at the faces
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Lcg(11);
        let mut c = [[0.0; 8]; 8];
        for rec in c.iter_mut() {
            for v in rec.iter_mut() {
                *v = rng.next();
            }
        }
        let h = 1e-6;
        for _ in 0..50 {
            let p = DVec3::new(
                rng.next() * 0.4 + 0.5,
                rng.next() * 0.4 + 0.5,
                rng.next() * 0.4 + 0.5,
            );
            let (_, g) = tricubic_gradient(&c, p);
            for axis in 0..3 {
                let mut e = DVec3::ZERO;
                e[axis] = h;
                let fd = (tricubic_value(&c, p + e) - tricubic_value(&c, p - e)) / (2.0 * h);
                assert!((fd - g[axis]).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn c1_across_cell_faces() {
        // Two neighbouring cells of a field built from shared per-voxel derivatives agree in
        // value and gradient on their common face.
        let mut rng = Lcg(5);
        let dims = [5, 5, 5];
        let values: Vec<f32> = (0..125).map(|_| rng.next() as f32).collect();
        let field = Field::from_values(dims, &values, DMat4::IDENTITY, FieldKind::Binary);
        let left = cell_coefficients(&field, 1, 1, 1);
        let right = cell_coefficients(&field, 2, 1, 1);
        let above = cell_coefficients(&field, 1, 2, 1);
        for _ in 0..30 {
            let (s, t) = (rng.next() * 0.5 + 0.5, rng.next() * 0.5 + 0.5);
            let (va, ga) = tricubic_gradient(&left, DVec3::new(1.0, s, t));
            let (vb, gb) = tricubic_gradient(&right, DVec3::new(0.0, s, t));
            assert!((va - vb).abs() < 1e-12 && (ga - gb).length() < 1e-12);
            let (va, ga) = tricubic_gradient(&left, DVec3::new(s, 1.0, t));
            let (vb, gb) = tricubic_gradient(&above, DVec3::new(s, 0.0, t));
            assert!((va - vb).abs() < 1e-12 && (ga - gb).length() < 1e-12);
        }
    }
}
