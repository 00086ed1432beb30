//! The reference renderer: the whole method in `f64` on the CPU, all pixels in parallel. Every
//! GPU image is checked against it; it is checked against analytic shapes (`analysis`).

pub mod composite;
mod pass1;
mod pass2;
pub mod roots;
pub mod traverse;

pub use pass1::{interp_gradient, interp_value, Crossing, RayCaster, RayHit, MAX_CROSSINGS};
pub use pass2::image_space_normal;
pub use traverse::CellGrid;

use crate::field::share::BrickShare;
use crate::field::{Field, FieldLabels};
use crate::render::{Frame, RenderSettings, Renderer};
use std::sync::Arc;
use std::time::Instant;

/// The CPU reference renderer over one preprocessed field (shared with the scene that keeps it:
/// `scene::Scene::mesh`).
pub struct CpuRenderer {
    pub field: Arc<Field>,
    pub grid: CellGrid,
    /// When set, every hit is coloured by its label (`field::labels`).
    pub labels: Option<FieldLabels>,
}

impl CpuRenderer {
    pub fn new(field: impl Into<Arc<Field>>) -> CpuRenderer {
        let field = field.into();
        let grid = CellGrid::new(&field);
        CpuRenderer {
            field,
            grid,
            labels: None,
        }
    }

    /// A renderer that colours each hit by its label.
    pub fn with_labels(field: impl Into<Arc<Field>>, labels: Option<FieldLabels>) -> CpuRenderer {
        CpuRenderer {
            labels,
            ..CpuRenderer::new(field)
        }
    }

    /// A renderer that takes only the cells of `share` as candidates ([`crate::field::share`]).
    pub fn with_share(
        field: impl Into<Arc<Field>>,
        labels: Option<FieldLabels>,
        share: &BrickShare,
    ) -> CpuRenderer {
        let field = field.into();
        CpuRenderer {
            grid: CellGrid::new_in(&field, Some(share)),
            field,
            labels,
        }
    }

    /// Render one frame.
    pub fn render(&self, settings: &RenderSettings) -> Frame {
        let t = Instant::now();
        let mut frame =
            pass2::render_frame(&self.field, &self.grid, self.labels.as_ref(), settings);
        frame
            .timings
            .push(("frame", t.elapsed().as_secs_f64() * 1e3));
        frame
    }
}

impl Renderer for CpuRenderer {
    fn replace_field(&mut self, field: &Field) -> anyhow::Result<()> {
        if self.labels.is_some() {
            anyhow::bail!("live edits of a scene with labels are not supported");
        }
        *self = CpuRenderer::new(field.clone());
        Ok(())
    }
    fn update_field(
        &mut self,
        field: &Field,
        _changed: &crate::field::edit::VoxelBox,
        labels: Option<&FieldLabels>,
    ) -> anyhow::Result<()> {
        if labels.is_some() != self.labels.is_some() {
            anyhow::bail!("an edit cannot add or remove the labels of a scene");
        }
        *self = CpuRenderer::with_labels(field.clone(), labels.cloned());
        Ok(())
    }
    fn name(&self) -> String {
        format!(
            "cpu reference (f64, {} threads)",
            rayon::current_num_threads()
        )
    }
    fn render(&mut self, settings: &RenderSettings) -> anyhow::Result<Frame> {
        Ok(CpuRenderer::render(self, settings))
    }
    fn set_label_colours(&mut self, colours: &[[f64; 3]]) -> anyhow::Result<()> {
        crate::render::check_palette(self.labels.as_ref().map(|l| l.colours.len()), colours)?;
        if let Some(l) = &mut self.labels {
            l.colours = colours.to_vec();
        }
        Ok(())
    }
}
