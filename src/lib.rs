//! tricast: smooth C1 surfaces from binary voxel volumes by tricubic ray casting
//! (Kadosh, Cohen-Or & Yagel, IEEE TVCG 2003).
//!
//! Data flows one way: [`volume`] (files → masks) → [`field`] (g, h, f, derivatives; it uses
//! [`interp`], the Hermite tricubic and trilinear interpolants of one cell as pure functions of
//! its coefficients, shared by both renderers) → [`render`] (camera and
//! settings shared by the backends) → [`cpu`] (the f64 reference renderer) | [`gpu`] →
//! [`scene`] (a volume made ready to draw, for the commands and the Python package); [`mesh`]
//! (triangle meshes of the zero set, beside the renderers) → [`analysis`]
//! (accuracy on analytic shapes) → the `tricast` binary (`src/cli`).

pub mod analysis;
pub mod cpu;
pub mod field;
pub mod gpu;
pub mod interp;
pub mod mesh;
pub mod progress;
pub mod render;
pub mod scene;
pub mod view;
pub mod volume;
