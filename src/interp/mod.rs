//! Interpolants over one cell of the field (SPEC §3), in local coordinates `(u, v, w) ∈ [0,1]³`.
//! These are the CPU twins of the shader functions of the same names. Pure functions of a cell's
//! coefficients: `field` computes the coefficients, both renderers evaluate them here.

pub mod ray_poly;
mod tricubic;
mod trilinear;

pub use tricubic::{
    hermite_weights, hermite_weights_derivative, tricubic_gradient, tricubic_value, HermiteTensor,
};
pub use trilinear::{trilinear_gradient, trilinear_value};

/// Derivative orders in storage order: (dx, dy, dz) for f, f_x, f_y, f_z, f_xy, f_xz, f_yz, f_xyz.
pub const ORDERS: [[usize; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [1, 1, 0],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// Per corner of the cell, its 8 values in derivative order ([`ORDERS`]); corner `c` is at offset
/// (c & 1, (c >> 1) & 1, c >> 2).
pub type CellCoefficients = [[f64; 8]; 8];
