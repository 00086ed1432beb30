//! The field as the GPU reads it: sparse bricks (NanoVDB-like). The grid of cells is cut into
//! bricks of `BRICK³` cells; only bricks near a candidate cell (corner signs differ) are stored,
//! each with the `APRON³` voxel values its cells' 4×4×4 stencils read (voxels −1 ..= BRICK+1,
//! clamped at the grid border) as 16-bit floats, plus one candidate bit per cell. Every other
//! brick is marked uniformly outside or inside, and traversal skips it whole. The derivatives are not stored:
//! the Hermite interpolant with central differences is the Catmull–Rom spline of the stencil,
//! which the shader evaluates directly (see `interp::ray_poly`).

use super::edit::VoxelBox;
use super::{Field, FieldLabels};
use crate::progress::{check, Cancelled, NoProgress, Progress};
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

/// The candidate bits (cell `x + 8(y + 8z)`) of the brick with cell origin `o`.
fn candidate_bits(field: &Field, o: [usize; 3], cd: [usize; 3]) -> [u32; BRICK_BITS_WORDS] {
    let mut bits = [0u32; BRICK_BITS_WORDS];
    for lz in 0..BRICK.min(cd[2] - o[2]) {
        for ly in 0..BRICK.min(cd[1] - o[1]) {
            for lx in 0..BRICK.min(cd[0] - o[0]) {
                if field.is_candidate_cell(o[0] + lx, o[1] + ly, o[2] + lz) {
                    let n = lx + BRICK * (ly + BRICK * lz);
                    bits[n / 32] |= 1 << (n % 32);
                }
            }
        }
    }
    bits
}

/// The stored values of the brick with cell origin `origin` (its apron, clamped at the grid's
/// border), rows packed as [`ROW_WORDS`] words.
fn brick_values(field: &Field, origin: [usize; 3], vals: &mut [u32]) {
    for qz in 0..APRON {
        for qy in 0..APRON {
            let mut row = [0.0f64; APRON];
            for (qx, v) in row.iter_mut().enumerate() {
                *v = field.get_clamped(
                    (origin[0] + qx) as isize - 1,
                    (origin[1] + qy) as isize - 1,
                    (origin[2] + qz) as isize - 1,
                );
            }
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
                            out.push((bx + bd[0] * (by + bd[1] * bz), bits));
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
            let bc = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])];
            let reach = neighbour_reach(bits);
            for dz in 0..3 {
                for dy in 0..3 {
                    for dx in 0..3 {
                        if reach & (1 << (dx + 3 * (dy + 3 * dz))) == 0 {
                            continue;
                        }
                        let nbc = [bc[0] + dx, bc[1] + dy, bc[2] + dz];
                        if nbc.contains(&0) || (0..3).any(|a| nbc[a] > bd[a]) {
                            continue;
                        }
                        near[(nbc[0] - 1) + bd[0] * ((nbc[1] - 1) + bd[1] * (nbc[2] - 1))] = true;
                    }
                }
            }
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

    /// Bring the layout of `field` up to date after its values changed inside `changed`
    /// (field voxels; a live edit): the bricks that read those voxels get their values and
    /// candidate bits again, bricks that became near the surface are stored (in freed slots
    /// first), bricks that no longer are are emptied, and the empty bricks' distances are
    /// recomputed when the set changed. The result describes the same bricks as a new layout
    /// of the field ([`BrickLayout::same_bricks`], tested). Returns false, changing nothing,
    /// when the grid of bricks differs.
    pub fn update(&mut self, field: &Field, changed: &VoxelBox) -> bool {
        let cd = field.cell_dims();
        let bd = self.brick_dims;
        if (0..3).any(|a| cd[a].div_ceil(BRICK) != bd[a]) {
            return false;
        }
        if changed.is_empty() {
            return true;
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
        // one cell of it.
        let near_lo = lo.map(|x| x.saturating_sub(1));
        let near_hi = [0, 1, 2].map(|a| (hi[a] + 1).min(bd[a]));
        let mut stored_now = Vec::new();
        for bz in near_lo[2]..near_hi[2] {
            for by in near_lo[1]..near_hi[1] {
                for bx in near_lo[0]..near_hi[0] {
                    let mut near = false;
                    for dz in 0..3 {
                        for dy in 0..3 {
                            for dx in 0..3 {
                                let n = [bx + dx, by + dy, bz + dz];
                                if n.contains(&0) || (0..3).any(|a| n[a] > bd[a]) {
                                    continue;
                                }
                                let n = [n[0] - 1, n[1] - 1, n[2] - 1];
                                // The offset from the neighbour towards this brick.
                                let back = (2 - dx) + 3 * ((2 - dy) + 3 * (2 - dz));
                                let bits = bits_of(brick(n));
                                if bits != none && neighbour_reach(&bits) & (1 << back) != 0 {
                                    near = true;
                                }
                            }
                        }
                    }
                    stored_now.push(([bx, by, bz], near));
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
        true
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
        let bits: u32 = if labels.map.label_count() <= 255 {
            8
        } else {
            16
        };
        let words_per_slot = (APRON_VOXELS * bits as usize).div_ceil(32);
        let bd = layout.brick_dims;
        let mut origins = vec![[0i64; 3]; layout.slots()];
        for (b, &t) in layout.table.iter().enumerate() {
            if t & EMPTY == 0 {
                origins[t as usize] = [
                    ((b % bd[0]) * BRICK) as i64,
                    (((b / bd[0]) % bd[1]) * BRICK) as i64,
                    ((b / (bd[0] * bd[1])) * BRICK) as i64,
                ];
            }
        }
        let mut words = vec![0u32; words_per_slot * layout.slots()];
        let per_word = 32 / bits as usize;
        words
            .par_chunks_mut(words_per_slot)
            .zip(origins.par_iter())
            .for_each(|(out, o)| {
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
            });
        LabelBricks {
            bits,
            words_per_slot,
            words,
        }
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
        let wgsl = include_str!("../../shaders/common.wgsl");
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
                assert!(layout.update(&field, &moved));
                assert!(layout.same_bricks(&fresh), "{kind:?} {edit:?}");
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
                    assert!(layout.update(&field, &moved));
                    assert!(layout.same_bricks(&BrickLayout::new(&field)));
                    assert_eq!(layout.slots(), slots, "the freed slots are reused");
                }
            }
        }
    }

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
            let mut lb = LabelBricks::new(&layout, &labels);
            if wide {
                // The 16-bit packing, from the same indices.
                let mut l16 = labels.clone();
                l16.map.values.resize(300, 0);
                l16.colours.resize(300, [0.0; 3]);
                lb = LabelBricks::new(&layout, &l16);
                assert_eq!((lb.bits, lb.words_per_slot), (16, 666));
            } else {
                assert_eq!((lb.bits, lb.words_per_slot), (8, 333));
            }
            assert_eq!(lb.words.len(), lb.words_per_slot * layout.slots());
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
