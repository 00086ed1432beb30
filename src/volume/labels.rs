//! Label maps: which labels of a label volume make the surface ([`LabelSet`]), and the label of
//! every voxel as a compact palette index ([`LabelMap`]). The surface is the boundary of the
//! union of the selected labels (one mask, one field); the map only colours it.

use super::{Mask, Volume, VolumeError, Voxels};
use rayon::prelude::*;
use std::collections::HashMap;
use std::str::FromStr;

/// Palette indices are `u16`; index 0 means "outside the selection", so at most this many labels.
pub const MAX_SELECTED_LABELS: usize = u16::MAX as usize;

/// Which labels make the surface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LabelSet {
    /// Every nonzero value in the file.
    All,
    /// These values (ascending, no duplicates, none zero).
    List(Vec<i64>),
}

impl FromStr for LabelSet {
    type Err = String;
    /// `all`, or a comma-separated list of integer labels such as `3,17`.
    fn from_str(s: &str) -> Result<LabelSet, String> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("all") {
            return Ok(LabelSet::All);
        }
        let mut out = Vec::new();
        for part in s.split(',') {
            let p = part.trim();
            let v: i64 = p.parse().map_err(|_| {
                format!("expected `all` or labels like 3,17; {p:?} is not an integer")
            })?;
            if v == 0 {
                return Err("label 0 is the background and cannot be selected".into());
            }
            out.push(v);
        }
        out.sort_unstable();
        out.dedup();
        Ok(LabelSet::List(out))
    }
}

/// The label of every voxel, compacted: `index[v]` is 0 outside the selection, else a palette
/// index into `values` (the label values, ascending).
#[derive(Debug, Clone)]
pub struct LabelMap {
    pub dims: [usize; 3],
    /// Per voxel, x fastest: 0 outside the selection, else the palette index (1-based).
    pub index: Vec<u16>,
    /// Label value of each palette index; `values[0] = 0` stands for "outside".
    pub values: Vec<i64>,
    /// Voxels of each palette index (`counts[0]`: voxels outside the selection).
    pub counts: Vec<usize>,
}

impl LabelMap {
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> u16 {
        self.index[i + self.dims[0] * (j + self.dims[1] * k)]
    }
    /// Number of selected labels.
    pub fn label_count(&self) -> usize {
        self.values.len() - 1
    }
    /// The label value of a palette index (0 for index 0 or one out of range).
    pub fn value_of(&self, index: u16) -> i64 {
        self.values.get(index as usize).copied().unwrap_or(0)
    }

    /// The map with the voxels of some palette indices taken out of the selection (set to 0),
    /// the palette unchanged: the opaque labels' map when others are drawn on their own.
    pub fn without(&self, indices: &[u16]) -> LabelMap {
        let mut drop = vec![false; self.values.len()];
        for &i in indices {
            if let Some(d) = drop.get_mut(i as usize) {
                *d = true;
            }
        }
        let index: Vec<u16> = self
            .index
            .par_iter()
            .map(|&l| if drop[l as usize] { 0 } else { l })
            .collect();
        let mut counts = self.counts.clone();
        for (i, &d) in drop.iter().enumerate().skip(1) {
            if d {
                counts[0] += counts[i];
                counts[i] = 0;
            }
        }
        LabelMap {
            dims: self.dims,
            index,
            values: self.values.clone(),
            counts,
        }
    }
}

/// Distinct integer values of a volume with their voxel counts, ascending; an error when some
/// value is not an integer.
pub fn value_counts(vox: &Voxels) -> Result<Vec<(i64, usize)>, String> {
    fn small<T: Copy + Sync>(
        v: &[T],
        offset: i64,
        size: usize,
        f: impl Fn(T) -> i64 + Sync,
    ) -> Vec<(i64, usize)> {
        let counts = v
            .par_chunks(1 << 16)
            .fold(
                || vec![0usize; size],
                |mut c, chunk| {
                    for &x in chunk {
                        c[(f(x) + offset) as usize] += 1;
                    }
                    c
                },
            )
            .reduce(
                || vec![0usize; size],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(b) {
                        *x += y;
                    }
                    a
                },
            );
        counts
            .into_iter()
            .enumerate()
            .filter(|&(_, c)| c > 0)
            .map(|(i, c)| (i as i64 - offset, c))
            .collect()
    }
    fn hashed(values: impl ParallelIterator<Item = i64>) -> Vec<(i64, usize)> {
        let m = values
            .fold(HashMap::new, |mut m: HashMap<i64, usize>, x| {
                *m.entry(x).or_insert(0) += 1;
                m
            })
            .reduce(HashMap::new, |mut a, b| {
                for (k, c) in b {
                    *a.entry(k).or_insert(0) += c;
                }
                a
            });
        let mut out: Vec<(i64, usize)> = m.into_iter().collect();
        out.sort_unstable();
        out
    }
    Ok(match vox {
        Voxels::U8(v) => small(v, 0, 1 << 8, |x| x as i64),
        Voxels::I16(v) => small(v, 1 << 15, 1 << 16, |x| x as i64),
        Voxels::U16(v) => small(v, 0, 1 << 16, |x| x as i64),
        Voxels::I32(v) => hashed(v.par_iter().map(|&x| x as i64)),
        Voxels::F32(v) => {
            if v.par_iter().any(|x| x.fract() != 0.0 || x.abs() > 9.0e15) {
                return Err("values are not all integers, so the file is not a label map".into());
            }
            hashed(v.par_iter().map(|&x| x as i64))
        }
    })
}

/// `1-35, 41, 43-76`: ascending values as runs, at most `max_runs` of them.
pub fn format_runs(values: &[i64], max_runs: usize) -> String {
    let mut runs: Vec<(i64, i64)> = Vec::new();
    for &v in values {
        match runs.last_mut() {
            Some((_, hi)) if *hi + 1 == v => *hi = v,
            _ => runs.push((v, v)),
        }
    }
    let mut parts: Vec<String> = runs
        .iter()
        .take(max_runs)
        .map(|&(a, b)| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            }
        })
        .collect();
    if runs.len() > max_runs {
        parts.push(format!("… ({} labels in all)", values.len()));
    }
    parts.join(", ")
}

pub(super) fn make_label_map(vol: &Volume, set: &LabelSet) -> Result<LabelMap, VolumeError> {
    let err = |m: String| VolumeError::new(&vol.source, m);
    let present = value_counts(&vol.voxels).map_err(err)?;
    let nonzero: Vec<i64> = present
        .iter()
        .map(|&(v, _)| v)
        .filter(|&v| v != 0)
        .collect();
    let selected: Vec<i64> = match set {
        LabelSet::All => nonzero.clone(),
        LabelSet::List(list) => {
            let missing: Vec<i64> = list
                .iter()
                .copied()
                .filter(|v| nonzero.binary_search(v).is_err())
                .collect();
            if !missing.is_empty() {
                let what = if missing.len() == 1 {
                    format!("label {} is", missing[0])
                } else {
                    format!("labels {} are", format_runs(&missing, 8))
                };
                return Err(err(format!(
                    "{what} not in the file (present: {})",
                    if nonzero.is_empty() {
                        "no nonzero values".to_string()
                    } else {
                        format_runs(&nonzero, 8)
                    }
                )));
            }
            list.clone()
        }
    };
    if selected.is_empty() {
        return Err(err("empty mask: the file has no nonzero label".into()));
    }
    if selected.len() > MAX_SELECTED_LABELS {
        return Err(err(format!(
            "{} labels selected; at most {MAX_SELECTED_LABELS} fit the 16-bit palette index",
            selected.len()
        )));
    }
    let mut values = Vec::with_capacity(selected.len() + 1);
    values.push(0);
    values.extend_from_slice(&selected);
    let lookup: HashMap<i64, u16> = selected
        .iter()
        .enumerate()
        .map(|(i, &v)| (v, (i + 1) as u16))
        .collect();
    let n = vol.len();
    let index: Vec<u16> = match &vol.voxels {
        Voxels::U8(v) => {
            let mut lut = [0u16; 256];
            for (&val, &ix) in &lookup {
                lut[val as usize] = ix;
            }
            v[..n].par_iter().map(|&x| lut[x as usize]).collect()
        }
        Voxels::U16(v) => {
            let mut lut = vec![0u16; 1 << 16];
            for (&val, &ix) in &lookup {
                lut[val as usize] = ix;
            }
            v[..n].par_iter().map(|&x| lut[x as usize]).collect()
        }
        Voxels::I16(v) => {
            let mut lut = vec![0u16; 1 << 16];
            for (&val, &ix) in &lookup {
                lut[(val + (1 << 15)) as usize] = ix;
            }
            v[..n]
                .par_iter()
                .map(|&x| lut[(x as i64 + (1 << 15)) as usize])
                .collect()
        }
        Voxels::I32(v) => v[..n]
            .par_iter()
            .map(|&x| lookup.get(&(x as i64)).copied().unwrap_or(0))
            .collect(),
        Voxels::F32(v) => v[..n]
            .par_iter()
            .map(|&x| lookup.get(&(x as i64)).copied().unwrap_or(0))
            .collect(),
    };
    let mut counts = vec![0usize; values.len()];
    for &(v, c) in &present {
        match lookup.get(&v) {
            Some(&ix) => counts[ix as usize] += c,
            None => counts[0] += c,
        }
    }
    Ok(LabelMap {
        dims: vol.dims,
        index,
        values,
        counts,
    })
}

impl LabelMap {
    /// The mask of the union of the selected labels.
    pub fn mask(&self, affine: glam::DMat4) -> Mask {
        Mask {
            dims: self.dims,
            inside: self.index.par_iter().map(|&i| i != 0).collect(),
            affine,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat4;
    use std::path::PathBuf;

    fn vol(voxels: Voxels, dims: [usize; 3]) -> Volume {
        Volume {
            dims,
            voxels,
            affine: DMat4::IDENTITY,
            source: PathBuf::from("atlas.nii"),
        }
    }

    #[test]
    fn label_set_parsing() {
        assert_eq!("all".parse::<LabelSet>(), Ok(LabelSet::All));
        assert_eq!(" ALL ".parse::<LabelSet>(), Ok(LabelSet::All));
        assert_eq!(
            "17, 3,3".parse::<LabelSet>(),
            Ok(LabelSet::List(vec![3, 17]))
        );
        assert_eq!("-4".parse::<LabelSet>(), Ok(LabelSet::List(vec![-4])));
        assert!("3,x".parse::<LabelSet>().unwrap_err().contains("\"x\""));
        assert!("".parse::<LabelSet>().is_err());
        assert!("0,3"
            .parse::<LabelSet>()
            .unwrap_err()
            .contains("background"));
    }

    #[test]
    fn map_compacts_selected_labels_to_palette_indices() {
        let v = vol(Voxels::U8(vec![0, 3, 17, 17, 5, 3, 0, 200]), [8, 1, 1]);
        let m = make_label_map(&v, &"17,3".parse().unwrap()).unwrap();
        assert_eq!(m.values, vec![0, 3, 17]);
        assert_eq!(m.index, vec![0, 1, 2, 2, 0, 1, 0, 0]);
        assert_eq!(m.counts, vec![4, 2, 2]);
        assert_eq!(m.value_of(2), 17);
        let all = make_label_map(&v, &LabelSet::All).unwrap();
        assert_eq!(all.values, vec![0, 3, 5, 17, 200]);
        assert_eq!(all.index, vec![0, 1, 3, 3, 2, 1, 0, 4]);
        let mask = all.mask(DMat4::IDENTITY);
        assert_eq!(mask.count_inside(), 6);
        // Signed and float types map the same way.
        let v = vol(Voxels::I16(vec![-2, 0, 7, -2]), [4, 1, 1]);
        let m = make_label_map(&v, &LabelSet::All).unwrap();
        assert_eq!(
            (m.values.clone(), m.index.clone()),
            (vec![0, -2, 7], vec![1, 0, 2, 1])
        );
        let v = vol(Voxels::F32(vec![1.0, 0.0, 9.0]), [3, 1, 1]);
        let m = make_label_map(&v, &"9".parse().unwrap()).unwrap();
        assert_eq!(m.index, vec![0, 0, 1]);
        let v = vol(Voxels::I32(vec![100_000, 0, 5]), [3, 1, 1]);
        let m = make_label_map(&v, &LabelSet::All).unwrap();
        assert_eq!(m.values, vec![0, 5, 100_000]);
        assert_eq!(m.index, vec![2, 0, 1]);
    }

    #[test]
    fn missing_labels_and_non_label_files_are_clear_errors() {
        let vals: Vec<u8> = (0..=40).chain(50..=60).collect();
        let v = vol(Voxels::U8(vals.clone()), [vals.len(), 1, 1]);
        let e = make_label_map(&v, &"3,45".parse().unwrap())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "atlas.nii: label 45 is not in the file (present: 1-40, 50-60)"
        );
        let e = make_label_map(&v, &"44,45,99".parse().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("labels 44-45, 99 are not in the file"), "{e}");
        let v = vol(Voxels::F32(vec![0.5, 1.0]), [2, 1, 1]);
        let e = make_label_map(&v, &LabelSet::All).unwrap_err().to_string();
        assert!(e.contains("not all integers"), "{e}");
        let v = vol(Voxels::U8(vec![0, 0]), [2, 1, 1]);
        assert!(make_label_map(&v, &LabelSet::All)
            .unwrap_err()
            .to_string()
            .contains("empty mask"));
    }

    #[test]
    fn too_many_labels_for_the_palette_index() {
        let vals: Vec<i32> = (1..=(MAX_SELECTED_LABELS as i32 + 1)).collect();
        let v = vol(Voxels::I32(vals.clone()), [vals.len(), 1, 1]);
        let e = make_label_map(&v, &LabelSet::All).unwrap_err().to_string();
        assert!(e.contains("65536 labels selected; at most 65535"), "{e}");
    }

    #[test]
    fn runs() {
        assert_eq!(format_runs(&[1, 2, 3, 5, 7, 8], 8), "1-3, 5, 7-8");
        assert_eq!(format_runs(&[1, 3, 5, 7], 2), "1, 3, … (4 labels in all)");
    }
}
