//! The eight numbers per voxel the Hermite interpolant needs (SPEC §2): `f` and its central
//! differences `f_x f_y f_z f_xy f_xz f_yz f_xyz`; mixed ones are differences of differences.
//! At the outermost grid layer indices are clamped (one-sided differences).

use super::Field;
use crate::interp::{CellCoefficients, HermiteTensor, ORDERS};

/// `[f, f_x, f_y, f_z, f_xy, f_xz, f_yz, f_xyz]` at voxel (i, j, k) by central differences.
pub fn corner_derivatives(field: &Field, i: usize, j: usize, k: usize) -> [f64; 8] {
    let (i, j, k) = (i as isize, j as isize, k as isize);
    derivatives_of(|a, b, c| field.get_clamped(i + a, j + b, k + c))
}

/// [`corner_derivatives`] from the values `f(a, b, c)` at the voxel's offsets (−1 ..= 1 per axis).
#[inline(always)]
fn derivatives_of(f: impl Fn(isize, isize, isize) -> f64) -> [f64; 8] {
    // Taps of the central difference (shift(+1) − shift(−1))/2, or the identity.
    fn taps(differentiated: usize) -> &'static [(isize, f64)] {
        if differentiated == 1 {
            &[(-1, -0.5), (1, 0.5)]
        } else {
            &[(0, 1.0)]
        }
    }
    let mut out = [0.0; 8];
    for (slot, o) in ORDERS.iter().enumerate() {
        let mut sum = 0.0;
        for &(a, wa) in taps(o[0]) {
            for &(b, wb) in taps(o[1]) {
                for &(c, wc) in taps(o[2]) {
                    sum += wa * wb * wc * f(a, b, c);
                }
            }
        }
        out[slot] = sum;
    }
    out
}

/// The 4³ voxels of cell (i, j, k)'s stencil, `v[z][y][x]` for voxel (i − 1 + x, j − 1 + y,
/// k − 1 + z), indices clamped to the grid; away from the grid's border by rows of the block
/// grid.
fn cell_values(field: &Field, i: usize, j: usize, k: usize) -> [[[f64; 4]; 4]; 4] {
    let mut v = [[[0.0f64; 4]; 4]; 4];
    let d = field.dims;
    if i >= 1 && j >= 1 && k >= 1 && i + 2 < d[0] && j + 2 < d[1] && k + 2 < d[2] {
        let mut row = [0.0f32; 4];
        for (c, plane) in v.iter_mut().enumerate() {
            for (b, out) in plane.iter_mut().enumerate() {
                field
                    .values
                    .read_row(j + b - 1, k + c - 1, i - 1..i + 3, &mut row);
                *out = row.map(f64::from);
            }
        }
        return v;
    }
    let (i, j, k) = (i as isize, j as isize, k as isize);
    for (c, plane) in v.iter_mut().enumerate() {
        for (b, row) in plane.iter_mut().enumerate() {
            for (a, x) in row.iter_mut().enumerate() {
                let o = |d: usize| d as isize - 1;
                *x = field.get_clamped(i + o(a), j + o(b), k + o(c));
            }
        }
    }
    v
}

/// The 8 corners' derivative records of cell (i, j, k) (corners (i..=i+1, j..=j+1, k..=k+1)),
/// each as [`corner_derivatives`] gives it: from the cell's 4³ voxels (indices clamped), read
/// once instead of 27 times a corner.
pub fn cell_coefficients(field: &Field, i: usize, j: usize, k: usize) -> CellCoefficients {
    let v = cell_values(field, i, j, k);
    std::array::from_fn(|n| {
        let corner = [n & 1, (n >> 1) & 1, n >> 2].map(|d| d as isize + 1);
        derivatives_of(|a, b, c| {
            v[(corner[2] + c) as usize][(corner[1] + b) as usize][(corner[0] + a) as usize]
        })
    })
}

/// [`HermiteTensor::new`] of [`cell_coefficients`], the differences taken one axis at a time
/// (≈ 100 operations instead of ≈ 220; equal to rounding, tested): for the meshes, which make
/// the tensor of every cell they project in.
pub fn cell_tensor(field: &Field, i: usize, j: usize, k: usize) -> HermiteTensor {
    let v = cell_values(field, i, j, k);
    // At the corners' positions 1 and 2 of an axis: the value (order 0) and the central
    // difference (order 1).
    let diff = |a: f64, b: f64| 0.5 * (b - a);
    // Along x: x[z][y][2 · corner + order].
    let mut x = [[[0.0; 4]; 4]; 4];
    for z in 0..4 {
        for y in 0..4 {
            let r = &v[z][y];
            x[z][y] = [r[1], diff(r[0], r[2]), r[2], diff(r[1], r[3])];
        }
    }
    // Along y: y[z][2 · corner + order][x].
    let mut y = [[[0.0; 4]; 4]; 4];
    for z in 0..4 {
        for e in 0..4 {
            let c = |b: usize| x[z][b][e];
            let col = [c(1), diff(c(0), c(2)), c(2), diff(c(1), c(3))];
            for (slot, value) in col.into_iter().enumerate() {
                y[z][slot][e] = value;
            }
        }
    }
    // Along z: t[2 · corner + order][y][x].
    let mut t = [[[0.0; 4]; 4]; 4];
    for b in 0..4 {
        for e in 0..4 {
            let c = |z: usize| y[z][b][e];
            let col = [c(1), diff(c(0), c(2)), c(2), diff(c(1), c(3))];
            for (slot, value) in col.into_iter().enumerate() {
                t[slot][b][e] = value;
            }
        }
    }
    HermiteTensor::from_array(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;
    use glam::DMat4;

    fn poly_field(p: impl Fn(f64, f64, f64) -> f64) -> Field {
        let dims = [6, 6, 6];
        let mut values = Vec::new();
        for k in 0..6 {
            for j in 0..6 {
                for i in 0..6 {
                    values.push(p(i as f64, j as f64, k as f64) as f32);
                }
            }
        }
        Field::from_values(dims, &values, DMat4::IDENTITY, FieldKind::Binary)
    }

    #[test]
    fn a_cells_tensor_is_that_of_its_coefficients() {
        let mut seed = 17u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let dims = [7, 6, 5];
        let values: Vec<f32> = (0..7 * 6 * 5).map(|_| next() as f32).collect();
        let field = Field::from_values(dims, &values, DMat4::IDENTITY, FieldKind::Binary);
        // Every cell, the ones at the border (clamped) too.
        for k in 0..4 {
            for j in 0..5 {
                for i in 0..6 {
                    let want = HermiteTensor::new(&cell_coefficients(&field, i, j, k));
                    let got = cell_tensor(&field, i, j, k);
                    for n in 0..64 {
                        let (a, b) = (got.entry(n), want.entry(n));
                        assert!(
                            (a - b).abs() < 1e-15,
                            "cell {i} {j} {k} entry {n}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn quadratic_derivatives_are_exact() {
        // Central differences are exact for polynomials of degree <= 2 per axis.
        let f = poly_field(|x, y, z| {
            1.0 + 2.0 * x - y + 0.5 * z + 3.0 * x * y - 2.0 * x * z
                + y * z
                + 0.25 * x * y * z
                + x * x
        });
        let d = corner_derivatives(&f, 2, 3, 2);
        let (x, y, z) = (2.0, 3.0, 2.0);
        let want = [
            1.0 + 2.0 * x - y + 0.5 * z + 3.0 * x * y - 2.0 * x * z
                + y * z
                + 0.25 * x * y * z
                + x * x,
            2.0 + 3.0 * y - 2.0 * z + 0.25 * y * z + 2.0 * x,
            -1.0 + 3.0 * x + z + 0.25 * x * z,
            0.5 - 2.0 * x + y + 0.25 * x * y,
            3.0 + 0.25 * z,
            -2.0 + 0.25 * y,
            1.0 + 0.25 * x,
            0.25,
        ];
        for n in 0..8 {
            assert!(
                (d[n] - want[n]).abs() < 1e-12,
                "order {n}: {} vs {}",
                d[n],
                want[n]
            );
        }
    }

    #[test]
    fn hand_computed_stencil() {
        // f = 1 at (3,3,3) only: f_x at (2,3,3) = +1/2, at (4,3,3) = −1/2; f_xy at (2,2,3) = 1/4.
        let f = poly_field(|x, y, z| {
            if (x, y, z) == (3.0, 3.0, 3.0) {
                1.0
            } else {
                0.0
            }
        });
        assert_eq!(corner_derivatives(&f, 2, 3, 3)[1], 0.5);
        assert_eq!(corner_derivatives(&f, 4, 3, 3)[1], -0.5);
        assert_eq!(corner_derivatives(&f, 2, 2, 3)[4], 0.25);
        assert_eq!(corner_derivatives(&f, 4, 2, 3)[4], -0.25);
        assert_eq!(corner_derivatives(&f, 2, 2, 2)[7], 0.125);
        assert_eq!(corner_derivatives(&f, 4, 4, 4)[7], -0.125);
        assert_eq!(
            corner_derivatives(&f, 3, 3, 3),
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn border_is_one_sided() {
        let f = poly_field(|x, _, _| x * 2.0);
        // At x = 0 the clamped stencil gives (f(1) − f(0))/2 = 1.
        assert_eq!(corner_derivatives(&f, 0, 2, 2)[1], 1.0);
        assert_eq!(corner_derivatives(&f, 3, 2, 2)[1], 2.0);
    }

    #[test]
    fn a_cells_coefficients_are_its_corners_derivatives() {
        let f = poly_field(|x, y, z| (x * 1.3 - y).sin() + (z * 0.7).cos() * x);
        for c in [[0, 0, 0], [2, 1, 3], [4, 4, 4], [0, 4, 2]] {
            let got = cell_coefficients(&f, c[0], c[1], c[2]);
            for (n, rec) in got.iter().enumerate() {
                let corner = [c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + (n >> 2)];
                assert_eq!(
                    *rec,
                    corner_derivatives(&f, corner[0], corner[1], corner[2])
                );
            }
        }
    }
}
