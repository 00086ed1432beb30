//! Python arguments to the library's options: field, labels, colours, enum choices.

use crate::errors::*;
use clap::ValueEnum;
use glam::DVec3;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use tricast::field::{smooth, FieldKind, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::render::{ClipPlane, MAX_CLIP_PLANES};
use tricast::scene::{LabelOpacity, Selection};
use tricast::volume::{self, ColourTable, LabelSet, MaskRule};

pub(crate) fn parse_kind(
    field: &str,
    h_weight: Option<f64>,
    h_offset: Option<f64>,
) -> PyResult<FieldKind> {
    let finite = |v: Option<f64>, d: f64, what: &str| -> PyResult<f64> {
        let v = v.unwrap_or(d);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(value_error(format!("{what} must be a finite number")))
        }
    };
    let gray_only = h_weight.is_some() || h_offset.is_some();
    let kind = match field {
        "gray" => FieldKind::Gray {
            h_weight: finite(h_weight, DEFAULT_H_WEIGHT, "h_weight")?,
            h_offset: finite(h_offset, DEFAULT_H_OFFSET, "h_offset")?,
        },
        "binary" => FieldKind::Binary,
        "smooth" => FieldKind::Smooth {
            margin: smooth::DEFAULT_MARGIN,
        },
        other => {
            return Err(value_error(format!(
                "field must be \"smooth\", \"gray\" or \"binary\", not {other:?}"
            )))
        }
    };
    if gray_only && !matches!(kind, FieldKind::Gray { .. }) {
        return Err(value_error(
            "h_weight and h_offset belong to the gray field",
        ));
    }
    Ok(kind)
}

pub(crate) fn parse_labels(labels: Option<&Bound<'_, PyAny>>) -> PyResult<Option<LabelSet>> {
    let Some(l) = labels else { return Ok(None) };
    if let Ok(s) = l.extract::<String>() {
        return s.parse().map(Some).map_err(value_error);
    }
    let list: Vec<i64> = l
        .extract()
        .map_err(|_| value_error("labels must be \"all\" or a sequence of integer labels"))?;
    if list.is_empty() {
        return Err(value_error("labels is empty"));
    }
    let text: Vec<String> = list.iter().map(i64::to_string).collect();
    text.join(",").parse().map(Some).map_err(value_error)
}

pub(crate) fn parse_colours(colours: Option<&Bound<'_, PyAny>>) -> PyResult<Option<ColourTable>> {
    let Some(c) = colours else { return Ok(None) };
    if let Ok(d) = c.cast::<PyDict>() {
        let mut table = ColourTable::default();
        for (k, v) in d.iter() {
            let label: i64 = k
                .extract()
                .map_err(|_| value_error("colors: keys must be integer labels"))?;
            let rgb: [f64; 3] = v
                .extract()
                .map_err(|_| value_error(format!("colors[{label}] must be (r, g, b) in [0, 1]")))?;
            if !rgb.iter().all(|x| (0.0..=1.0).contains(x)) {
                return Err(value_error(format!(
                    "colors[{label}] = {rgb:?} is not in [0, 1]"
                )));
            }
            table.entries.insert(label, (rgb, String::new()));
        }
        return Ok(Some(table));
    }
    let path: PathBuf = c
        .extract()
        .map_err(|_| value_error("colors must be a path to a colour table or a dict"))?;
    volume::read_colour_table(&path)
        .map(Some)
        .map_err(read_error)
}

/// `opacity`: None (every label opaque), a number for every label, or a dict
/// `{label: opacity}`, each in [0, 1].
pub(crate) fn parse_opacity(opacity: Option<&Bound<'_, PyAny>>) -> PyResult<LabelOpacity> {
    let Some(o) = opacity else {
        return Ok(LabelOpacity::default());
    };
    let check = |a: f64, what: String| {
        if (0.0..=1.0).contains(&a) {
            Ok(a)
        } else {
            Err(value_error(format!(
                "{what} = {a} is not in [0, 1] (0 hides a label, 1 draws it opaque)"
            )))
        }
    };
    if let Ok(d) = o.cast::<PyDict>() {
        let mut out = LabelOpacity::default();
        for (k, v) in d.iter() {
            let label: i64 = k
                .extract()
                .map_err(|_| value_error("opacity: keys must be integer labels"))?;
            let a: f64 = v
                .extract()
                .map_err(|_| value_error(format!("opacity[{label}] must be a number")))?;
            out.labels
                .push((label, check(a, format!("opacity[{label}]"))?));
        }
        return Ok(out);
    }
    let a: f64 = o
        .extract()
        .map_err(|_| value_error("opacity must be a number or a dict {label: opacity}"))?;
    Ok(LabelOpacity {
        all: Some(check(a, "opacity".to_string())?),
        labels: Vec::new(),
    })
}

/// The inside and the labels a volume is drawn with.
pub(crate) fn selection(
    labels: Option<&Bound<'_, PyAny>>,
    threshold: Option<f64>,
    colors: Option<&Bound<'_, PyAny>>,
    opacity: Option<&Bound<'_, PyAny>>,
) -> PyResult<Selection> {
    let labels = parse_labels(labels)?;
    if labels.is_some() && threshold.is_some() {
        return Err(value_error("labels and threshold exclude each other"));
    }
    if let Some(t) = threshold {
        if !t.is_finite() {
            return Err(value_error("threshold must be a finite number"));
        }
    }
    let colours = parse_colours(colors)?;
    if colours.is_some() && labels.is_none() {
        return Err(value_error("colors needs labels"));
    }
    let opacity = parse_opacity(opacity)?;
    if !opacity.all_opaque() && labels.is_none() {
        return Err(value_error("opacity needs labels: it is per label"));
    }
    Ok(Selection {
        rule: threshold.map_or(MaskRule::NonZero, MaskRule::Threshold),
        labels,
        colours,
        opacity,
    })
}

pub(crate) fn choice<T: ValueEnum>(s: &str, what: &str) -> PyResult<T> {
    T::from_str(s, true).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| format!("{:?}", p.get_name())))
            .collect();
        value_error(format!(
            "{what} must be one of {}, not {s:?}",
            names.join(", ")
        ))
    })
}

pub(crate) fn vec3(v: Option<[f64; 3]>) -> Option<DVec3> {
    v.map(DVec3::from_array)
}

/// Clipping planes `(nx, ny, nz, d)` (world; each keeps `n·x ≤ d`), at most
/// [`MAX_CLIP_PLANES`].
pub(crate) fn clip_planes(clip: &[[f64; 4]]) -> PyResult<Vec<ClipPlane>> {
    if clip.len() > MAX_CLIP_PLANES {
        return Err(value_error(format!(
            "{} clipping planes: at most {MAX_CLIP_PLANES}",
            clip.len()
        )));
    }
    clip.iter()
        .map(|&[x, y, z, d]| {
            ClipPlane::new(DVec3::new(x, y, z), d).ok_or_else(|| {
                value_error(format!(
                    "clipping plane {:?}: needs a non-zero normal and finite numbers",
                    [x, y, z, d]
                ))
            })
        })
        .collect()
}
