//! Per-label opacity: which selected labels are opaque (one union field, as without opacity),
//! translucent (a field each, composited front to back: by the GPU's own passes, or by
//! `cpu::composite`) or hidden, and the renderer of a scene whose labels are all translucent (no
//! opaque surface), and the scene of a selection with translucent labels.

use super::{palette_of, Backend, Scene, SceneError, SceneOptions, Selected};
use crate::cpu::composite::Translucency;
use crate::field::label_layers::{check_layers, label_layers, TranslucentLabel};
use crate::field::{Field, FieldLabels};
use crate::progress::Progress;
use crate::render::{Frame, RenderSettings, Renderer};
use crate::volume::LabelMap;
use std::str::FromStr;

/// Opacity per label: `all` for the labels not listed (1 when `None`), in [0, 1]; 0 hides a
/// label, 1 draws it opaque.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelOpacity {
    pub all: Option<f64>,
    /// (label value, opacity); a later entry for the same label wins.
    pub labels: Vec<(i64, f64)>,
}

impl LabelOpacity {
    /// The opacity of label `value`.
    pub fn of(&self, value: i64) -> f64 {
        self.labels
            .iter()
            .rev()
            .find(|(l, _)| *l == value)
            .map_or(self.all.unwrap_or(1.0), |&(_, a)| a)
    }

    /// Whether every label is opaque (nothing to composite).
    pub fn all_opaque(&self) -> bool {
        self.all.is_none_or(|a| a == 1.0) && self.labels.iter().all(|&(_, a)| a == 1.0)
    }

    /// Set label `value`'s opacity (replacing what was said for it before).
    pub fn set(&mut self, value: i64, opacity: f64) {
        self.labels.retain(|&(l, _)| l != value);
        self.labels.push((value, opacity));
    }

    /// Whether `self` and `other` split `values` alike: each label hidden, translucent or
    /// opaque in both (then only the compositing changes between them, not the fields).
    pub fn splits_alike(&self, other: &LabelOpacity, values: &[i64]) -> bool {
        let class = |a: f64| (a > 0.0) as u8 + (a >= 1.0) as u8;
        values
            .iter()
            .all(|&v| class(self.of(v)) == class(other.of(v)))
    }

    /// Add one `--opacity` argument: `A` for every label, or `L=A` and `FIRST-LAST=A` entries
    /// separated by commas (`3=0.3,35-41=1`).
    pub fn add(&mut self, text: &str) -> Result<(), String> {
        let parsed: LabelOpacity = text.parse()?;
        if parsed.all.is_some() {
            self.all = parsed.all;
        }
        self.labels.extend(parsed.labels);
        Ok(())
    }
}

/// The most labels one `FIRST-LAST` range of `--opacity` names.
const MAX_RANGE: i64 = 65536;

/// `L` or `FIRST-LAST` (FIRST ≤ LAST; a negative label on its own only).
fn parse_labels(text: &str) -> Option<(i64, i64)> {
    let text = text.trim();
    if let Ok(l) = text.parse::<i64>() {
        return Some((l, l));
    }
    let (a, b) = text.split_once('-')?;
    let (a, b) = (a.trim().parse::<i64>().ok()?, b.trim().parse::<i64>().ok()?);
    (a <= b).then_some((a, b))
}

fn parse_opacity(text: &str, whole: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(a) if (0.0..=1.0).contains(&a) => Ok(a),
        _ => Err(format!(
            "--opacity {whole}: an opacity is a number from 0 (hidden) to 1 (opaque), not {:?}",
            text.trim()
        )),
    }
}

impl FromStr for LabelOpacity {
    type Err = String;
    /// `0.5` (every label) or `3=0.3,17=0.5`.
    fn from_str(s: &str) -> Result<LabelOpacity, String> {
        let mut out = LabelOpacity::default();
        for part in s.split(',') {
            match part.split_once('=') {
                None => out.all = Some(parse_opacity(part, s)?),
                Some((label, a)) => {
                    let (first, last) = parse_labels(label).ok_or_else(|| {
                        format!(
                            "--opacity {s}: {:?} is not an integer label or range (write LABEL=OPACITY or FIRST-LAST=OPACITY, e.g. 3=0.3 or 35-41=1)",
                            label.trim()
                        )
                    })?;
                    if last - first >= MAX_RANGE {
                        return Err(format!(
                            "--opacity {s}: the range {first}-{last} holds more than {MAX_RANGE} labels"
                        ));
                    }
                    let a = parse_opacity(a, s)?;
                    out.labels.extend((first..=last).map(|l| (l, a)));
                }
            }
        }
        Ok(out)
    }
}

/// The labels drawn on their own, with the label map they are cut from.
#[derive(Debug, Clone)]
pub struct Translucent {
    /// Every visible selected label (the opaque ones too: a layer's mask is cut from it, and
    /// it tells where two labels meet).
    pub map: LabelMap,
    /// The map's index → world.
    pub affine: glam::DMat4,
    pub labels: Vec<TranslucentLabel>,
}

/// A selection's labels split by opacity.
pub struct OpacitySplit {
    /// The opaque labels' map (the others set to 0).
    pub opaque: LabelMap,
    pub translucent: Vec<TranslucentLabel>,
    /// Palette indices of the labels with opacity 0.
    pub hidden: Vec<u16>,
}

/// Split `map`'s labels by `opacity` (`colours` per palette index). Errors for an opacity
/// given to a label outside the selection, and when every label is hidden.
pub fn split_by_opacity(
    map: &LabelMap,
    colours: &[[f64; 3]],
    opacity: &LabelOpacity,
) -> Result<OpacitySplit, String> {
    for &(l, _) in &opacity.labels {
        if !map.values[1..].contains(&l) {
            return Err(format!(
                "--opacity {l}=…: label {l} is not among the selected labels"
            ));
        }
    }
    let mut off = Vec::new();
    let mut hidden = Vec::new();
    let mut translucent = Vec::new();
    let mut visible = 0;
    for (i, &value) in map.values.iter().enumerate().skip(1) {
        let a = opacity.of(value);
        if a < 1.0 {
            off.push(i as u16);
        }
        if a > 0.0 {
            visible += 1;
        } else {
            hidden.push(i as u16);
        }
        if a > 0.0 && a < 1.0 {
            translucent.push(TranslucentLabel {
                index: i as u16,
                value,
                colour: colours[i],
                opacity: a,
            });
        }
    }
    if visible == 0 {
        return Err("every selected label has opacity 0: nothing to draw".to_string());
    }
    Ok(OpacitySplit {
        opaque: map.without(&off),
        translucent,
        hidden,
    })
}

/// A label map's selection by `opacity` (`colours` per palette index, `affine` its index →
/// world): the opaque labels' mask and labels, and the translucent labels cut from the map of
/// every visible one. Errors as [`split_by_opacity`].
pub fn select_by_opacity(
    map: LabelMap,
    affine: glam::DMat4,
    colours: Vec<[f64; 3]>,
    opacity: &LabelOpacity,
) -> Result<Selected, String> {
    let (map, translucent) = if opacity.all_opaque() {
        (map, None)
    } else {
        let split = split_by_opacity(&map, &colours, opacity)?;
        let translucent = (!split.translucent.is_empty()).then(|| Translucent {
            map: if split.hidden.is_empty() {
                map
            } else {
                map.without(&split.hidden)
            },
            affine,
            labels: split.translucent,
        });
        (split.opaque, translucent)
    };
    let mask = map.mask(affine);
    let labels = FieldLabels::new(map, colours)?;
    Ok(Selected {
        mask,
        labels: Some(labels),
        translucent,
    })
}

impl Scene {
    /// Preprocess a selection: the opaque labels' mask into one field for the renderer, each
    /// translucent label into a field of its own (composited over the renderer's frames).
    pub fn from_selected(
        selected: Selected,
        opts: &SceneOptions,
        progress: &dyn Progress,
    ) -> Result<Scene, SceneError> {
        let Selected {
            mask,
            labels,
            translucent,
        } = selected;
        let Some(translucent) = translucent else {
            return Scene::from_mask(mask, labels, opts, progress);
        };
        if opts.editable {
            return Err(SceneError::Input(
                "live edits of a scene with translucent labels are not supported: give every label opacity 1 or 0".to_string(),
            ));
        }
        check_layers(&translucent.map, &translucent.labels, opts.kind)
            .map_err(SceneError::Memory)?;
        let opts = &SceneOptions {
            layers_beside_field: true,
            ..opts.clone()
        };
        let translucency = Translucency::new(label_layers(
            translucent.map,
            translucent.affine,
            &translucent.labels,
            opts.kind,
            progress,
        )?);
        let layer_bounds = translucency.bounds_world();
        let scene = if mask.inside.iter().any(|&v| v) {
            Scene::from_mask(mask, labels, opts, progress)?
        } else {
            let Some(bounds) = layer_bounds else {
                return Err(SceneError::Input(format!(
                    "the translucent labels have no surface left after preprocessing the {} field",
                    opts.kind.name()
                )));
            };
            let (renderer, device): (Box<dyn Renderer + Send>, _) = match opts.backend {
                Backend::Cpu => (Box::new(NoOpaqueSurface { labelled: true }), None),
                Backend::Gpu => {
                    // The GPU draws the layers itself, over frames of a field with no surface.
                    let (r, summary) = no_surface_on_gpu(labels.as_ref(), opts)?;
                    (Box::new(r), Some(summary))
                }
            };
            Scene {
                renderer,
                field: None,
                bounds,
                kind: opts.kind,
                labelled: true,
                palette: palette_of(labels.as_ref()),
                device,
                editable: None,
                share: None,
                translucency: None,
            }
        };
        scene.with_translucency(translucency)
    }

    /// Draw `translucency`'s labels over this scene's frames (the bounds grow to hold them):
    /// by the renderer where it can (the GPU), else composited on the CPU. Errors when the
    /// renderer cannot take them (too large for the device).
    pub fn with_translucency(mut self, translucency: Translucency) -> Result<Scene, SceneError> {
        if let Some((lo, hi)) = translucency.bounds_world() {
            self.bounds = (self.bounds.0.min(lo), self.bounds.1.max(hi));
        }
        let layers: Vec<_> = translucency.layers.iter().map(|l| &l.layer).collect();
        let drawn = self
            .renderer
            .draw_translucent(&layers, &translucency.map, translucency.to_map())
            .map_err(|e| SceneError::Device(format!("{e:#}")))?;
        if let (Some(d), Some(bytes)) = (self.device.as_mut(), drawn) {
            d.layer_bytes = bytes;
        }
        self.translucency = Some(SceneLayers {
            translucency,
            by_renderer: drawn.is_some(),
        });
        Ok(self)
    }
}

/// A field with no surface and, with `labels`, labels of the same palette: what the GPU draws
/// frames of background from, for translucent labels to be drawn over when no label is opaque.
pub fn no_surface(labels: Option<&FieldLabels>) -> Result<(Field, Option<FieldLabels>), String> {
    let nothing = crate::volume::Mask::from_fn([2; 3], glam::DMat4::IDENTITY, |_, _, _| false);
    let field = Field::from_mask(&nothing, crate::field::FieldKind::Binary);
    let labels = match labels {
        Some(l) => {
            let map = LabelMap {
                dims: [2; 3],
                index: vec![0; 8],
                values: l.map.values.clone(),
                counts: vec![0; l.map.values.len()],
            };
            Some(FieldLabels::new(map, l.colours.clone())?)
        }
        None => None,
    };
    Ok((field, labels))
}

/// A GPU renderer of no surface ([`no_surface`]).
fn no_surface_on_gpu(
    labels: Option<&FieldLabels>,
    opts: &SceneOptions,
) -> Result<(crate::gpu::GpuRenderer, super::DeviceSummary), SceneError> {
    let (field, labels) = no_surface(labels).map_err(SceneError::Input)?;
    super::gpu_renderer(&field, labels.as_ref(), opts, None)
}

/// A scene's translucent labels, and whether its renderer draws them (else the scene
/// composites them on the CPU).
pub(super) struct SceneLayers {
    pub(super) translucency: Translucency,
    pub(super) by_renderer: bool,
}

/// The renderer of a scene without opaque labels: frames of background, no hits, which the
/// translucent layers are composited over.
pub struct NoOpaqueSurface {
    pub labelled: bool,
}

impl Renderer for NoOpaqueSurface {
    fn name(&self) -> String {
        "cpu reference (translucent labels only)".to_string()
    }
    fn render(&mut self, s: &RenderSettings) -> anyhow::Result<Frame> {
        Ok(Frame::background(s, self.labelled))
    }
    fn set_label_colours(&mut self, _colours: &[[f64; 3]]) -> anyhow::Result<()> {
        Ok(())
    }
    fn replace_field(&mut self, _field: &Field) -> anyhow::Result<()> {
        anyhow::bail!("a scene of translucent labels only has no opaque field to replace")
    }
    fn update_field(
        &mut self,
        _field: &Field,
        _changed: &crate::field::edit::VoxelBox,
        _labels: Option<&crate::field::FieldLabels>,
    ) -> anyhow::Result<()> {
        anyhow::bail!("live edits of a scene with translucent labels are not supported")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opacity_arguments() {
        let mut o = LabelOpacity::default();
        assert!(o.all_opaque());
        o.add("3=0.3,17=0.5").unwrap();
        o.add("0.8").unwrap();
        o.add("3=1").unwrap();
        o.add("35-37=0.2").unwrap();
        assert_eq!(
            (o.of(34), o.of(35), o.of(37), o.of(38)),
            (0.8, 0.2, 0.2, 0.8)
        );
        assert_eq!(o.of(3), 1.0);
        assert_eq!(o.of(17), 0.5);
        assert_eq!(o.of(4), 0.8);
        assert!(!o.all_opaque());
        let mut p = o.clone();
        p.set(17, 0.9);
        p.set(17, 0.6);
        assert_eq!(p.labels.iter().filter(|(l, _)| *l == 17).count(), 1);
        assert_eq!(p.of(17), 0.6);
        assert!(p.splits_alike(&o, &[3, 4, 17, 35]));
        p.set(17, 1.0);
        assert!(!p.splits_alike(&o, &[3, 17]) && p.splits_alike(&o, &[3, 4]));
        p.set(4, 0.0);
        assert!(!p.splits_alike(&o, &[4]));
        for bad in [
            "1.5",
            "-0.1",
            "x=0.3",
            "3=",
            "nan",
            "3=0.3,,",
            "9-2=0.5",
            "0-99999999=1",
        ] {
            let e = LabelOpacity::default().add(bad).unwrap_err();
            assert!(e.starts_with("--opacity"), "{bad}: {e}");
        }
    }

    #[test]
    fn labels_split_by_opacity() {
        let map = LabelMap {
            dims: [4, 1, 1],
            index: vec![1, 2, 3, 0],
            values: vec![0, 3, 17, 40],
            counts: vec![1, 1, 1, 1],
        };
        let colours = [[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let o: LabelOpacity = "17=0.3,40=0".parse().unwrap();
        let split = split_by_opacity(&map, &colours, &o).unwrap();
        assert_eq!(split.opaque.index, vec![1, 0, 0, 0]);
        assert_eq!(split.opaque.counts, vec![3, 1, 0, 0]);
        assert_eq!(split.translucent.len(), 1);
        assert_eq!(split.hidden, vec![3]);
        let t = split.translucent[0];
        assert_eq!(
            (t.index, t.value, t.colour, t.opacity),
            (2, 17, [0.0, 1.0, 0.0], 0.3)
        );
        let e = split_by_opacity(&map, &colours, &"5=0.3".parse().unwrap())
            .err()
            .unwrap();
        assert!(e.contains("label 5 is not among"), "{e}");
        let e = split_by_opacity(&map, &colours, &"0".parse().unwrap())
            .err()
            .unwrap();
        assert!(e.contains("nothing to draw"), "{e}");
    }
}
