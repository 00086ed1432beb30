//! The reference renderer: the whole method in `f64` on the CPU, all pixels in parallel. Every
//! GPU image is checked against it; it is checked against analytic shapes (`analysis`).

mod pass1;
mod pass2;
pub mod roots;
pub mod traverse;

pub use pass1::{interp_gradient, interp_value, locate, RayCaster, RayHit};
pub use pass2::{image_space_normal, EDGE_FACTOR};
pub use traverse::CellGrid;

use crate::field::Field;
use crate::render::{Frame, RenderSettings};

/// The CPU reference renderer over one preprocessed field.
pub struct CpuRenderer {
    pub field: Field,
    pub grid: CellGrid,
}

impl CpuRenderer {
    pub fn new(field: Field) -> CpuRenderer {
        let grid = CellGrid::new(&field);
        CpuRenderer { field, grid }
    }

    /// Render one frame.
    pub fn render(&self, settings: &RenderSettings) -> Frame {
        pass2::render_frame(&self.field, &self.grid, settings)
    }
}
