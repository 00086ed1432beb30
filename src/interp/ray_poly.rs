//! The interpolants as the GPU evaluates them: along a ray segment inside one cell, the
//! interpolant is a polynomial of degree ≤ 9 in the segment parameter s ∈ [0, 1], built once per
//! candidate cell from the cell's 4×4×4 stencil; root finding then costs a Horner evaluation per
//! step. The Hermite tricubic with central-difference derivatives is exactly the tensor-product
//! Catmull–Rom spline of the stencil; trilinear uses the middle two samples per axis.
//! CPU twins of `axis_weights`, `ray_polynomial` and `poly_value_slope` in `shaders/interp.wgsl`.

use crate::render::Filter;
use glam::DVec3;

/// Weights of the four samples (offsets −1..=2) along one axis, each a cubic in s for the
/// coordinate x(s) = x0 + dx·s: `w[i][m]` is the coefficient of s^m.
pub fn axis_weights(filter: Filter, x0: f64, dx: f64) -> [[f64; 4]; 4] {
    let x1 = [x0, dx, 0.0, 0.0];
    let x2 = [x0 * x0, 2.0 * x0 * dx, dx * dx, 0.0];
    let x3 = [
        x0 * x0 * x0,
        3.0 * x0 * x0 * dx,
        3.0 * x0 * dx * dx,
        dx * dx * dx,
    ];
    let one = [1.0, 0.0, 0.0, 0.0];
    let comb =
        |a: f64, p: [f64; 4], b: f64, q: [f64; 4], c: f64, r: [f64; 4], d: f64, s: [f64; 4]| {
            let mut o = [0.0; 4];
            for m in 0..4 {
                o[m] = a * p[m] + b * q[m] + c * r[m] + d * s[m];
            }
            o
        };
    match filter {
        Filter::Tricubic => [
            comb(0.0, one, -0.5, x1, 1.0, x2, -0.5, x3),
            comb(1.0, one, 0.0, x1, -2.5, x2, 1.5, x3),
            comb(0.0, one, 0.5, x1, 2.0, x2, -1.5, x3),
            comb(0.0, one, 0.0, x1, -0.5, x2, 0.5, x3),
        ],
        Filter::Trilinear => [
            [0.0; 4],
            comb(1.0, one, -1.0, x1, 0.0, x2, 0.0, x3),
            x1,
            [0.0; 4],
        ],
    }
}

/// The interpolant along p(s) = a + (b − a)·s (local cell coordinates) as polynomial
/// coefficients, lowest first. `samples[i + 4j + 16k]` is voxel cell + (i−1, j−1, k−1).
// Index loops on purpose: the same index arithmetic as the shader.
#[allow(clippy::needless_range_loop)]
pub fn ray_polynomial(samples: &[f64; 64], filter: Filter, a: DVec3, b: DVec3) -> [f64; 10] {
    let wx = axis_weights(filter, a.x, b.x - a.x);
    let wy = axis_weights(filter, a.y, b.y - a.y);
    let wz = axis_weights(filter, a.z, b.z - a.z);
    let mut c = [0.0; 10];
    for k in 0..4 {
        let mut h = [0.0; 7];
        for j in 0..4 {
            let n = 4 * j + 16 * k;
            let mut g = [0.0; 4];
            for (i, wxi) in wx.iter().enumerate() {
                for m in 0..4 {
                    g[m] += wxi[m] * samples[n + i];
                }
            }
            for (p, q) in wy[j].iter().enumerate() {
                for (r, gv) in g.iter().enumerate() {
                    h[p + r] += q * gv;
                }
            }
        }
        for (p, r) in wz[k].iter().enumerate() {
            for (m, hv) in h.iter().enumerate() {
                c[m + p] += r * hv;
            }
        }
    }
    c
}

/// Value and derivative of the polynomial at s (Horner).
pub fn poly_value_slope(c: &[f64; 10], s: f64) -> (f64, f64) {
    let mut v = c[9];
    let mut d = 0.0;
    for m in (0..9).rev() {
        d = d * s + v;
        v = v * s + c[m];
    }
    (v, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{cell_coefficients, Field, FieldKind};
    use crate::interp::{tricubic_value, trilinear_value};
    use glam::DMat4;

    #[test]
    fn ray_polynomial_equals_the_hermite_interpolant() {
        let dims = [6, 6, 6];
        let mut seed = 17u64;
        let values: Vec<f32> = (0..216)
            .map(|_| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5) as f32
            })
            .collect();
        let field = Field::from_values(dims, &values, DMat4::IDENTITY, FieldKind::Binary);
        // Cells at the border too (clamped stencils).
        for cell in [[2usize, 2usize, 1usize], [0, 0, 0], [4, 3, 4]] {
            let mut samples = [0.0; 64];
            for (n, v) in samples.iter_mut().enumerate() {
                *v = field.get_clamped(
                    cell[0] as isize + (n % 4) as isize - 1,
                    cell[1] as isize + ((n / 4) % 4) as isize - 1,
                    cell[2] as isize + (n / 16) as isize - 1,
                );
            }
            let coeffs = cell_coefficients(&field, cell[0], cell[1], cell[2]);
            let (a, b) = (DVec3::new(0.1, 0.9, 0.3), DVec3::new(0.8, 0.05, 1.0));
            for filter in [Filter::Tricubic, Filter::Trilinear] {
                let poly = ray_polynomial(&samples, filter, a, b);
                for n in 0..=10 {
                    let s = n as f64 / 10.0;
                    let p = a + (b - a) * s;
                    let want = match filter {
                        Filter::Tricubic => tricubic_value(&coeffs, p),
                        Filter::Trilinear => trilinear_value(&coeffs, p),
                    };
                    let (v, d) = poly_value_slope(&poly, s);
                    assert!((v - want).abs() < 1e-12, "{filter:?} s={s}: {v} vs {want}");
                    let h = 1e-6;
                    let fd = (poly_value_slope(&poly, s + h).0 - poly_value_slope(&poly, s - h).0)
                        / (2.0 * h);
                    assert!((d - fd).abs() < 1e-6);
                }
            }
        }
    }
}
