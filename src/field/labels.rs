//! Which label a surface point belongs to. The surface is the boundary of the union of the
//! selected labels; each hit takes the label of the voxel half a voxel inside it. One rule,
//! [`label_rule`], used by the CPU reference (`cpu::pass2`) and mirrored by `hit_label` in
//! `shaders/shade.wgsl` (which reads the labels from the GPU bricks, `gpu_layout`).

use super::PAD;
use crate::volume::LabelMap;
use glam::DVec3;

/// The label map of a field's mask and a colour per palette index, on the field's grid.
#[derive(Debug, Clone)]
pub struct FieldLabels {
    /// On the mask's (unpadded) grid, or a box of it starting at `origin`: field voxel `v` is
    /// map voxel `v − PAD − origin`.
    pub map: LabelMap,
    /// RGB in [0, 1] per palette index; `colours[0]` is for a hit with no selected voxel around.
    pub colours: Vec<[f64; 3]>,
    /// The mask voxel of the map's first voxel: zero when the map is the whole mask's; a box's
    /// corner for the labels a share's renderer reads (`store::open_share`), which reads as
    /// unselected beyond the box.
    pub origin: [usize; 3],
}

impl FieldLabels {
    /// `colours` needs one entry per palette index of `map` (see `volume::palette_for`).
    pub fn new(map: LabelMap, colours: Vec<[f64; 3]>) -> Result<FieldLabels, String> {
        FieldLabels::of_box(map, colours, [0; 3])
    }

    /// [`FieldLabels::new`] for the map of the box of the mask from voxel `origin` on.
    pub fn of_box(
        map: LabelMap,
        colours: Vec<[f64; 3]>,
        origin: [usize; 3],
    ) -> Result<FieldLabels, String> {
        if colours.len() != map.values.len() {
            return Err(format!(
                "{} colours for {} palette indices",
                colours.len(),
                map.values.len()
            ));
        }
        Ok(FieldLabels {
            map,
            colours,
            origin,
        })
    }

    /// Palette index of field voxel `v` (0 outside the selection or beyond the map).
    #[inline]
    pub fn at(&self, v: [i64; 3]) -> u16 {
        let d = self.map.dims;
        let o = self.origin.map(|c| (c + PAD) as i64);
        let m = [v[0] - o[0], v[1] - o[1], v[2] - o[2]];
        if (0..3).all(|a| m[a] >= 0 && (m[a] as usize) < d[a]) {
            self.map.get(m[0] as usize, m[1] as usize, m[2] as usize)
        } else {
            0
        }
    }

    /// Palette index at hit point `p` (field index space) with unit outward normal `n` (index
    /// space), by [`label_rule`].
    pub fn hit_label(&self, p: DVec3, n: DVec3) -> u16 {
        label_rule(p, n, |v| self.at(v))
    }
}

/// The label at a surface point `p` with unit outward normal `n` (both in index space):
/// the label of the voxel nearest to `q = p − n/2` (half a voxel inside); if that voxel is not
/// selected, the nearest selected one of the 8 voxels around `q` (ties: the first in x-fastest
/// corner order); 0 if none is. `lookup` gives the palette index of a voxel (0 = not selected).
/// Rounding is `floor(q + 1/2)` on both backends (WGSL's `round` rounds halves to even).
pub fn label_rule(p: DVec3, n: DVec3, lookup: impl Fn([i64; 3]) -> u16) -> u16 {
    let q = p - 0.5 * n;
    let r = (q + DVec3::splat(0.5)).floor();
    let nearest = lookup([r.x as i64, r.y as i64, r.z as i64]);
    if nearest != 0 {
        return nearest;
    }
    let b = q.floor();
    let mut best = (f64::INFINITY, 0u16);
    for c in 0..8 {
        let v = b + DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, (c >> 2) as f64);
        let l = lookup([v.x as i64, v.y as i64, v.z as i64]);
        if l != 0 {
            let d = (v - q).length_squared();
            if d < best.0 {
                best = (d, l);
            }
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::{LabelSet, Volume, Voxels};
    use glam::DMat4;

    /// A 2-label block: x < 4 is label 1 (value 10), x ≥ 4 label 2 (value 20), inside a
    /// 8×4×4 box at 1..=8 × 1..=4 × 1..=4 of a 10×6×6 grid.
    fn two_labels() -> FieldLabels {
        let dims = [10, 6, 6];
        let mut v = vec![0u8; 360];
        for k in 1..=4 {
            for j in 1..=4 {
                for i in 1..=8 {
                    v[i + 10 * (j + 6 * k)] = if i <= 4 { 10 } else { 20 };
                }
            }
        }
        let vol = Volume {
            dims,
            voxels: Voxels::U8(v),
            affine: DMat4::IDENTITY,
            source: "two.nii".into(),
        };
        let map = vol.label_map(&LabelSet::All).unwrap();
        assert_eq!(map.values, vec![0, 10, 20]);
        FieldLabels::new(map, vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).unwrap()
    }

    fn field_point(m: [f64; 3]) -> DVec3 {
        DVec3::from_array(m) + DVec3::splat(PAD as f64)
    }

    #[test]
    fn a_hit_on_each_half_gets_its_label() {
        let l = two_labels();
        // Top face z = 4.5 (between voxel layers 4 and 5), normal +z: q is at z = 4.0.
        let n = DVec3::Z;
        assert_eq!(l.hit_label(field_point([2.3, 2.0, 4.5]), n), 1);
        assert_eq!(l.hit_label(field_point([6.7, 2.0, 4.5]), n), 2);
        // Just either side of the boundary between the labels (between x = 4 and x = 5).
        assert_eq!(l.hit_label(field_point([4.49, 2.6, 4.5]), n), 1);
        assert_eq!(l.hit_label(field_point([4.51, 2.6, 4.5]), n), 2);
        // Side faces: x = 0.5 (normal −x) is label 1, x = 8.5 (normal +x) label 2.
        assert_eq!(l.hit_label(field_point([0.5, 2.0, 2.0]), -DVec3::X), 1);
        assert_eq!(l.hit_label(field_point([8.5, 2.0, 2.0]), DVec3::X), 2);
    }

    #[test]
    fn fallback_to_the_nearest_selected_voxel_of_the_eight() {
        let l = two_labels();
        // Near the box's edge at x = 8.5, y = 4.5: p = (8.5, 4.4, 2.2), n = (−0.2, −1, 0) (not
        // unit on purpose) gives q = (8.6, 4.9, 2.2), whose nearest voxel (9, 5, 2) is outside;
        // of the 8 around q only (8, 4, 2) (d² = 1.21) and (8, 4, 3) (d² = 1.81) are selected.
        assert_eq!(l.at([11, 7, 4]), 0, "(9, 5, 2) is outside");
        let p = field_point([8.5, 4.4, 2.2]);
        assert_eq!(l.hit_label(p, DVec3::new(-0.2, -1.0, 0.0)), 2);
        // At the labels' boundary: q = (4.6, 4.9, 4.6) rounds to (5, 5, 5), outside; of the
        // selected corners (4, 4, 4) (label 1, d² = 1.53) and (5, 4, 4) (label 2, d² = 1.33)
        // the nearer wins.
        assert_eq!(l.hit_label(field_point([4.6, 4.9, 4.6]), DVec3::ZERO), 2);
        assert_eq!(l.hit_label(field_point([4.4, 4.9, 4.6]), DVec3::ZERO), 1);
        // Hand check of the rule with an explicit lookup: only (1, 0, 0) and (0, 1, 1) selected,
        // q = (0.4, 0.45, 0.55): nearest voxel (0, 0, 1) unselected; distances² to (1,0,0) =
        // 0.36 + 0.2025 + 0.3025 = 0.865, to (0,1,1) = 0.16 + 0.3025 + 0.2025 = 0.665.
        let lookup = |v: [i64; 3]| match v {
            [1, 0, 0] => 5,
            [0, 1, 1] => 7,
            _ => 0,
        };
        assert_eq!(
            label_rule(DVec3::new(0.4, 0.45, 0.55), DVec3::ZERO, lookup),
            7
        );
        // None of the 8 selected: 0.
        assert_eq!(
            label_rule(DVec3::new(5.5, 5.5, 5.5), DVec3::ZERO, lookup),
            0
        );
        // Beyond the grid counts as not selected.
        assert_eq!(l.at([-1, 0, 0]), 0);
        assert_eq!(l.at([100, 3, 3]), 0);
    }

    #[test]
    fn colours_must_match_the_palette() {
        let l = two_labels();
        assert!(FieldLabels::new(l.map.clone(), vec![[0.0; 3]]).is_err());
    }
}
