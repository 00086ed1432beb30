//! Trilinear interpolation of the same field's corner values (the paper's Fig. 1 baseline).

use super::CellCoefficients;
use glam::DVec3;

/// Value of the trilinear interpolant of the corners' `f` at local point `p`.
#[inline]
pub fn trilinear_value(c: &CellCoefficients, p: DVec3) -> f64 {
    trilinear_gradient(c, p).0
}

/// Value and gradient (field index coordinates) of the trilinear interpolant.
#[inline]
pub fn trilinear_gradient(c: &CellCoefficients, p: DVec3) -> (f64, DVec3) {
    let f = |n: usize| c[n][0];
    let (u, v, w) = (p.x, p.y, p.z);
    // Lerp along x on the four x-edges, then y, then z.
    let x00 = f(0) + u * (f(1) - f(0));
    let x10 = f(2) + u * (f(3) - f(2));
    let x01 = f(4) + u * (f(5) - f(4));
    let x11 = f(6) + u * (f(7) - f(6));
    let y0 = x00 + v * (x10 - x00);
    let y1 = x01 + v * (x11 - x01);
    let value = y0 + w * (y1 - y0);
    let dx0 = (f(1) - f(0)) + v * ((f(3) - f(2)) - (f(1) - f(0)));
    let dx1 = (f(5) - f(4)) + v * ((f(7) - f(6)) - (f(5) - f(4)));
    let gx = dx0 + w * (dx1 - dx0);
    let dy0 = x10 - x00;
    let dy1 = x11 - x01;
    let gy = dy0 + w * (dy1 - dy0);
    let gz = y1 - y0;
    (value, DVec3::new(gx, gy, gz))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(values: [f64; 8]) -> CellCoefficients {
        let mut c = [[0.0; 8]; 8];
        for n in 0..8 {
            c[n][0] = values[n];
        }
        c
    }

    #[test]
    fn corners_and_centre() {
        let vals = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let c = cell(vals);
        for (n, &want) in vals.iter().enumerate() {
            let p = DVec3::new((n & 1) as f64, ((n >> 1) & 1) as f64, (n >> 2) as f64);
            assert_eq!(trilinear_value(&c, p), want);
        }
        assert_eq!(trilinear_value(&c, DVec3::splat(0.5)), 4.5);
        // f = 1 + x + 2y + 4z exactly: gradient (1, 2, 4) everywhere.
        let (_, g) = trilinear_gradient(&c, DVec3::new(0.3, 0.8, 0.1));
        assert!((g - DVec3::new(1.0, 2.0, 4.0)).length() < 1e-12);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let c = cell([0.3, -1.0, 2.0, 0.7, -0.2, 1.5, -0.8, 0.1]);
        let p = DVec3::new(0.37, 0.61, 0.23);
        let (_, g) = trilinear_gradient(&c, p);
        let h = 1e-6;
        for a in 0..3 {
            let mut e = DVec3::ZERO;
            e[a] = h;
            let fd = (trilinear_value(&c, p + e) - trilinear_value(&c, p - e)) / (2.0 * h);
            assert!((fd - g[a]).abs() < 1e-8);
        }
    }
}
