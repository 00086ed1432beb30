//! What `tricast info FILE` reports about a volume: grid, affine, values, labels, and the mask
//! a rule makes of it (size, bounding box, surface voxels).

use super::{MaskRule, Volume, Voxels};
use glam::{DMat4, DVec3};
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

/// Most distinct values listed as labels.
const MAX_LABELS: usize = 1000;

/// Summary of a volume and of the mask a [`MaskRule`] makes of it.
#[derive(Debug, Clone)]
pub struct VolumeInfo {
    pub source: PathBuf,
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    pub affine: DMat4,
    /// Element type as stored in memory (`uint8`, `int16`, ...).
    pub dtype: &'static str,
    /// Smallest and largest value (0 for an empty volume).
    pub min: f64,
    pub max: f64,
    /// Distinct values with their voxel counts, ascending (background 0 included); empty when
    /// the values are not all integers or there are more than 1000 distinct values.
    labels: Vec<(i64, usize)>,
    /// Why no labels are listed, when they are not.
    pub labels_omitted: Option<String>,
    pub rule: MaskRule,
    /// Number of inside voxels under `rule`, and their fraction of all voxels.
    pub inside: usize,
    pub inside_fraction: f64,
    /// Inclusive index range of inside voxels per axis (`None` for an empty mask).
    pub bbox_index: Option<([usize; 3], [usize; 3])>,
    /// Axis-aligned world box of the centres of the index bounding box's corner voxels.
    pub bbox_world: Option<([f64; 3], [f64; 3])>,
    /// Inside voxels with at least one of their 6 neighbours outside or beyond the grid.
    pub surface_voxels: usize,
}

fn is_inside(v: f64, rule: MaskRule) -> bool {
    rule.holds(v)
}

fn rule_text(rule: MaskRule) -> String {
    match rule {
        MaskRule::NonZero => "value > 0".into(),
        MaskRule::Label(l) => format!("value == {l} (label)"),
        MaskRule::Threshold(t) => format!("value > {t}"),
    }
}

/// Counting array for small integer types: `offset` is added to each value to index it.
fn count_small(values: impl Iterator<Item = i64>, offset: i64, size: usize) -> Vec<(i64, usize)> {
    let mut counts = vec![0usize; size];
    for v in values {
        counts[(v + offset) as usize] += 1;
    }
    counts
        .iter()
        .enumerate()
        .filter(|(_, &c)| c > 0)
        .map(|(i, &c)| (i as i64 - offset, c))
        .collect()
}

/// Distinct integer values, or why not.
fn labels_of(vox: &Voxels) -> Result<Vec<(i64, usize)>, String> {
    let too_many = || format!("more than {MAX_LABELS} distinct values");
    let small = match vox {
        Voxels::U8(v) => count_small(v.iter().map(|&x| x as i64), 0, 1 << 8),
        Voxels::I16(v) => count_small(v.iter().map(|&x| x as i64), 1 << 15, 1 << 16),
        Voxels::U16(v) => count_small(v.iter().map(|&x| x as i64), 0, 1 << 16),
        Voxels::I32(v) => return map_count(v.iter().map(|&x| Some(x as i64))).ok_or_else(too_many),
        Voxels::F32(v) => {
            if v.iter().any(|x| x.fract() != 0.0 || x.abs() > 9.0e15) {
                return Err("values are not all integers".into());
            }
            return map_count(v.iter().map(|&x| Some(x as i64))).ok_or_else(too_many);
        }
    };
    if small.len() > MAX_LABELS {
        return Err(too_many());
    }
    Ok(small)
}

/// Count distinct values with a map, giving up beyond [`MAX_LABELS`].
fn map_count(values: impl Iterator<Item = Option<i64>>) -> Option<Vec<(i64, usize)>> {
    let mut m: BTreeMap<i64, usize> = BTreeMap::new();
    for v in values {
        *m.entry(v?).or_insert(0) += 1;
        if m.len() > MAX_LABELS {
            return None;
        }
    }
    Some(m.into_iter().collect())
}

impl VolumeInfo {
    /// Summarise `vol` and the mask `rule` makes of it. An empty mask is not an error here: the
    /// counts are zero and the bounding boxes `None`.
    pub fn of(vol: &Volume, rule: MaskRule) -> VolumeInfo {
        let [nx, ny, nz] = vol.dims;
        let n = vol.len().min(vol.voxels.len());
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut inside = Vec::with_capacity(n);
        for i in 0..n {
            let v = vol.voxels.get(i);
            min = min.min(v);
            max = max.max(v);
            inside.push(is_inside(v, rule));
        }
        if n == 0 {
            (min, max) = (0.0, 0.0);
        }

        let (labels, labels_omitted) = match labels_of(&vol.voxels) {
            Ok(l) => (l, None),
            Err(why) => (Vec::new(), Some(why)),
        };

        let mut count = 0usize;
        let mut surface = 0usize;
        let mut lo = [usize::MAX; 3];
        let mut hi = [0usize; 3];
        if n == nx * ny * nz {
            let at = |i: usize, j: usize, k: usize| inside[i + nx * (j + ny * k)];
            let mut idx = 0;
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        if inside[idx] {
                            count += 1;
                            for (a, c) in [i, j, k].into_iter().enumerate() {
                                lo[a] = lo[a].min(c);
                                hi[a] = hi[a].max(c);
                            }
                            let exposed = i == 0
                                || j == 0
                                || k == 0
                                || i + 1 == nx
                                || j + 1 == ny
                                || k + 1 == nz
                                || !at(i - 1, j, k)
                                || !at(i + 1, j, k)
                                || !at(i, j - 1, k)
                                || !at(i, j + 1, k)
                                || !at(i, j, k - 1)
                                || !at(i, j, k + 1);
                            if exposed {
                                surface += 1;
                            }
                        }
                        idx += 1;
                    }
                }
            }
        }

        let (bbox_index, bbox_world) = if count > 0 {
            let mut wlo = [f64::INFINITY; 3];
            let mut whi = [f64::NEG_INFINITY; 3];
            for corner in 0..8 {
                let pick = |a: usize| (if (corner >> a) & 1 == 1 { hi[a] } else { lo[a] }) as f64;
                let w = vol
                    .affine
                    .transform_point3(DVec3::new(pick(0), pick(1), pick(2)));
                for a in 0..3 {
                    wlo[a] = wlo[a].min(w[a]);
                    whi[a] = whi[a].max(w[a]);
                }
            }
            (Some((lo, hi)), Some((wlo, whi)))
        } else {
            (None, None)
        };

        VolumeInfo {
            source: vol.source.clone(),
            dims: vol.dims,
            spacing: vol.spacing(),
            affine: vol.affine,
            dtype: vol.voxels.type_name(),
            min,
            max,
            labels,
            labels_omitted,
            rule,
            inside: count,
            inside_fraction: if n > 0 { count as f64 / n as f64 } else { 0.0 },
            bbox_index,
            bbox_world,
            surface_voxels: surface,
        }
    }

    /// Distinct values and their voxel counts, ascending, background included; empty when the
    /// values are not integers or there are more than 1000 of them (see `labels_omitted`).
    pub fn labels(&self) -> &[(i64, usize)] {
        &self.labels
    }

    /// Number of voxels in the grid.
    pub fn voxel_count(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }
}

/// Compact number: integers without a fraction, others with up to 6 significant decimals.
fn num(x: f64) -> String {
    if x == x.trunc() && x.abs() < 1e15 {
        format!("{}", x as i64)
    } else {
        let s = format!("{x:.6}");
        let s = s.trim_end_matches('0');
        s.trim_end_matches('.').to_string()
    }
}

impl fmt::Display for VolumeInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [nx, ny, nz] = self.dims;
        let [sx, sy, sz] = self.spacing;
        writeln!(f, "file:       {}", self.source.display())?;
        writeln!(
            f,
            "dims:       {nx} x {ny} x {nz} ({} voxels)",
            self.voxel_count()
        )?;
        writeln!(f, "data type:  {}", self.dtype)?;
        writeln!(f, "spacing:    {} x {} x {}", num(sx), num(sy), num(sz))?;
        for r in 0..3 {
            let row = self.affine.row(r);
            writeln!(
                f,
                "{}[{:>11} {:>11} {:>11} {:>11} ]",
                if r == 0 {
                    "affine:     "
                } else {
                    "            "
                },
                num(row.x),
                num(row.y),
                num(row.z),
                num(row.w)
            )?;
        }
        writeln!(
            f,
            "values:     min {}, max {}",
            num(self.min),
            num(self.max)
        )?;
        match &self.labels_omitted {
            Some(why) => writeln!(f, "labels:     not listed ({why})")?,
            None => {
                let nonzero = self.labels.iter().filter(|(l, _)| *l != 0).count();
                writeln!(
                    f,
                    "labels:     {} distinct values ({nonzero} nonzero), value: voxels",
                    self.labels.len()
                )?;
                for chunk in self.labels.chunks(6) {
                    let items: Vec<String> = chunk
                        .iter()
                        .map(|(l, c)| format!("{l:>5}: {c:<9}"))
                        .collect();
                    writeln!(f, "           {}", items.join(" ").trim_end())?;
                }
            }
        }
        writeln!(f, "mask rule:  {}", rule_text(self.rule))?;
        writeln!(
            f,
            "inside:     {} voxels ({:.3}%)",
            self.inside,
            100.0 * self.inside_fraction
        )?;
        match (self.bbox_index, self.bbox_world) {
            (Some((lo, hi)), Some((wlo, whi))) => {
                writeln!(
                    f,
                    "bbox index: [{}..{}] x [{}..{}] x [{}..{}]",
                    lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
                )?;
                writeln!(
                    f,
                    "bbox world: [{} .. {}] x [{} .. {}] x [{} .. {}] (voxel centres)",
                    num(wlo[0]),
                    num(whi[0]),
                    num(wlo[1]),
                    num(whi[1]),
                    num(wlo[2]),
                    num(whi[2])
                )?;
            }
            _ => writeln!(f, "bbox:       none (empty mask)")?,
        }
        write!(
            f,
            "surface:    {} voxels (inside, with a 6-neighbour outside)",
            self.surface_voxels
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec4;

    fn vol(dims: [usize; 3], voxels: Voxels) -> Volume {
        Volume {
            dims,
            voxels,
            affine: DMat4::from_diagonal(DVec4::new(2.0, 2.0, 2.0, 1.0)),
            source: PathBuf::from("test.nii"),
        }
    }

    #[test]
    fn cube_in_a_box() {
        // 5x5x5 with a 3x3x3 block of label 7 at 1..=3: 26 surface voxels, 1 interior.
        let mut v = vec![0u8; 125];
        for k in 1..4 {
            for j in 1..4 {
                for i in 1..4 {
                    v[i + 5 * (j + 5 * k)] = 7;
                }
            }
        }
        let info = VolumeInfo::of(&vol([5, 5, 5], Voxels::U8(v)), MaskRule::NonZero);
        assert_eq!(info.inside, 27);
        assert_eq!(info.surface_voxels, 26);
        assert_eq!(info.bbox_index, Some(([1, 1, 1], [3, 3, 3])));
        assert_eq!(info.bbox_world, Some(([2.0; 3], [6.0; 3])));
        assert_eq!(info.labels(), &[(0, 98), (7, 27)]);
        assert_eq!((info.min, info.max), (0.0, 7.0));
        assert!((info.inside_fraction - 27.0 / 125.0).abs() < 1e-12);
        assert_eq!(info.spacing, [2.0; 3]);
        let text = info.to_string();
        assert!(text.contains("5 x 5 x 5 (125 voxels)"), "{text}");
        assert!(text.contains("[1..3] x [1..3] x [1..3]"), "{text}");

        let info = VolumeInfo::of(&vol([5, 5, 5], info_vol_u8()), MaskRule::Label(3));
        assert_eq!(info.inside, 0);
        assert_eq!(info.surface_voxels, 0);
        assert!(info.bbox_index.is_none());
        assert!(info.to_string().contains("empty mask"));
    }

    fn info_vol_u8() -> Voxels {
        Voxels::U8(vec![1; 125])
    }

    #[test]
    fn full_volume_all_surface_on_border() {
        let info = VolumeInfo::of(
            &vol([3, 3, 3], Voxels::I16(vec![-1; 27])),
            MaskRule::Threshold(-2.0),
        );
        assert_eq!(info.inside, 27);
        assert_eq!(info.surface_voxels, 26);
        assert_eq!(info.labels(), &[(-1, 27)]);
    }

    #[test]
    fn labels_omitted_for_floats_and_many_values() {
        let info = VolumeInfo::of(
            &vol([2, 1, 1], Voxels::F32(vec![0.5, 1.0])),
            MaskRule::NonZero,
        );
        assert!(info.labels().is_empty());
        assert!(info.labels_omitted.as_deref().unwrap().contains("integers"));

        let info = VolumeInfo::of(
            &vol([2, 1, 1], Voxels::F32(vec![3.0, 1.0])),
            MaskRule::NonZero,
        );
        assert_eq!(info.labels(), &[(1, 1), (3, 1)]);

        let v: Vec<u16> = (0..2000).collect();
        let info = VolumeInfo::of(&vol([2000, 1, 1], Voxels::U16(v)), MaskRule::NonZero);
        assert!(info.labels().is_empty());
        assert!(info.labels_omitted.is_some());

        let v: Vec<i32> = (0..1001).map(|x| x * 1000).collect();
        let info = VolumeInfo::of(&vol([1001, 1, 1], Voxels::I32(v)), MaskRule::Label(5000));
        assert!(info.labels().is_empty());
        assert_eq!(info.inside, 1);
        assert_eq!(info.surface_voxels, 1);
    }
}
