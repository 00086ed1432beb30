//! The labels as the GPU reads them: a palette index per apron voxel of every stored brick.

use super::*;

/// The labels as the GPU reads them: per stored brick the palette indices of the same `APRON³`
/// voxels as its values (voxels beyond the grid are 0, "not selected"), packed four `u8` per
/// `u32` when at most 255 labels are selected, else two `u16`. A hit's label rule only reads
/// voxels within −1..=2 of its cell, all in the apron of the cell's own brick.
#[derive(Debug, Clone)]
pub struct LabelBricks {
    /// 8 or 16.
    pub bits: u32,
    pub words_per_slot: usize,
    pub words: Vec<u32>,
}

impl LabelBricks {
    pub fn new(layout: &BrickLayout, labels: &FieldLabels) -> LabelBricks {
        let bits = LabelBricks::bits_for(labels);
        let words_per_slot = LabelBricks::words_per_slot(bits);
        let bd = layout.brick_dims;
        let mut origins = vec![[0i64; 3]; layout.slots()];
        for (b, &t) in layout.table.iter().enumerate() {
            if t & EMPTY == 0 {
                origins[t as usize] = brick_origin(b, bd);
            }
        }
        let mut words = vec![0u32; words_per_slot * layout.slots()];
        words
            .par_chunks_mut(words_per_slot)
            .zip(origins.par_iter())
            .for_each(|(out, &o)| fill_slot(out, o, labels, bits));
        LabelBricks {
            bits,
            words_per_slot,
            words,
        }
    }

    /// Bits per palette index for `labels`: 8 when at most 255 labels are selected, else 16.
    pub fn bits_for(labels: &FieldLabels) -> u32 {
        if labels.map.label_count() <= 255 {
            8
        } else {
            16
        }
    }

    /// Words per brick with `bits` per palette index.
    pub fn words_per_slot(bits: u32) -> usize {
        (APRON_VOXELS * bits as usize).div_ceil(32)
    }

    /// The words of `slots` of `layout` (a live edit's rewritten bricks), in that order, packed
    /// with `bits` per index as [`LabelBricks::new`] packs them.
    pub fn slot_words(
        layout: &BrickLayout,
        labels: &FieldLabels,
        bits: u32,
        slots: &[usize],
    ) -> Vec<u32> {
        let words_per_slot = LabelBricks::words_per_slot(bits);
        let bd = layout.brick_dims;
        let wanted: std::collections::HashMap<usize, usize> =
            slots.iter().enumerate().map(|(i, &s)| (s, i)).collect();
        let mut origins = vec![[0i64; 3]; slots.len()];
        for (b, &t) in layout.table.iter().enumerate() {
            if t & EMPTY == 0 {
                if let Some(&i) = wanted.get(&(t as usize)) {
                    origins[i] = brick_origin(b, bd);
                }
            }
        }
        let mut words = vec![0u32; words_per_slot * slots.len()];
        words
            .par_chunks_mut(words_per_slot)
            .zip(origins.par_iter())
            .for_each(|(out, &o)| fill_slot(out, o, labels, bits));
        words
    }

    pub fn bytes(&self) -> usize {
        4 * self.words.len()
    }

    /// CPU twin of the shader's `brick_label`: the palette index of voxel `v`, read from the
    /// brick of cell `cell`; 0 when `v` is beyond that brick's apron or the brick is not stored.
    pub fn label_from_cell(&self, layout: &BrickLayout, cell: [usize; 3], v: [i64; 3]) -> u16 {
        let b = [cell[0] / BRICK, cell[1] / BRICK, cell[2] / BRICK];
        let slot = layout.table[b[0] + layout.brick_dims[0] * (b[1] + layout.brick_dims[1] * b[2])];
        if slot & EMPTY != 0 {
            return 0;
        }
        let mut q = 0usize;
        for a in (0..3).rev() {
            let d = v[a] - (b[a] * BRICK) as i64 + 1;
            if d < 0 || d >= APRON as i64 {
                return 0;
            }
            q = q * APRON + d as usize;
        }
        let per_word = 32 / self.bits as usize;
        let w = self.words[slot as usize * self.words_per_slot + q / per_word];
        ((w >> ((q % per_word) as u32 * self.bits)) & ((1u32 << self.bits) - 1)) as u16
    }
}

/// The voxel origin of brick `b` (x fastest over `bd` bricks).
fn brick_origin(b: usize, bd: [usize; 3]) -> [i64; 3] {
    [
        ((b % bd[0]) * BRICK) as i64,
        (((b / bd[0]) % bd[1]) * BRICK) as i64,
        ((b / (bd[0] * bd[1])) * BRICK) as i64,
    ]
}

/// One brick's packed palette indices (`out` zeroed): the apron voxels from `o − 1`.
fn fill_slot(out: &mut [u32], o: [i64; 3], labels: &FieldLabels, bits: u32) {
    let per_word = 32 / bits as usize;
    for q in 0..APRON_VOXELS {
        let (qx, qy, qz) = (q % APRON, (q / APRON) % APRON, q / (APRON * APRON));
        let v = [
            o[0] + qx as i64 - 1,
            o[1] + qy as i64 - 1,
            o[2] + qz as i64 - 1,
        ];
        let l = labels.at(v) as u32;
        out[q / per_word] |= l << ((q % per_word) as u32 * bits);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;

    use glam::{DMat4, DVec3};

    #[test]
    fn label_bricks_reproduce_the_label_rule() {
        use crate::field::label_rule;
        use crate::volume::{LabelSet, Volume, Voxels};
        // Three labels in slabs across a sphere, so label boundaries cross the surface.
        let dims = [30, 21, 17];
        let c = DVec3::new(14.3, 10.2, 8.6);
        let mut v = vec![0u8; dims[0] * dims[1] * dims[2]];
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let p = DVec3::new(i as f64, j as f64, k as f64);
                    if (p - c).length() < 7.4 {
                        v[i + dims[0] * (j + dims[1] * k)] = 1 + (i / 5) as u8 * 40;
                    }
                }
            }
        }
        let vol = Volume {
            dims,
            voxels: Voxels::U8(v),
            affine: DMat4::IDENTITY,
            source: "slabs".into(),
        };
        let map = vol.label_map(&LabelSet::All).unwrap();
        let mask = map.mask(DMat4::IDENTITY);
        let n = map.values.len();
        let labels = FieldLabels::new(map, vec![[0.0; 3]; n]).unwrap();
        let f = Field::from_mask(&mask, FieldKind::default());
        let layout = BrickLayout::new(&f);
        for wide in [false, true] {
            let mut used = labels.clone();
            if wide {
                // The 16-bit packing, from the same indices.
                used.map.values.resize(300, 0);
                used.colours.resize(300, [0.0; 3]);
            }
            let lb = LabelBricks::new(&layout, &used);
            if wide {
                assert_eq!((lb.bits, lb.words_per_slot), (16, 666));
            } else {
                assert_eq!((lb.bits, lb.words_per_slot), (8, 333));
            }
            assert_eq!(lb.words.len(), lb.words_per_slot * layout.slots());
            // A live edit's slots, out of order, packed alone as in the whole.
            let n = layout.slots();
            let slots = [n - 1, 0, n / 2, n / 3];
            let alone = LabelBricks::slot_words(&layout, &used, lb.bits, &slots);
            for (i, &s) in slots.iter().enumerate() {
                let w = lb.words_per_slot;
                assert_eq!(alone[i * w..][..w], lb.words[s * w..][..w], "slot {s}");
            }
            // For points in every candidate cell and normals in several directions, the rule
            // reading the bricks gives what it gives reading the dense map.
            let cd = f.cell_dims();
            let mut checked = 0;
            let mut seen = std::collections::BTreeSet::new();
            for k in 0..cd[2] {
                for j in 0..cd[1] {
                    for i in 0..cd[0] {
                        if !f.is_candidate_cell(i, j, k) {
                            continue;
                        }
                        for (s, n) in [
                            (0.13, DVec3::new(0.6, -0.8, 0.0)),
                            (0.5, DVec3::new(-0.48, 0.6, 0.64)),
                            (0.91, DVec3::new(0.0, 0.0, -1.0)),
                        ] {
                            let p = DVec3::new(i as f64 + s, j as f64 + 1.0 - s, k as f64 + 0.37);
                            let dense = labels.hit_label(p, n);
                            let bricks =
                                label_rule(p, n, |v| lb.label_from_cell(&layout, [i, j, k], v));
                            assert_eq!(dense, bricks, "cell {i},{j},{k}");
                            seen.insert(dense);
                            checked += 1;
                        }
                    }
                }
            }
            assert!(checked > 300);
            assert!(seen.len() >= 4, "{seen:?}");
        }
    }
}
