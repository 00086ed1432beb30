//! Live edits of an editable scene: the mask (and the label map) replaced inside a box, the
//! field brought up to date only as far as the change reaches (`field::edit`), the renderer
//! handed what changed (the GPU rebuilds only the bricks that read it).

use super::{Scene, SceneError};
use crate::field::edit::VoxelBox;
use crate::field::{FieldLabels, PAD};
use crate::progress::{Cancelled, Progress};
use crate::volume::{default_colour, Mask, MAX_SELECTED_LABELS};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// What an editable scene keeps beside its field: the mask on the field's grid (padded by
/// [`PAD`]), and with labels the label map and colours.
pub(super) struct Editable {
    pub(super) padded: Mask,
    pub(super) labels: Option<EditLabels>,
}

/// An editable scene's labels.
pub(super) struct EditLabels {
    pub(super) labels: FieldLabels,
    /// Whether a value the scene has not seen becomes a label of its own (the scene shows all
    /// labels) or outside (it shows a chosen list).
    pub(super) takes_new: bool,
}

/// What [`Scene::update_region`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateReport {
    /// The field voxels (padded grid) whose values were recomputed.
    pub recomputed: VoxelBox,
    /// Seconds spent on the field, and on handing it to the renderer.
    pub field_seconds: f64,
    pub renderer_seconds: f64,
}

impl Scene {
    /// Replace the mask inside the box at voxel `origin` (of the volume's grid) of `size`
    /// voxels by `inside` (x fastest), and bring the field and the renderer up to date: the
    /// gray and binary fields are recomputed only as far as the change reaches, the smooth
    /// field solved again within [`crate::field::smooth::EDIT_APRON`] voxels of it
    /// (`field::edit`). The scene must have been made editable
    /// ([`super::SceneOptions::editable`]) and without labels ([`Scene::update_labels`]).
    pub fn update_region(
        &mut self,
        origin: [usize; 3],
        size: [usize; 3],
        inside: &[bool],
        progress: &dyn Progress,
    ) -> Result<UpdateReport, SceneError> {
        let ed = self.edit_box(origin, size, inside.len())?;
        if ed.labels.is_some() {
            return Err(SceneError::Input(
                "the scene has labels: edit it with label values (update_labels)".into(),
            ));
        }
        self.apply_edit(origin, size, inside.to_vec(), None, progress)
    }

    /// [`Scene::update_region`] for a scene with labels: the label values inside the box
    /// (x fastest; 0 is outside). A value the scene has not seen becomes a label of its own
    /// in the default palette when the scene shows all labels, and is outside when it shows a
    /// chosen list.
    pub fn update_labels(
        &mut self,
        origin: [usize; 3],
        size: [usize; 3],
        values: &[i64],
        progress: &dyn Progress,
    ) -> Result<UpdateReport, SceneError> {
        let ed = self.edit_box(origin, size, values.len())?;
        let Some(el) = ed.labels.as_ref() else {
            return Err(SceneError::Input(
                "the scene has no labels: edit it with inside/outside values (update_region)"
                    .into(),
            ));
        };
        let mut labels = el.labels.clone();
        let map = &mut labels.map;
        let mut index_of: HashMap<i64, u16> = map
            .values
            .iter()
            .enumerate()
            .skip(1)
            .map(|(i, &v)| (v, i as u16))
            .collect();
        let mut indices = Vec::with_capacity(values.len());
        for &v in values {
            let i = match index_of.get(&v) {
                Some(&i) => i,
                None if v != 0 && el.takes_new => {
                    if map.values.len() > MAX_SELECTED_LABELS {
                        return Err(SceneError::Input(format!(
                            "label {v}: at most {MAX_SELECTED_LABELS} labels fit the 16-bit palette index"
                        )));
                    }
                    let i = map.values.len() as u16;
                    map.values.push(v);
                    map.counts.push(0);
                    labels.colours.push(default_colour(v));
                    index_of.insert(v, i);
                    i
                }
                None => 0,
            };
            indices.push(i);
        }
        let [nx, ny, _] = map.dims;
        for k in 0..size[2] {
            for j in 0..size[1] {
                for i in 0..size[0] {
                    let at = origin[0] + i + nx * (origin[1] + j + ny * (origin[2] + k));
                    let new = indices[i + size[0] * (j + size[1] * k)];
                    map.counts[map.index[at] as usize] -= 1;
                    map.counts[new as usize] += 1;
                    map.index[at] = new;
                }
            }
        }
        let inside = indices.iter().map(|&i| i != 0).collect();
        self.apply_edit(origin, size, inside, Some(labels), progress)
    }

    /// The editable state, after checking the box and the number of values.
    fn edit_box(
        &self,
        origin: [usize; 3],
        size: [usize; 3],
        n_values: usize,
    ) -> Result<&Editable, SceneError> {
        let Some(ed) = self.editable.as_ref() else {
            return Err(SceneError::Input("the scene was not made editable".into()));
        };
        let dims = ed.padded.dims.map(|n| n - 2 * PAD);
        if (0..3).any(|a| origin[a].checked_add(size[a]).is_none_or(|e| e > dims[a])) {
            return Err(SceneError::Input(format!(
                "the edit box {}×{}×{} at ({}, {}, {}) is not inside the volume's {}×{}×{} voxels",
                size[0],
                size[1],
                size[2],
                origin[0],
                origin[1],
                origin[2],
                dims[0],
                dims[1],
                dims[2]
            )));
        }
        if n_values != size[0] * size[1] * size[2] {
            return Err(SceneError::Input(format!(
                "{n_values} values for an edit box of {}×{}×{} voxels",
                size[0], size[1], size[2]
            )));
        }
        Ok(ed)
    }

    /// The mask replaced by `inside` in the box (checked), the field and the renderer brought
    /// up to date; with labels, `labels` (the map edited already) replaces the scene's.
    fn apply_edit(
        &mut self,
        origin: [usize; 3],
        size: [usize; 3],
        mut box_values: Vec<bool>,
        labels: Option<FieldLabels>,
        progress: &dyn Progress,
    ) -> Result<UpdateReport, SceneError> {
        let (Some(ed), Some(field)) = (self.editable.as_mut(), self.field.as_mut()) else {
            return Err(SceneError::Input("the scene was not made editable".into()));
        };
        // A copy only when the CPU renderer shares the field; it takes a copy of the edit anyway.
        let field = Arc::make_mut(field);
        let t = Instant::now();
        let [nx, ny, _] = ed.padded.dims;
        // Swap the box's rows with `box_values`: afterwards it holds the old mask there.
        let swap_box = |mask: &mut Mask, values: &mut [bool]| {
            for k in 0..size[2] {
                for j in 0..size[1] {
                    let row = &mut values[size[0] * (j + size[1] * k)..][..size[0]];
                    let at =
                        origin[0] + PAD + nx * (origin[1] + PAD + j + ny * (origin[2] + PAD + k));
                    mask.inside[at..at + size[0]].swap_with_slice(row);
                }
            }
        };
        swap_box(&mut ed.padded, &mut box_values);
        let changed = VoxelBox {
            lo: origin.map(|x| x + PAD),
            hi: [0, 1, 2].map(|a| origin[a] + size[a] + PAD),
        };
        let recomputed = match field.update_region(&ed.padded, changed, progress) {
            Ok(r) => r,
            Err(Cancelled) => {
                // The field was left as it was: so are the mask and the labels.
                swap_box(&mut ed.padded, &mut box_values);
                return Err(SceneError::Cancelled);
            }
        };
        if let (Some(new), Some(el)) = (labels, ed.labels.as_mut()) {
            el.labels = new;
        }
        let Some(bounds) = field.inside_bounds_world() else {
            return Err(SceneError::Input(
                "the edit leaves no surface: the scene keeps the edited mask but still draws the one before".into(),
            ));
        };
        let field_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let labels = ed.labels.as_ref().map(|l| &l.labels);
        self.renderer
            .update_field(field, &recomputed, labels)
            .map_err(|e| SceneError::Device(format!("{e:#}")))?;
        if let Some(l) = labels {
            self.palette = l
                .map
                .values
                .iter()
                .copied()
                .zip(l.colours.iter().copied())
                .collect();
        }
        self.bounds = bounds;
        Ok(UpdateReport {
            recomputed,
            field_seconds,
            renderer_seconds: t.elapsed().as_secs_f64(),
        })
    }
}
