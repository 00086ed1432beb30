//! What a scene draws of a volume: which voxels are inside (a rule, or a selection of labels
//! with their colours and opacities), applied to a volume.

use super::translucent::{select_by_opacity, LabelOpacity, Translucent};
use crate::field::FieldLabels;
use crate::render::Shading;
use crate::volume::{palette_for, ColourTable, LabelSet, Mask, MaskRule, Volume, VolumeError};

/// Which voxels are inside, and the labels that colour the surface.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// Inside for a plain mask; ignored when `labels` is set.
    pub rule: MaskRule,
    /// A label map: the surface of the union of these labels, each hit coloured by its label.
    pub labels: Option<LabelSet>,
    /// Colours for the labels (those it lacks get the default palette).
    pub colours: Option<ColourTable>,
    /// Opacity per label (with `labels`): translucent labels get a field each.
    pub opacity: LabelOpacity,
}

/// A selection applied to a volume.
pub struct Selected {
    /// Inside: the opaque labels (every selected one when none is translucent); it may be
    /// empty when `translucent` holds every visible label.
    pub mask: Mask,
    pub labels: Option<FieldLabels>,
    /// The labels drawn translucent, if any.
    pub translucent: Option<Translucent>,
}

impl Selection {
    /// The mask (and label map) of `vol`. Errors: an empty mask, an absent label, a label map
    /// of non-integer values.
    pub fn apply(&self, vol: &Volume) -> Result<Selected, VolumeError> {
        let Some(set) = &self.labels else {
            if !self.opacity.all_opaque() {
                return Err(VolumeError::new(
                    &vol.source,
                    "--opacity needs --labels (or --label): it is per label",
                ));
            }
            return Ok(Selected {
                mask: vol.mask(self.rule)?,
                labels: None,
                translucent: None,
            });
        };
        let map = vol.label_map(set)?;
        let colours = palette_for(&map, self.colours.as_ref(), Shading::default().colour);
        select_by_opacity(map, vol.affine, colours, &self.opacity)
            .map_err(|e| VolumeError::new(&vol.source, e))
    }
}
