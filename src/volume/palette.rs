//! Label colours: a default categorical palette (deterministic, by label value), and colour
//! tables read from text files in the FreeSurfer LUT / 3D Slicer (`index name R G B [A]`) and
//! ITK-SNAP label-description (`IDX R G B A VIS MSH "LABEL"`, also plain `index R G B [A] name`)
//! formats. Alpha is read and ignored: label surfaces are opaque.

use super::{LabelMap, VolumeError};
use std::collections::BTreeMap;
use std::path::Path;

/// Largest colour table file read.
const MAX_TABLE_BYTES: u64 = 64 << 20;

/// Label value → RGB in [0, 1], and the label's name when the table gives one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColourTable {
    pub entries: BTreeMap<i64, ([f64; 3], String)>,
}

/// HSV (all in [0, 1]) to RGB.
pub fn hsv_to_rgb(h: f64, s: f64, v: f64) -> [f64; 3] {
    let h6 = (h.rem_euclid(1.0)) * 6.0;
    let sector = h6.floor();
    let f = h6 - sector;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match sector as u32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// The default colour of a label: hues step by the golden angle from label to label (so labels
/// with neighbouring values, often neighbouring structures, get far-apart hues), saturation and
/// value alternate in two levels each. Depends only on the label value, so a label keeps its
/// colour whatever else is selected.
pub fn default_colour(label: i64) -> [f64; 3] {
    const GOLDEN: f64 = 0.618_033_988_749_894_9;
    let l = label.rem_euclid(1 << 24);
    let hue = (0.05 + l as f64 * GOLDEN).fract();
    let sat = if l % 2 == 0 { 0.55 } else { 0.75 };
    let val = if (l / 2) % 2 == 0 { 0.95 } else { 0.78 };
    hsv_to_rgb(hue, sat, val)
}

/// Colours per palette index of `map` (index 0, "outside", gets `base`): from the table where
/// it has the label, else the default palette.
pub fn palette_for(map: &LabelMap, table: Option<&ColourTable>, base: [f64; 3]) -> Vec<[f64; 3]> {
    map.values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if i == 0 {
                return base;
            }
            table
                .and_then(|t| t.entries.get(&v))
                .map(|(c, _)| *c)
                .unwrap_or_else(|| default_colour(v))
        })
        .collect()
}

/// Split a line into words; a double-quoted word may hold spaces.
fn words(line: &str) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut chars = line.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
        } else if c == '"' {
            chars.next();
            let mut w = String::new();
            loop {
                match chars.next() {
                    Some('"') => break,
                    Some(ch) => w.push(ch),
                    None => return Err("unterminated quote".into()),
                }
            }
            out.push(w);
        } else {
            let mut w = String::new();
            while let Some(&ch) = chars.peek() {
                if ch.is_whitespace() {
                    break;
                }
                w.push(ch);
                chars.next();
            }
            out.push(w);
        }
    }
    Ok(out)
}

fn channel(w: &str) -> Result<f64, String> {
    match w.parse::<i64>() {
        Ok(v) if (0..=255).contains(&v) => Ok(v as f64 / 255.0),
        Ok(v) => Err(format!("colour component {v} is outside 0..255")),
        Err(_) => Err(format!("colour component {w:?} is not an integer")),
    }
}

/// Parse a colour table's text. `path` is for messages.
pub fn parse_colour_table(text: &str, path: &Path) -> Result<ColourTable, VolumeError> {
    let mut table = ColourTable::default();
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |why: String| {
            VolumeError::new(
                path,
                format!(
                    "line {}: {why} (expected `index name R G B [A]` as in FreeSurfer/Slicer \
                     LUTs, or `index R G B [A ...] name` as in ITK-SNAP label files)",
                    n + 1
                ),
            )
        };
        let w = words(line).map_err(bad)?;
        let index: i64 = w[0]
            .parse()
            .map_err(|_| bad(format!("label index {:?} is not an integer", w[0])))?;
        let numeric = |s: &String| s.parse::<f64>().is_ok();
        // ITK-SNAP / plain: index R G B ...; FreeSurfer / Slicer: index name R G B ...
        let (rgb, name) = if w.len() >= 4 && w[1..4].iter().all(numeric) {
            let name = w[4..]
                .iter()
                .find(|s| !numeric(s))
                .cloned()
                .unwrap_or_default();
            (&w[1..4], name)
        } else if w.len() >= 5 && !numeric(&w[1]) {
            (&w[2..5], w[1].clone())
        } else {
            return Err(bad(format!("{} words", w.len())));
        };
        let mut c = [0.0; 3];
        for (o, s) in c.iter_mut().zip(rgb) {
            *o = channel(s).map_err(bad)?;
        }
        if table.entries.insert(index, (c, name)).is_some() {
            return Err(bad(format!("label {index} appears twice")));
        }
    }
    if table.entries.is_empty() {
        return Err(VolumeError::new(path, "colour table holds no entries"));
    }
    Ok(table)
}

/// Read a colour table file (see [`parse_colour_table`]).
pub fn read_colour_table(path: &Path) -> Result<ColourTable, VolumeError> {
    let meta = std::fs::metadata(path).map_err(|e| VolumeError::new(path, e.to_string()))?;
    if meta.len() > MAX_TABLE_BYTES {
        return Err(VolumeError::new(
            path,
            format!("{} bytes is too large for a colour table", meta.len()),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| VolumeError::new(path, e.to_string()))?;
    let text = String::from_utf8_lossy(&bytes);
    parse_colour_table(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_primaries() {
        assert_eq!(hsv_to_rgb(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]);
        let g = hsv_to_rgb(1.0 / 3.0, 1.0, 1.0);
        assert!((g[0]).abs() < 1e-12 && (g[1] - 1.0).abs() < 1e-12 && g[2].abs() < 1e-12);
        assert_eq!(hsv_to_rgb(0.5, 0.5, 0.8), [0.4, 0.8, 0.8]);
        assert_eq!(hsv_to_rgb(0.25, 0.0, 0.3), [0.3, 0.3, 0.3]);
    }

    #[test]
    fn default_palette_is_deterministic_and_well_separated() {
        // Label 1: hue 0.05 + 0.618… = 0.668 (blue-violet), s 0.75, v 0.95.
        let c = default_colour(1);
        let want = hsv_to_rgb(0.668_033_988_749_895, 0.75, 0.95);
        assert_eq!(c, want);
        assert!(c[2] > c[0] && c[0] > c[1]);
        assert_eq!(default_colour(1), default_colour(1));
        // Neighbouring labels are far apart (≥ 0.25 in RGB), and among the first 83 no two
        // colours coincide.
        for l in 1..83 {
            let (a, b) = (default_colour(l), default_colour(l + 1));
            let d = ((0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>()).sqrt();
            assert!(d > 0.25, "labels {l}, {}: {d}", l + 1);
        }
        for a in 1..=83 {
            for b in a + 1..=83 {
                let (x, y) = (default_colour(a), default_colour(b));
                let d = (0..3).map(|i| (x[i] - y[i]).abs()).fold(0.0, f64::max);
                assert!(d > 2.5 / 255.0, "labels {a} and {b} look alike");
            }
        }
    }

    #[test]
    fn freesurfer_slicer_and_itksnap_tables() {
        let p = Path::new("lut.txt");
        let fs = "# FreeSurfer\n0   Unknown  0 0 0 0\n17  Left-Hippocampus   220 216  20 0\n3 ctx 255 0 128\n";
        let t = parse_colour_table(fs, p).unwrap();
        assert_eq!(t.entries.len(), 3);
        assert_eq!(
            t.entries[&17].0,
            [220.0 / 255.0, 216.0 / 255.0, 20.0 / 255.0]
        );
        assert_eq!(t.entries[&17].1, "Left-Hippocampus");
        assert_eq!(t.entries[&3].0, [1.0, 0.0, 128.0 / 255.0]);
        let snap = "################################################\n\
                    # ITK-SnAP Label Description File\n\
                    \x20   0     0    0    0        0  0  0    \"Clear Label\"\n\
                    \x20   5   255   10    0        1  1  1    \"Left thing\"\n";
        let t = parse_colour_table(snap, p).unwrap();
        assert_eq!(t.entries[&5].0, [1.0, 10.0 / 255.0, 0.0]);
        assert_eq!(t.entries[&5].1, "Left thing");
        let plain = "4 10 20 30 cortex\n";
        let t = parse_colour_table(plain, p).unwrap();
        assert_eq!(t.entries[&4].1, "cortex");
    }

    #[test]
    fn malformed_tables_name_the_line() {
        let p = Path::new("lut.txt");
        let e = |s: &str| parse_colour_table(s, p).unwrap_err().to_string();
        assert!(e("1 a 2 3 4\nx b 1 2 3\n").starts_with("lut.txt: line 2: label index \"x\""));
        assert!(e("1 a 2 300 4\n").contains("line 1: colour component 300 is outside 0..255"));
        assert!(e("1 a 2\n").contains("line 1: 3 words"));
        assert!(e("1 a 2 3 x\n").contains("\"x\" is not an integer"));
        assert!(e("1 a 1 2 3\n1 b 1 2 3\n").contains("line 2: label 1 appears twice"));
        assert!(e("1 2 3 4 \"open\n").contains("unterminated quote"));
        assert!(e("# nothing\n").contains("no entries"));
    }

    #[test]
    fn palette_uses_table_then_default() {
        let map = LabelMap {
            dims: [1, 1, 1],
            index: vec![0],
            values: vec![0, 3, 17],
            counts: vec![1, 0, 0],
        };
        let t = parse_colour_table("17 hip 255 0 0\n", Path::new("t")).unwrap();
        let p = palette_for(&map, Some(&t), [0.5; 3]);
        assert_eq!(p, vec![[0.5; 3], default_colour(3), [1.0, 0.0, 0.0]]);
    }
}
