//! A live edit's bricks: the layout brought up to date in place (`BrickLayout::update`).

use super::*;
use crate::field::edit::VoxelBox;

impl BrickLayout {
    /// Bring the layout of `field` up to date after its values changed inside `changed`
    /// (field voxels; a live edit): the bricks that read those voxels get their values and
    /// candidate bits again, bricks that became near the surface are stored (in freed slots
    /// first), bricks that no longer are are emptied, and the empty bricks' distances are
    /// recomputed when the set changed. The result describes the same bricks as a new layout
    /// of the field ([`BrickLayout::same_bricks`], tested). Returns the slots whose values and
    /// bits it wrote (ascending; with the table, all a copy on the device needs), or `None`,
    /// changing nothing, when the grid of bricks differs.
    pub fn update(&mut self, field: &Field, changed: &VoxelBox) -> Option<Vec<usize>> {
        let cd = field.cell_dims();
        let bd = self.brick_dims;
        if (0..3).any(|a| cd[a].div_ceil(BRICK) != bd[a]) {
            return None;
        }
        let mut written = Vec::new();
        if changed.is_empty() {
            return Some(written);
        }
        // Bricks whose values (voxels o − 1 ..= o + BRICK + 1) or candidate cells read the box.
        let lo = changed.lo.map(|x| x.saturating_sub(BRICK + 1) / BRICK);
        let hi = [0, 1, 2].map(|a| (changed.hi[a] / BRICK + 1).min(bd[a]));
        let brick = |b: [usize; 3]| b[0] + bd[0] * (b[1] + bd[1] * b[2]);
        let mut fresh_bits = std::collections::HashMap::new();
        for bz in lo[2]..hi[2] {
            for by in lo[1]..hi[1] {
                for bx in lo[0]..hi[0] {
                    let o = [bx * BRICK, by * BRICK, bz * BRICK];
                    fresh_bits.insert(brick([bx, by, bz]), candidate_bits(field, o, cd));
                }
            }
        }
        let none = [0u32; BRICK_BITS_WORDS];
        let bits_of = |b: usize| -> [u32; BRICK_BITS_WORDS] {
            if let Some(bits) = fresh_bits.get(&b) {
                return *bits;
            }
            let t = self.table[b];
            if t & EMPTY != 0 {
                return none;
            }
            let s = t as usize * BRICK_BITS_WORDS;
            std::array::from_fn(|w| self.cells[s + w])
        };
        // Whether each brick within one of the range is stored: a candidate cell lies within
        // one cell of it, so the candidates within one more brick decide.
        let near_lo = lo.map(|x| x.saturating_sub(1));
        let near_hi = [0, 1, 2].map(|a| (hi[a] + 1).min(bd[a]));
        let nd = [0, 1, 2].map(|a| near_hi[a] - near_lo[a]);
        let local = |b: [usize; 3]| -> Option<usize> {
            (0..3)
                .all(|a| b[a] >= near_lo[a] && b[a] < near_hi[a])
                .then(|| {
                    (b[0] - near_lo[0])
                        + nd[0] * ((b[1] - near_lo[1]) + nd[1] * (b[2] - near_lo[2]))
                })
        };
        let mut near = vec![false; nd[0] * nd[1] * nd[2]];
        for bz in near_lo[2].saturating_sub(1)..(near_hi[2] + 1).min(bd[2]) {
            for by in near_lo[1].saturating_sub(1)..(near_hi[1] + 1).min(bd[1]) {
                for bx in near_lo[0].saturating_sub(1)..(near_hi[0] + 1).min(bd[0]) {
                    let bits = bits_of(brick([bx, by, bz]));
                    if bits != none {
                        for_each_near([bx, by, bz], &bits, bd, |n| {
                            if let Some(l) = local(n) {
                                near[l] = true;
                            }
                        });
                    }
                }
            }
        }
        let mut stored_now = Vec::with_capacity(near.len());
        for bz in near_lo[2]..near_hi[2] {
            for by in near_lo[1]..near_hi[1] {
                for bx in near_lo[0]..near_hi[0] {
                    let b = [bx, by, bz];
                    stored_now.push((b, local(b).is_some_and(|l| near[l])));
                }
            }
        }
        // Rewrite the bricks that read the box and store the ones that became near (in a
        // freed slot, or a new one); the ones no longer near are marked empty and their slots
        // freed.
        let in_box = |b: [usize; 3]| (0..3).all(|a| b[a] >= lo[a] && b[a] < hi[a]);
        let mut set_changed = false;
        for (b3, near) in stored_now {
            let b = brick(b3);
            let origin = b3.map(|x| x * BRICK);
            let t = self.table[b];
            let was = t & EMPTY == 0;
            if !near {
                if was {
                    self.free.push(t);
                    set_changed = true;
                }
                if was || in_box(b3) {
                    let inside = field.get(origin[0], origin[1], origin[2]) <= 0.0;
                    self.table[b] = EMPTY | if inside { INSIDE } else { 0 } | (t & DISTANCE_MASK);
                }
                continue;
            }
            if was && !in_box(b3) {
                continue;
            }
            let slot = if was {
                t as usize
            } else {
                set_changed = true;
                match self.free.pop() {
                    Some(s) => s as usize,
                    None => {
                        let s = self.slots();
                        self.values.resize((s + 1) * BRICK_WORDS, 0);
                        self.cells.resize((s + 1) * BRICK_BITS_WORDS, 0);
                        s
                    }
                }
            };
            self.table[b] = slot as u32;
            written.push(slot);
            brick_values(
                field,
                origin,
                &mut self.values[slot * BRICK_WORDS..][..BRICK_WORDS],
            );
            // A brick outside the box had no candidate cells of its own (or it was stored).
            let bits = fresh_bits.get(&b).copied().unwrap_or(none);
            self.cells[slot * BRICK_BITS_WORDS..][..BRICK_BITS_WORDS].copy_from_slice(&bits);
        }
        if set_changed {
            // The empty bricks' distances to the nearest stored one.
            let stored: Vec<bool> = self.table.iter().map(|&t| t & EMPTY == 0).collect();
            for (t, d) in self.table.iter_mut().zip(chessboard_distance(&stored, bd)) {
                if *t & EMPTY != 0 {
                    *t = (*t & !DISTANCE_MASK) | d.min(DISTANCE_MASK);
                }
            }
        }
        written.sort_unstable();
        written.dedup();
        Some(written)
    }

    /// Whether two layouts describe the same bricks: the same table flags and distances, and
    /// every stored brick the same values and candidate bits (in whatever slot).
    pub fn same_bricks(&self, other: &BrickLayout) -> bool {
        if self.brick_dims != other.brick_dims {
            return false;
        }
        self.table.iter().zip(&other.table).all(|(&a, &b)| {
            if (a & EMPTY != 0) || (b & EMPTY != 0) {
                return a == b;
            }
            let (a, b) = (a as usize, b as usize);
            self.values[a * BRICK_WORDS..][..BRICK_WORDS]
                == other.values[b * BRICK_WORDS..][..BRICK_WORDS]
                && self.cells[a * BRICK_BITS_WORDS..][..BRICK_BITS_WORDS]
                    == other.cells[b * BRICK_BITS_WORDS..][..BRICK_BITS_WORDS]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;
    use crate::volume::Mask;
    use glam::{DMat4, DVec3};

    /// The ball of radius `r` about `c` with the box `b` (mask voxels) set to `fill`.
    fn edited_ball(c: DVec3, r: f64, b: Option<(VoxelBox, bool)>) -> Mask {
        Mask::from_fn([48, 44, 40], DMat4::IDENTITY, |i, j, k| {
            if let Some((b, fill)) = b {
                if b.contains([i, j, k]) {
                    return fill;
                }
            }
            (DVec3::new(i as f64, j as f64, k as f64) - c).length() <= r
        })
    }

    #[test]
    fn an_updated_layout_equals_a_new_one() {
        use crate::field::{pad_mask, PAD};
        use crate::progress::NoProgress;
        let c = DVec3::new(23.4, 21.7, 19.2);
        let cases = [
            // A dent in the surface: the same bricks stay stored.
            (
                VoxelBox {
                    lo: [30, 18, 16],
                    hi: [36, 25, 23],
                },
                false,
                true,
            ),
            // An island far from the ball: new bricks.
            (
                VoxelBox {
                    lo: [40, 36, 32],
                    hi: [44, 40, 36],
                },
                true,
                false,
            ),
            // A bite out of the ball: bricks emptied.
            (
                VoxelBox {
                    lo: [22, 0, 0],
                    hi: [48, 44, 40],
                },
                false,
                false,
            ),
        ];
        for kind in [FieldKind::default(), FieldKind::Binary] {
            for (edit, fill, same_bricks) in cases {
                let mut field = Field::from_mask(&edited_ball(c, 11.0, None), kind);
                let mut layout = BrickLayout::new(&field);
                let before = layout.clone();
                let changed = VoxelBox {
                    lo: edit.lo.map(|x| x + PAD),
                    hi: edit.hi.map(|x| x + PAD),
                };
                let padded = pad_mask(&edited_ball(c, 11.0, Some((edit, fill))), PAD);
                let moved = field
                    .update_region(&padded, changed, &NoProgress)
                    .expect("no cancel");
                let fresh = BrickLayout::new(&field);
                let written = layout.update(&field, &moved).expect("same grid");
                assert!(layout.same_bricks(&fresh), "{kind:?} {edit:?}");
                // The table and the written slots are all that changed: a copy of the layout
                // before (the device's) brought up to date with them is the updated layout.
                let mut device = before.clone();
                device.table.clone_from(&layout.table);
                device.values.resize(layout.values.len(), 0);
                device.cells.resize(layout.cells.len(), 0);
                for &s in &written {
                    let (v, c) = (
                        s * BRICK_WORDS..(s + 1) * BRICK_WORDS,
                        s * BRICK_BITS_WORDS..(s + 1) * BRICK_BITS_WORDS,
                    );
                    device.values[v.clone()].copy_from_slice(&layout.values[v]);
                    device.cells[c.clone()].copy_from_slice(&layout.cells[c]);
                }
                assert_eq!(device.values, layout.values, "{kind:?} {edit:?}");
                assert_eq!(device.cells, layout.cells, "{kind:?} {edit:?}");
                assert!(!before.same_bricks(&fresh), "the edit changes the bricks");
                // The set of stored bricks changed, or not, as the case says.
                let stored = |l: &BrickLayout| -> Vec<bool> {
                    l.table.iter().map(|&t| t & EMPTY == 0).collect()
                };
                assert_eq!(
                    stored(&before) == stored(&fresh),
                    same_bricks,
                    "{kind:?} {edit:?}"
                );
                if same_bricks {
                    assert_eq!(layout.table, fresh.table);
                    assert_eq!(layout.values, fresh.values);
                }
                // The slots freed by the bite are used again by the island.
                if edit.lo[0] == 22 {
                    assert!(!layout.free.is_empty());
                    let padded = pad_mask(&edited_ball(c, 11.0, None), PAD);
                    field
                        .update_region(&padded, changed, &NoProgress)
                        .expect("no cancel");
                    let slots = layout.slots();
                    assert!(layout.update(&field, &moved).is_some());
                    assert!(layout.same_bricks(&BrickLayout::new(&field)));
                    assert_eq!(layout.slots(), slots, "the freed slots are reused");
                }
            }
        }
    }
}
