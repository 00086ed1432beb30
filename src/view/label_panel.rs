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

    /// A headless egui window of the list: each call one frame with `events`.
    struct ListWindow {
        ctx: egui::Context,
        labels: FieldLabels,
        opacity: LabelOpacity,
        last: Option<egui::FullOutput>,
    }

    impl ListWindow {
        fn new() -> ListWindow {
            let map = LabelMap {
                dims: [3, 1, 1],
                index: vec![1, 2, 0],
                values: vec![0, 4, 9],
                counts: vec![1, 1, 1],
            };
            ListWindow {
                ctx: egui::Context::default(),
                labels: FieldLabels::new(map, vec![[0.5; 3]; 3]).unwrap(),
                opacity: LabelOpacity::default(),
                last: None,
            }
        }

        fn frame(&mut self, events: Vec<egui::Event>) -> LabelEdits {
            let raw = egui::RawInput {
                screen_rect: Some(egui::Rect::from_min_size(
                    egui::Pos2::ZERO,
                    egui::vec2(640.0, 480.0),
                )),
                events,
                ..Default::default()
            };
            let mut edits = LabelEdits::default();
            let (opacity, labels) = (&mut self.opacity, &self.labels);
            let out = self.ctx.run_ui(raw, |ui| {
                edits = label_list(ui, opacity, labels, None);
            });
            self.last = Some(out);
            edits
        }

        /// Where the last frame drew `text`, top to bottom.
        fn texts(&self, text: &str) -> Vec<egui::Rect> {
            fn walk(s: &egui::Shape, text: &str, out: &mut Vec<egui::Rect>) {
                match s {
                    egui::Shape::Vec(v) => v.iter().for_each(|s| walk(s, text, out)),
                    egui::Shape::Text(t) if t.galley.text() == text => {
                        out.push(egui::Rect::from_min_size(t.pos, t.galley.size()))
                    }
                    _ => {}
                }
            }
            let mut out = Vec::new();
            for c in &self.last.as_ref().expect("a frame").shapes {
                walk(&c.shape, text, &mut out);
            }
            out.sort_by(|a, b| a.min.y.total_cmp(&b.min.y));
            out
        }

        /// Click the centre of the `k`-th `text` from the top (pressed in one frame, released
        /// in the next); the edits of the release.
        fn click(&mut self, text: &str, k: usize) -> LabelEdits {
            let at = self.texts(text)[k].center();
            let button = |pressed| egui::Event::PointerButton {
                pos: at,
                button: egui::PointerButton::Primary,
                pressed,
                modifiers: egui::Modifiers::NONE,
            };
            self.frame(vec![egui::Event::PointerMoved(at), button(true)]);
            self.frame(vec![button(false)])
        }
    }

    #[test]
    fn the_list_s_clicks_edit_the_opacity() {
        let mut w = ListWindow::new();
        w.frame(Vec::new());
        // One row per label: its checkbox (named by its value) and its "only" button.
        assert_eq!(w.texts("only").len(), 2);
        assert_eq!((w.texts("4").len(), w.texts("9").len()), (1, 1));

        // "only" on the second row: label 9 alone.
        let edits = w.click("only", 1);
        assert!(edits.opacity && edits.colour.is_none(), "{edits:?}");
        assert_eq!((w.opacity.of(4), w.opacity.of(9)), (0.0, 1.0));

        // The first row's checkbox shows label 4 again, opaque.
        let edits = w.click("4", 0);
        assert!(edits.opacity, "{edits:?}");
        assert_eq!((w.opacity.of(4), w.opacity.of(9)), (1.0, 1.0));
        // ... and hides it.
        w.click("4", 0);
        assert_eq!(w.opacity.of(4), 0.0);

        w.click("all at 30 %", 0);
        assert_eq!((w.opacity.of(4), w.opacity.of(9)), (0.3, 0.3));
        let edits = w.click("all opaque", 0);
        assert!(edits.opacity);
        assert_eq!(w.opacity, LabelOpacity::default());

        // A frame without input edits nothing.
        assert_eq!(w.frame(Vec::new()), LabelEdits::default());
    }
}
