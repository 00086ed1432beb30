//! The field as the GPU reads it: sparse bricks (NanoVDB-like). The grid of cells is cut into
//! bricks of `BRICK³` cells; only bricks near a candidate cell (corner signs differ) are stored,
//! each with the `APRON³` voxel values its cells' 4×4×4 stencils read (voxels −1 ..= BRICK+1,
//! clamped at the grid border) as 16-bit floats, plus one candidate bit per cell. Every other
//! brick is marked uniformly outside or inside, and traversal skips it whole. The derivatives are not stored:
//! the Hermite interpolant with central differences is the Catmull–Rom spline of the stencil,
//! which the shader evaluates directly (see `interp::ray_poly`).

use super::share::BrickShare;
use super::{Field, FieldLabels};

mod label_bricks;
mod update;
use crate::progress::{check, Cancelled, NoProgress, Progress};
pub use label_bricks::LabelBricks;
use rayon::prelude::*;

pub const BRICK: usize = 8;
pub const APRON: usize = BRICK + 3;
/// Words (u32, two f16 values each) of one stored x row of the apron: two 16-byte halves, the
/// first holding values 0..=7 and the second values 4..=11 (value 11, past the apron, repeats
/// value 10). Any 4-sample stencil row (values l..l+3, l = 0..=7) lies inside one half, so the
/// shader reads it with a single `vec4<u32>` load: lavapipe pays per load instruction, not per
/// component.
pub const ROW_WORDS: usize = 8;
/// Stored words per brick.
pub const BRICK_WORDS: usize = ROW_WORDS * APRON * APRON;
/// Voxels of a brick's apron (the labels are stored without row padding).
pub const APRON_VOXELS: usize = APRON * APRON * APRON;
pub const BRICK_BITS_WORDS: usize = BRICK * BRICK * BRICK / 32;
/// A brick-table entry with this bit is not stored: uniformly outside, or inside with [`INSIDE`].
/// Its low 8 bits hold the chessboard distance (in bricks, ≤ 255) to the nearest stored brick, so
/// traversal can skip the whole empty cube around it at once.
pub const EMPTY: u32 = 0x8000_0000;
pub const INSIDE: u32 = 0x4000_0000;
pub const DISTANCE_MASK: u32 = 0xff;

/// The candidate bits (cell `x + 8(y + 8z)`) of the brick with cell origin `o`
/// ([`super::candidates::candidate_bits`]: a brick is a block of cells), as 32-bit words.
fn candidate_bits(field: &Field, o: [usize; 3], cd: [usize; 3]) -> [u32; BRICK_BITS_WORDS] {
    const _: () = assert!(BRICK == super::blocks::BLOCK);
    let hi: [usize; 3] = std::array::from_fn(|a| (o[a] + BRICK).min(cd[a]));
    let bits = super::candidates::candidate_bits(field, o, hi);
    std::array::from_fn(|w| (bits[w / 2] >> (32 * (w % 2))) as u32)
}

/// The candidate bits of a brick stored without candidates.
const NO_CANDIDATES: [u32; BRICK_BITS_WORDS] = [0; BRICK_BITS_WORDS];

/// Call `mark` with every brick (of a grid of `bd` bricks) that a candidate cell of brick `bc`
/// (its candidate bits `bits`) lies within one cell of: the bricks stored because of it.
fn for_each_near(
    bc: [usize; 3],
    bits: &[u32; BRICK_BITS_WORDS],
    bd: [usize; 3],
    mut mark: impl FnMut([usize; 3]),
) {
    let reach = neighbour_reach(bits);
    for dz in 0..3 {
        for dy in 0..3 {
            for dx in 0..3 {
                if reach & (1 << (dx + 3 * (dy + 3 * dz))) == 0 {
                    continue;
                }
                let n = [bc[0] + dx, bc[1] + dy, bc[2] + dz];
                if n.contains(&0) || (0..3).any(|a| n[a] > bd[a]) {
                    continue;
                }
                mark([n[0] - 1, n[1] - 1, n[2] - 1]);
            }
        }
    }
}

/// The stored values of the brick with cell origin `origin` (its apron, clamped at the grid's
/// border), rows packed as [`ROW_WORDS`] words.
fn brick_values(field: &Field, origin: [usize; 3], vals: &mut [u32]) {
    let dims = field.dims;
    let clamp = |v: usize, a: usize| v.saturating_sub(1).min(dims[a] - 1);
    // The apron's x range within the grid, read a row at a time; beyond it the border value.
    let x0 = clamp(origin[0], 0);
    let x1 = (origin[0] + APRON - 1).min(dims[0]);
    let mut read = [0.0f32; APRON];
    for qz in 0..APRON {
        for qy in 0..APRON {
            let (j, k) = (clamp(origin[1] + qy, 1), clamp(origin[2] + qz, 2));
            field.values.read_row(j, k, x0..x1, &mut read[..x1 - x0]);
            let row: [f64; APRON] =
                std::array::from_fn(|qx| f64::from(read[clamp(origin[0] + qx, 0) - x0]));
            let start = ROW_WORDS * (qy + APRON * qz);
            vals[start..start + ROW_WORDS].copy_from_slice(&pack_row(&row));
        }
    }
}

/// The bricks around one (bit `dx + 3(dy + 3dz)` for the offset `d − 1`) that one of its
/// candidate cells lies within one cell of.
fn neighbour_reach(bits: &[u32; BRICK_BITS_WORDS]) -> u32 {
    let mut reach = 0u32;
    for n in 0..BRICK * BRICK * BRICK {
        if bits[n / 32] & (1 << (n % 32)) == 0 {
            continue;
        }
        let l = [n % BRICK, (n / BRICK) % BRICK, n / (BRICK * BRICK)];
        let span = |x: usize| {
            let lo = if x == 0 { 0 } else { 1 };
            let hi = if x == BRICK - 1 { 2 } else { 1 };
            lo..=hi
        };
        for dz in span(l[2]) {
            for dy in span(l[1]) {
                for dx in span(l[0]) {
                    reach |= 1 << (dx + 3 * (dy + 3 * dz));
                }
            }
        }
    }
    reach
}

#[derive(Debug, Clone)]
pub struct BrickLayout {
    pub brick_dims: [usize; 3],
    /// Per brick (x fastest): slot index, or [`EMPTY`] (| [`INSIDE`]) | distance.
    pub table: Vec<u32>,
    /// Per slot: `BRICK_WORDS` words, rows of [`ROW_WORDS`] (see there), y then z; each word
    /// two IEEE half floats, the lower-indexed value in the low 16 bits (WGSL's
    /// `unpack2x16float`).
    pub values: Vec<u32>,
    /// Per slot: `BRICK_BITS_WORDS` words of candidate bits, cell `x + 8(y + 8z)`.
    pub cells: Vec<u32>,
    /// Slots no brick uses since a live edit emptied their bricks ([`BrickLayout::update`]),
    /// reused first.
    pub free: Vec<u32>,
}

impl BrickLayout {
    pub fn new(field: &Field) -> BrickLayout {
        match BrickLayout::new_with(field, &NoProgress) {
            Ok(l) => l,
            Err(Cancelled) => unreachable!("NoProgress never cancels"),
        }
    }

    /// [`BrickLayout::new`] with progress and cancellation; every step runs in parallel
    /// (cells by z-slab, bricks, slots).
    pub fn new_with(field: &Field, p: &dyn Progress) -> Result<BrickLayout, Cancelled> {
        BrickLayout::new_in(field, None, p)
    }

    /// [`BrickLayout::new_with`] with only the cells of `share` as candidates (all with
    /// `None`): the bricks stored are those near them, and the bricks on the grid's border
    /// that the surface crosses, without candidates. (A ray from an eye outside the grid
    /// starts on its border and reads there which side it starts on; a brick not stored
    /// has one side for all of it.)
    pub fn new_in(
        field: &Field,
        share: Option<&BrickShare>,
        p: &dyn Progress,
    ) -> Result<BrickLayout, Cancelled> {
        let cd = field.cell_dims();
        let bd = [
            cd[0].div_ceil(BRICK),
            cd[1].div_ceil(BRICK),
            cd[2].div_ceil(BRICK),
        ];
        let nb = bd[0] * bd[1] * bd[2];
        p.stage("brick layout: candidate cells", bd[2] as u64);
        // Per brick, the candidate bits of its cells; only where a field block around it
        // holds values of its own (elsewhere every corner holds one block constant, and
        // neighbouring constants share their sign: no cell is a candidate).
        let layers: Vec<Vec<(usize, [u32; BRICK_BITS_WORDS])>> = (0..bd[2])
            .into_par_iter()
            .map(|bz| {
                check(p)?;
                let mut out = Vec::new();
                for by in 0..bd[1] {
                    for bx in 0..bd[0] {
                        let owned = share.is_none_or(|s| s.holds([bx, by, bz]));
                        let border = [bx, by, bz]
                            .iter()
                            .zip(bd)
                            .any(|(&c, n)| c == 0 || c + 1 == n);
                        if !owned && !border {
                            continue;
                        }
                        let o = [bx * BRICK, by * BRICK, bz * BRICK];
                        let values_near = (0..3).all(|a| o[a] < cd[a])
                            && field.values.stores_any(
                                o.map(|x| x.saturating_sub(1)),
                                o.map(|x| x + BRICK + 1),
                            );
                        if !values_near {
                            continue;
                        }
                        let bits = candidate_bits(field, o, cd);
                        if bits.iter().any(|&w| w != 0) {
                            let b = bx + bd[0] * (by + bd[1] * bz);
                            out.push((b, if owned { bits } else { NO_CANDIDATES }));
                        }
                    }
                }
                p.advance(1);
                Ok(out)
            })
            .collect::<Result<_, Cancelled>>()?;
        let candidates: Vec<(usize, [u32; BRICK_BITS_WORDS])> = layers.concat();
        // A brick is stored when a candidate cell lies within one cell of its cells (so a hit
        // point that rounds into a neighbouring cell still finds its stencil).
        check(p)?;
        let mut near = vec![false; nb];
        let mut bits_of = vec![u32::MAX; nb];
        for (n, (b, bits)) in candidates.iter().enumerate() {
            bits_of[*b] = n as u32;
            near[*b] = true;
            let bc = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])];
            for_each_near(bc, bits, bd, |n| {
                near[n[0] + bd[0] * (n[1] + bd[1] * n[2])] = true;
            });
        }
        let mut table = vec![EMPTY; nb];
        let mut origins = Vec::new();
        for (b, t) in table.iter_mut().enumerate() {
            let origin = [
                (b % bd[0]) * BRICK,
                ((b / bd[0]) % bd[1]) * BRICK,
                (b / (bd[0] * bd[1])) * BRICK,
            ];
            if near[b] {
                *t = origins.len() as u32;
                origins.push(origin);
            } else if field.get(origin[0], origin[1], origin[2]) <= 0.0 {
                *t = EMPTY | INSIDE;
            }
        }
        let slots = origins.len();
        p.stage("brick layout: bricks", slots as u64);
        let mut values = vec![0u32; slots * BRICK_WORDS];
        let mut cells = vec![0u32; slots * BRICK_BITS_WORDS];
        values
            .par_chunks_mut(BRICK_WORDS)
            .zip(cells.par_chunks_mut(BRICK_BITS_WORDS))
            .zip(origins.par_iter())
            .try_for_each(|((vals, bits), origin)| {
                check(p)?;
                brick_values(field, *origin, vals);
                let b =
                    origin[0] / BRICK + bd[0] * (origin[1] / BRICK + bd[1] * (origin[2] / BRICK));
                if let Some(c) = candidates.get(bits_of[b] as usize) {
                    bits.copy_from_slice(&c.1);
                }
                p.advance(1);
                Ok(())
            })?;
        let dist = chessboard_distance(&near, bd);
        for (t, d) in table.iter_mut().zip(dist) {
            if *t & EMPTY != 0 {
                *t |= d.min(DISTANCE_MASK);
            }
        }
        Ok(BrickLayout {
            brick_dims: bd,
            table,
            values,
            cells,
            free: Vec::new(),
        })
    }

    pub fn slots(&self) -> usize {
        self.values.len() / BRICK_WORDS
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
        if slot & EMPTY != 0 {
            return None;
        }
        let l = [c[0] % BRICK, c[1] % BRICK, c[2] % BRICK];
        let mut s = [0.0; 64];
        // The half of the row that holds values l.x ..= l.x + 3, as the shader picks it.
        let half = if l[0] > 4 { 1 } else { 0 };
        let first = l[0] - 4 * half;
        for k in 0..4 {
            for j in 0..4 {
                let row =
                    slot as usize * BRICK_WORDS + ROW_WORDS * ((l[1] + j) + APRON * (l[2] + k));
                let words = &self.values[row + 4 * half..row + 4 * half + 4];
                for i in 0..4 {
                    s[i + 4 * j + 16 * k] = half_value(words, first + i);
                }
            }
        }
        Some(s)
    }
}

/// The f32 → f16 rounding of the stored values (round to nearest even, as the GPU's
/// `unpack2x16float` reads them back exactly).
pub fn to_half(v: f64) -> half::f16 {
    half::f16::from_f64(v)
}

fn pack_pair(a: f64, b: f64) -> u32 {
    to_half(a).to_bits() as u32 | (to_half(b).to_bits() as u32) << 16
}

/// One apron row as stored: words 0..4 hold values 0..=7, words 4..8 values 4..=11 (value 11
/// repeats value 10).
fn pack_row(row: &[f64; APRON]) -> [u32; ROW_WORDS] {
    let v = |i: usize| row[i.min(APRON - 1)];
    let mut w = [0u32; ROW_WORDS];
    for (h, first) in [(0, 0), (1, 4)] {
        for k in 0..4 {
            w[4 * h + k] = pack_pair(v(first + 2 * k), v(first + 2 * k + 1));
        }
    }
    w
}

/// Value `i` (0..8) of the eight half floats in four words.
fn half_value(words: &[u32], i: usize) -> f64 {
    let bits = (words[i / 2] >> (16 * (i % 2))) as u16;
    half::f16::from_bits(bits).to_f64()
}

/// Chessboard distance (in bricks) from every brick to the nearest `true` one, by a forward and a
/// backward raster sweep over the 26-neighbourhood (exact for this metric).
pub fn chessboard_distance(occupied: &[bool], dims: [usize; 3]) -> Vec<u32> {
    let far = u32::MAX / 2;
    let mut d: Vec<u32> = occupied.iter().map(|&o| if o { 0 } else { far }).collect();
    let idx = |i: i64, j: i64, k: i64| (i + dims[0] as i64 * (j + dims[1] as i64 * k)) as usize;
    let inb = |i: i64, j: i64, k: i64| {
        i >= 0 && j >= 0 && k >= 0 && i < dims[0] as i64 && j < dims[1] as i64 && k < dims[2] as i64
    };
    for pass in 0..2 {
        let sweep: Vec<i64> = (0..(dims[0] * dims[1] * dims[2]) as i64).collect();
        let order: Box<dyn Iterator<Item = &i64>> = if pass == 0 {
            Box::new(sweep.iter())
        } else {
            Box::new(sweep.iter().rev())
        };
        for &n in order {
            let (i, j, k) = (
                n % dims[0] as i64,
                (n / dims[0] as i64) % dims[1] as i64,
                n / (dims[0] * dims[1]) as i64,
            );
            let mut best = d[n as usize];
            for dk in -1..=1 {
                for dj in -1..=1 {
                    for di in -1..=1 {
                        // Only neighbours already swept in this direction.
                        let before = (dk, dj, di) < (0, 0, 0);
                        if (pass == 0) != before || (di, dj, dk) == (0, 0, 0) {
                            continue;
                        }
                        if inb(i + di, j + dj, k + dk) {
                            best = best.min(d[idx(i + di, j + dj, k + dk)] + 1);
                        }
                    }
                }
            }
            d[n as usize] = best;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shader_constants_match() {
        let wgsl = include_str!("../../../shaders/common.wgsl");
        for (name, value) in [
            ("BRICK", BRICK),
            ("APRON", APRON),
            ("ROW_WORDS", ROW_WORDS),
            ("BRICK_WORDS", BRICK_WORDS),
            ("APRON_VOXELS", APRON_VOXELS),
            ("BRICK_BITS_WORDS", BRICK_BITS_WORDS),
        ] {
            assert!(
                wgsl.contains(&format!("const {name}: u32 = {value}u;")),
                "{name} = {value} in common.wgsl"
            );
        }
        assert!(wgsl.contains(&format!("const EMPTY: u32 = 0x{EMPTY:08x}u;")));
        assert!(wgsl.contains(&format!("const INSIDE: u32 = 0x{INSIDE:08x}u;")));
    }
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
                    let cand = f.is_candidate_cell(i, j, k);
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
                            assert_eq!(got, to_half(want).to_f64());
                            // Half precision: 11 significant bits.
                            assert!((got - want).abs() <= want.abs() * 4.9e-4 + 6e-8);
                        }
                    }
                    if s.is_none() {
                        // An unstored brick is uniform and marked with its sign.
                        let b = [i / BRICK, j / BRICK, k / BRICK];
                        let t = layout.table
                            [b[0] + layout.brick_dims[0] * (b[1] + layout.brick_dims[1] * b[2])];
                        assert_eq!(t & INSIDE != 0, f.get(i, j, k) <= 0.0);
                    }
                }
            }
        }
        assert!(candidates > 100);
        // A brick is stored exactly when a candidate cell lies within one cell of its cells,
        // and its bits are its cells' candidacy.
        let bd = layout.brick_dims;
        for b in 0..layout.table.len() {
            let bc = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])];
            let lo: [usize; 3] = std::array::from_fn(|a| (bc[a] * BRICK).saturating_sub(1));
            let hi: [usize; 3] = std::array::from_fn(|a| (bc[a] * BRICK + BRICK).min(cd[a] - 1));
            let near = (lo[2]..=hi[2]).any(|k| {
                (lo[1]..=hi[1]).any(|j| (lo[0]..=hi[0]).any(|i| f.is_candidate_cell(i, j, k)))
            });
            let t = layout.table[b];
            assert_eq!(t & EMPTY == 0, near, "brick {bc:?}");
            if t & EMPTY != 0 {
                continue;
            }
            let bits = &layout.cells[t as usize * BRICK_BITS_WORDS..][..BRICK_BITS_WORDS];
            for n in 0..BRICK * BRICK * BRICK {
                let c = [
                    bc[0] * BRICK + n % BRICK,
                    bc[1] * BRICK + (n / BRICK) % BRICK,
                    bc[2] * BRICK + n / (BRICK * BRICK),
                ];
                let want = (0..3).all(|a| c[a] < cd[a]) && f.is_candidate_cell(c[0], c[1], c[2]);
                assert_eq!(bits[n / 32] & (1 << (n % 32)) != 0, want, "cell {c:?}");
            }
        }
        // Every empty brick's distance is the chessboard distance to the nearest stored one.
        let bd = layout.brick_dims;
        let stored: Vec<[i64; 3]> = (0..layout.table.len())
            .filter(|&b| layout.table[b] & EMPTY == 0)
            .map(|b| {
                [
                    (b % bd[0]) as i64,
                    ((b / bd[0]) % bd[1]) as i64,
                    (b / (bd[0] * bd[1])) as i64,
                ]
            })
            .collect();
        for (b, &t) in layout.table.iter().enumerate() {
            if t & EMPTY != 0 {
                let p = [
                    (b % bd[0]) as i64,
                    ((b / bd[0]) % bd[1]) as i64,
                    (b / (bd[0] * bd[1])) as i64,
                ];
                let want = stored
                    .iter()
                    .map(|q| (0..3).map(|a| (p[a] - q[a]).abs()).max().unwrap_or(0))
                    .min()
                    .unwrap_or(255);
                assert_eq!((t & DISTANCE_MASK) as i64, want.min(255));
            }
        }
        assert!(layout.slots() < layout.table.len());
    }
}
