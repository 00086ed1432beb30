//! The field as the GPU reads it: sparse bricks (NanoVDB-like). The grid of cells is cut into
//! bricks of `BRICK³` cells; only bricks near a candidate cell (corner signs differ) are stored,
//! each with the `APRON³` voxel values its cells' 4×4×4 stencils read (voxels −1 ..= BRICK+1,
//! clamped at the grid border), plus one candidate bit per cell. Every other brick is marked
//! uniformly outside or inside, and traversal skips it whole. The derivatives are not stored:
//! the Hermite interpolant with central differences is the Catmull–Rom spline of the stencil,
//! which the shader evaluates directly (see `interp::ray_poly`).

use super::Field;

pub const BRICK: usize = 8;
pub const APRON: usize = BRICK + 3;
pub const BRICK_VALUES: usize = APRON * APRON * APRON;
pub const BRICK_BITS_WORDS: usize = BRICK * BRICK * BRICK / 32;
pub const EMPTY_OUT: u32 = u32::MAX;
pub const EMPTY_IN: u32 = u32::MAX - 1;

#[derive(Debug, Clone)]
pub struct BrickLayout {
    pub brick_dims: [usize; 3],
    /// Per brick (x fastest): slot index, or [`EMPTY_OUT`] / [`EMPTY_IN`].
    pub table: Vec<u32>,
    /// Per slot: `BRICK_VALUES` values, x fastest.
    pub values: Vec<f32>,
    /// Per slot: `BRICK_BITS_WORDS` words of candidate bits, cell `x + 8(y + 8z)`.
    pub cells: Vec<u32>,
}

/// Is cell (i, j, k) a candidate: do its 8 corner values not all share one sign?
fn is_candidate(field: &Field, i: usize, j: usize, k: usize) -> bool {
    let mut pos = 0;
    for n in 0..8 {
        if field.get(i + (n & 1), j + ((n >> 1) & 1), k + (n >> 2)) > 0.0 {
            pos += 1;
        }
    }
    pos != 0 && pos != 8
}

impl BrickLayout {
    pub fn new(field: &Field) -> BrickLayout {
        let cd = field.cell_dims();
        let bd = [
            cd[0].div_ceil(BRICK),
            cd[1].div_ceil(BRICK),
            cd[2].div_ceil(BRICK),
        ];
        let nb = bd[0] * bd[1] * bd[2];
        // Which bricks hold a candidate cell within one cell of them (so a hit point that
        // rounds into a neighbouring cell still finds its stencil).
        let mut near = vec![false; nb];
        let mut any_cand = vec![false; cd[0] * cd[1] * cd[2]];
        for k in 0..cd[2] {
            for j in 0..cd[1] {
                for i in 0..cd[0] {
                    if !is_candidate(field, i, j, k) {
                        continue;
                    }
                    any_cand[i + cd[0] * (j + cd[1] * k)] = true;
                    for dk in -1i64..=1 {
                        for dj in -1i64..=1 {
                            for di in -1i64..=1 {
                                let c = [i as i64 + di, j as i64 + dj, k as i64 + dk];
                                if (0..3).all(|a| c[a] >= 0 && c[a] < cd[a] as i64) {
                                    let b = [
                                        c[0] as usize / BRICK,
                                        c[1] as usize / BRICK,
                                        c[2] as usize / BRICK,
                                    ];
                                    near[b[0] + bd[0] * (b[1] + bd[1] * b[2])] = true;
                                }
                            }
                        }
                    }
                }
            }
        }
        let slots = near.iter().filter(|&&b| b).count();
        let mut table = vec![EMPTY_OUT; nb];
        let mut values = Vec::with_capacity(slots * BRICK_VALUES);
        let mut cells = Vec::with_capacity(slots * BRICK_BITS_WORDS);
        for bk in 0..bd[2] {
            for bj in 0..bd[1] {
                for bi in 0..bd[0] {
                    let b = bi + bd[0] * (bj + bd[1] * bk);
                    let origin = [bi * BRICK, bj * BRICK, bk * BRICK];
                    if !near[b] {
                        let inside = field.get(origin[0], origin[1], origin[2]) <= 0.0;
                        table[b] = if inside { EMPTY_IN } else { EMPTY_OUT };
                        continue;
                    }
                    table[b] = (values.len() / BRICK_VALUES) as u32;
                    for qz in 0..APRON {
                        for qy in 0..APRON {
                            for qx in 0..APRON {
                                values.push(field.get_clamped(
                                    (origin[0] + qx) as isize - 1,
                                    (origin[1] + qy) as isize - 1,
                                    (origin[2] + qz) as isize - 1,
                                ) as f32);
                            }
                        }
                    }
                    let mut bits = [0u32; BRICK_BITS_WORDS];
                    for lz in 0..BRICK {
                        for ly in 0..BRICK {
                            for lx in 0..BRICK {
                                let c = [origin[0] + lx, origin[1] + ly, origin[2] + lz];
                                if c[0] < cd[0]
                                    && c[1] < cd[1]
                                    && c[2] < cd[2]
                                    && any_cand[c[0] + cd[0] * (c[1] + cd[1] * c[2])]
                                {
                                    let n = lx + BRICK * (ly + BRICK * lz);
                                    bits[n / 32] |= 1 << (n % 32);
                                }
                            }
                        }
                    }
                    cells.extend_from_slice(&bits);
                }
            }
        }
        BrickLayout {
            brick_dims: bd,
            table,
            values,
            cells,
        }
    }

    pub fn slots(&self) -> usize {
        self.values.len() / BRICK_VALUES
    }

    /// Bytes the GPU holds for the field.
    pub fn bytes(&self) -> usize {
        4 * (self.table.len() + self.values.len() + self.cells.len())
    }

    /// CPU twin of the shader's `cell_samples`: the 4×4×4 values around cell `c`
    /// (`s[i + 4j + 16k]` = voxel c + (i−1, j−1, k−1)), or `None` if its brick is not stored.
    pub fn cell_samples(&self, c: [usize; 3]) -> Option<[f64; 64]> {
        let b = [c[0] / BRICK, c[1] / BRICK, c[2] / BRICK];
        let slot = self.table[b[0] + self.brick_dims[0] * (b[1] + self.brick_dims[1] * b[2])];
        if slot >= EMPTY_IN {
            return None;
        }
        let l = [c[0] % BRICK, c[1] % BRICK, c[2] % BRICK];
        let mut s = [0.0; 64];
        for k in 0..4 {
            for j in 0..4 {
                for i in 0..4 {
                    let q = (l[0] + i) + APRON * ((l[1] + j) + APRON * (l[2] + k));
                    s[i + 4 * j + 16 * k] = self.values[slot as usize * BRICK_VALUES + q] as f64;
                }
            }
        }
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;
    use crate::volume::Mask;
    use glam::{DMat4, DVec3};

    #[test]
    fn stored_bricks_hold_every_candidate_cells_stencil() {
        let m = Mask::from_fn([30, 21, 17], DMat4::IDENTITY, |i, j, k| {
            (DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(14.3, 10.2, 8.6)).length() < 7.4
        });
        let f = Field::from_mask(&m, FieldKind::default());
        let layout = BrickLayout::new(&f);
        let cd = f.cell_dims();
        let mut candidates = 0;
        for k in 0..cd[2] {
            for j in 0..cd[1] {
                for i in 0..cd[0] {
                    let cand = is_candidate(&f, i, j, k);
                    let s = layout.cell_samples([i, j, k]);
                    if cand {
                        candidates += 1;
                        let s = s.expect("a candidate cell's brick is stored");
                        for (n, &got) in s.iter().enumerate() {
                            let want = f.get_clamped(
                                i as isize + (n % 4) as isize - 1,
                                j as isize + ((n / 4) % 4) as isize - 1,
                                k as isize + (n / 16) as isize - 1,
                            );
                            assert_eq!(got, want as f32 as f64);
                        }
                    }
                    if s.is_none() {
                        // An unstored brick is uniform and marked with its sign.
                        let b = [i / BRICK, j / BRICK, k / BRICK];
                        let t = layout.table
                            [b[0] + layout.brick_dims[0] * (b[1] + layout.brick_dims[1] * b[2])];
                        assert_eq!(t == EMPTY_IN, f.get(i, j, k) <= 0.0);
                    }
                }
            }
        }
        assert!(candidates > 100);
        assert!(layout.slots() < layout.table.len());
    }
}
