//! The viewer's list of the shown labels: per label whether it is visible, its colour, its
//! opacity and "only" (that label alone). Opacity 1 draws a label in the opaque union field,
//! 0 hides it, anything between gives it a field of its own composited over the opaque ones
//! (`view::layers`); a change between those three preprocesses again, a change of a
//! translucent label's opacity or of any colour shows in the next frame.

use crate::field::FieldLabels;
use crate::scene::LabelOpacity;
use egui::{Slider, Ui};

/// What the list changed in this frame.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct LabelEdits {
    /// Some label's opacity (visibility included) changed.
    pub opacity: bool,
    /// A label's new colour: (palette index, display RGB in [0, 1]).
    pub colour: Option<(usize, [f64; 3])>,
}

/// The shown labels: (palette index, value) of every label with voxels.
fn shown(labels: &FieldLabels) -> impl Iterator<Item = (usize, i64)> + '_ {
    labels
        .map
        .values
        .iter()
        .enumerate()
        .skip(1)
        .filter(|&(i, _)| labels.map.counts.get(i).is_some_and(|&n| n > 0))
        .map(|(i, &v)| (i, v))
}

/// Show only label `value`, opaque (every other one hidden).
pub fn only(opacity: &mut LabelOpacity, value: i64) {
    *opacity = LabelOpacity {
        all: Some(0.0),
        labels: vec![(value, 1.0)],
    };
}

/// The list, editing `opacity`; `styled`: how many labels are translucent now and the
/// seconds their fields took.
pub fn label_list(
    ui: &mut Ui,
    opacity: &mut LabelOpacity,
    labels: &FieldLabels,
    styled: Option<(usize, f64)>,
) -> LabelEdits {
    let mut edits = LabelEdits::default();
    if let Some((translucent, secs)) = styled {
        ui.label(format!(
            "{translucent} translucent label(s), fields made in {secs:.1} s"
        ));
    }
    ui.horizontal(|ui| {
        if ui.button("all opaque").clicked() {
            *opacity = LabelOpacity::default();
            edits.opacity = true;
        }
        if ui.button("all at 30 %").clicked() {
            *opacity = LabelOpacity {
                all: Some(0.3),
                labels: Vec::new(),
            };
            edits.opacity = true;
        }
    });
    egui::ScrollArea::vertical()
        .id_salt("label styles")
        .max_height(260.0)
        .show(ui, |ui| {
            egui::Grid::new("label styles grid")
                .num_columns(4)
                .striped(true)
                .show(ui, |ui| {
                    for (i, value) in shown(labels) {
                        let mut a = opacity.of(value);
                        let mut visible = a > 0.0;
                        if ui.checkbox(&mut visible, format!("{value}")).changed() {
                            opacity.set(value, if visible { 1.0 } else { 0.0 });
                            edits.opacity = true;
                        }
                        if let Some(&rgb) = labels.colours.get(i) {
                            let mut rgb = rgb;
                            if super::panel::colour_edit(ui, &mut rgb) {
                                edits.colour = Some((i, rgb));
                            }
                        }
                        if ui
                            .add(Slider::new(&mut a, 0.0..=1.0).fixed_decimals(2))
                            .changed()
                        {
                            opacity.set(value, a);
                            edits.opacity = true;
                        }
                        if ui.small_button("only").clicked() {
                            only(opacity, value);
                            edits.opacity = true;
                        }
                        ui.end_row();
                    }
                });
        });
    edits
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::LabelMap;

    #[test]
    fn only_one_label_hides_the_others() {
        let map = LabelMap {
            dims: [3, 1, 1],
            index: vec![1, 2, 0],
            values: vec![0, 4, 9],
            counts: vec![1, 1, 1],
        };
        let labels = FieldLabels::new(map, vec![[0.0; 3]; 3]).unwrap();
        let mut o: LabelOpacity = "4=0.3".parse().unwrap();
        only(&mut o, 9);
        assert_eq!((o.of(4), o.of(9), o.of(12)), (0.0, 1.0, 0.0));
        assert_eq!(shown(&labels).collect::<Vec<_>>(), vec![(1, 4), (2, 9)]);
    }
}
