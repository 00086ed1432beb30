//! Interpolants over one cell of the field (SPEC §3), in local coordinates `(u, v, w) ∈ [0,1]³`.
//! These are the CPU twins of the shader functions of the same names.

pub mod ray_poly;
mod tricubic;
mod trilinear;

pub use tricubic::{
    hermite_weights, hermite_weights_derivative, tricubic_gradient, tricubic_value,
};
pub use trilinear::{trilinear_gradient, trilinear_value};
