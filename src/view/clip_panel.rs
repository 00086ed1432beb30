//! The viewer's clipping planes: what the panel edits (a plane per row: on/off, a normal along
//! an axis or the view, its position along the normal on a slider spanning the mask, flipped or
//! not) and the renderer's planes they give. Units: world, as `render::ClipPlane`.

use crate::render::{ClipPlane, MAX_CLIP_PLANES};
use egui::{Slider, SliderClamping, Ui};
use glam::DVec3;

/// One plane as the panel holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewPlane {
    /// Unit world normal before flipping: the plane removes what lies beyond it along `normal`.
    pub normal: DVec3,
    /// Position along `normal` (world units): the plane is `normal·p = offset`.
    pub offset: f64,
    /// Keep the other side instead.
    pub flipped: bool,
    pub enabled: bool,
}

impl ViewPlane {
    /// A plane through `centre` removing what lies towards the eye along `-forward` (the cut
    /// face then faces the viewer).
    pub fn facing_the_eye(forward: DVec3, centre: DVec3) -> ViewPlane {
        let normal = (-forward).normalize_or(DVec3::Z);
        ViewPlane {
            normal,
            offset: normal.dot(centre),
            flipped: false,
            enabled: true,
        }
    }

    /// The renderer's plane (`None` when switched off).
    pub fn plane(&self) -> Option<ClipPlane> {
        let s = if self.flipped { -1.0 } else { 1.0 };
        self.enabled
            .then(|| ClipPlane::new(self.normal * s, self.offset * s))
            .flatten()
    }

    /// The slider's range: the offsets at which the plane touches the box `(lo, hi)`.
    fn range(&self, (lo, hi): (DVec3, DVec3)) -> (f64, f64) {
        let corners = (0..8).map(|c| {
            DVec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            )
            .dot(self.normal)
        });
        corners.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        })
    }
}

/// The planes given to the renderer.
pub fn planes(view: &[ViewPlane]) -> Vec<ClipPlane> {
    view.iter().filter_map(ViewPlane::plane).collect()
}

/// The "Clipping" section of the panel; `bounds` are the mask's world bounds, `forward` the
/// camera's viewing direction. Returns whether the image changes.
pub fn clip_section(
    ui: &mut Ui,
    planes: &mut Vec<ViewPlane>,
    bounds: Option<(DVec3, DVec3)>,
    forward: DVec3,
) -> bool {
    let mut changed = false;
    ui.label("Clipping");
    let Some(bounds) = bounds else {
        ui.label("(no volume)");
        return false;
    };
    let centre = (bounds.0 + bounds.1) * 0.5;
    let mut remove = None;
    for (i, p) in planes.iter_mut().enumerate() {
        ui.horizontal(|ui| {
            changed |= ui
                .checkbox(&mut p.enabled, format!("plane {}", i + 1))
                .changed();
            for (name, axis) in [("x", DVec3::X), ("y", DVec3::Y), ("z", DVec3::Z)] {
                if ui.button(name).clicked() {
                    // Along the axis, through the mask's centre.
                    p.normal = axis;
                    p.offset = axis.dot(centre);
                    changed = true;
                }
            }
            if ui.button("align to view").clicked() {
                *p = ViewPlane {
                    flipped: false,
                    enabled: p.enabled,
                    ..ViewPlane::facing_the_eye(forward, centre)
                };
                changed = true;
            }
            changed |= ui.checkbox(&mut p.flipped, "flip").changed();
            if ui.button("remove").clicked() {
                remove = Some(i);
            }
        });
        // The slider spans the mask; a position beyond it (from the command line) is kept.
        let (lo, hi) = p.range(bounds);
        changed |= ui
            .add(
                Slider::new(&mut p.offset, lo..=hi)
                    .clamping(SliderClamping::Never)
                    .text("position"),
            )
            .changed();
    }
    if let Some(i) = remove {
        planes.remove(i);
        changed = true;
    }
    if planes.len() < MAX_CLIP_PLANES && ui.button("add a plane").clicked() {
        planes.push(ViewPlane::facing_the_eye(forward, centre));
        changed = true;
    }
    changed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_planes_give_the_renderers_planes() {
        let p = ViewPlane::facing_the_eye(DVec3::new(0.0, 0.0, -2.0), DVec3::new(1.0, 2.0, 3.0));
        // Looking down -z: the plane removes what lies above the centre, towards the eye.
        assert_eq!(p.plane(), ClipPlane::new(DVec3::Z, 3.0));
        let flipped = ViewPlane { flipped: true, ..p };
        let f = flipped.plane().unwrap();
        assert_eq!((f.normal, f.offset), (-DVec3::Z, -3.0));
        let off = ViewPlane {
            enabled: false,
            ..p
        };
        assert_eq!(planes(&[p, off, flipped]).len(), 2);
        assert_eq!(
            p.range((DVec3::ZERO, DVec3::new(4.0, 5.0, 6.0))),
            (0.0, 6.0)
        );
    }
}
