//! Cell traversal (SPEC §4): which cells can hold the surface, clipping a ray to the grid, and
//! the 3D DDA over cells (Amanatides & Woo) in field index space.

use crate::field::blocks::BLOCK;
use crate::field::candidates::{candidate_blocks, cell_block_dims, CELL_WORDS};
use crate::field::share::BrickShare;
use crate::field::Field;
use glam::DVec3;

/// Per-cell flag: can the surface pass through this cell ([`Field::is_candidate_cell`])? Kept
/// per block of [`BLOCK`]³ cells, as bits, only for the blocks that hold a candidate cell
/// (`field::candidates`). Memory and time grow with the surface, not with the grid.
#[derive(Debug, Clone)]
pub struct CellGrid {
    pub dims: [usize; 3],
    block_dims: [usize; 3],
    /// Per block of cells: its first word in `bits`, or [`NO_BITS`] when it holds no candidate.
    first: Vec<u32>,
    /// [`CELL_WORDS`] words of bits per block that holds a candidate (cell `i + 8 (j + 8 k)` of the
    /// block: bit `n % 64` of word `n / 64`).
    bits: Vec<u64>,
}

const NO_BITS: u32 = u32::MAX;

impl CellGrid {
    pub fn new(field: &Field) -> CellGrid {
        CellGrid::new_in(field, None)
    }

    /// The candidate cells of `field` within `share` (all with `None`).
    pub fn new_in(field: &Field, share: Option<&BrickShare>) -> CellGrid {
        let held = candidate_blocks(field, |cb| share.is_none_or(|s| s.holds(cb)));
        let bd = cell_block_dims(field);
        let mut first = vec![NO_BITS; bd[0] * bd[1] * bd[2]];
        let mut bits = Vec::with_capacity(held.len() * CELL_WORDS);
        for block in &held {
            first[block.index] =
                u32::try_from(bits.len()).expect("fewer than 2³² words of candidate bits");
            bits.extend_from_slice(&block.bits);
        }
        CellGrid {
            dims: field.cell_dims(),
            block_dims: bd,
            first,
            bits,
        }
    }

    #[inline]
    pub fn is_candidate(&self, c: [usize; 3]) -> bool {
        let bd = self.block_dims;
        let b = c[0] / BLOCK + bd[0] * (c[1] / BLOCK + bd[1] * (c[2] / BLOCK));
        match self.first[b] {
            NO_BITS => false,
            f => {
                let n = c[0] % BLOCK + BLOCK * (c[1] % BLOCK + BLOCK * (c[2] % BLOCK));
                self.bits[f as usize + n / 64] >> (n % 64) & 1 != 0
            }
        }
    }

    pub fn candidate_count(&self) -> usize {
        self.bits.iter().map(|w| w.count_ones() as usize).sum()
    }
}

/// The parameter interval `[t0, t1]` (t0 ≥ 0) where `origin + t·dir` lies in the box `[lo, hi]`.
pub fn clip_to_box(origin: DVec3, dir: DVec3, lo: DVec3, hi: DVec3) -> Option<(f64, f64)> {
    let mut t0: f64 = 0.0;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        if dir[a] == 0.0 {
            if origin[a] < lo[a] || origin[a] > hi[a] {
                return None;
            }
        } else {
            let inv = 1.0 / dir[a];
            let (mut ta, mut tb) = ((lo[a] - origin[a]) * inv, (hi[a] - origin[a]) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

/// The candidate cells of a [`CellGrid`] a ray segment passes, in order, with the parameter
/// interval inside each: a walk over the blocks that steps over those holding no candidate
/// whole, and over the cells of the others. Where rounding puts a block's first cell in the
/// block before, that cell comes again with an interval of (nearly) no length: harmless to a
/// search for the first root in each cell.
#[derive(Debug, Clone)]
pub struct CandidateWalk<'a> {
    grid: &'a CellGrid,
    origin: DVec3,
    dir: DVec3,
    blocks: CellWalk,
    cells: Option<CellWalk>,
}

impl<'a> CandidateWalk<'a> {
    pub fn new(
        grid: &'a CellGrid,
        origin: DVec3,
        dir: DVec3,
        t_start: f64,
        t_end: f64,
    ) -> CandidateWalk<'a> {
        let scale = 1.0 / BLOCK as f64;
        CandidateWalk {
            grid,
            origin,
            dir,
            blocks: CellWalk::new(origin * scale, dir * scale, t_start, t_end, grid.block_dims),
            cells: None,
        }
    }
}

impl Iterator for CandidateWalk<'_> {
    /// (cell, t_in, t_out)
    type Item = ([usize; 3], f64, f64);

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(cells) = &mut self.cells {
                for (c, t_in, t_out) in cells.by_ref() {
                    if self.grid.is_candidate(c) {
                        return Some((c, t_in, t_out));
                    }
                }
                self.cells = None;
            }
            let (b, t_in, t_out) = self.blocks.next()?;
            let bd = self.grid.block_dims;
            if self.grid.first[b[0] + bd[0] * (b[1] + bd[1] * b[2])] != NO_BITS {
                self.cells = Some(CellWalk::new(
                    self.origin,
                    self.dir,
                    t_in,
                    t_out,
                    self.grid.dims,
                ));
            }
        }
    }
}

/// Iterator over the cells a ray segment passes, with the parameter interval inside each.
#[derive(Debug, Clone)]
pub struct CellWalk {
    cell: [i64; 3],
    step: [i64; 3],
    t_max: [f64; 3],
    t_delta: [f64; 3],
    t: f64,
    t_end: f64,
    dims: [i64; 3],
}

impl CellWalk {
    /// Walk the cells of a grid with `cell_dims` cells from `t_start` to `t_end` along the ray.
    pub fn new(
        origin: DVec3,
        dir: DVec3,
        t_start: f64,
        t_end: f64,
        cell_dims: [usize; 3],
    ) -> CellWalk {
        let p = origin + dir * t_start;
        let dims = [
            cell_dims[0] as i64,
            cell_dims[1] as i64,
            cell_dims[2] as i64,
        ];
        let mut cell = [0i64; 3];
        let mut step = [0i64; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for a in 0..3 {
            cell[a] = (p[a].floor() as i64).clamp(0, dims[a] - 1);
            if dir[a] > 0.0 {
                step[a] = 1;
                t_delta[a] = 1.0 / dir[a];
                t_max[a] = t_start + ((cell[a] + 1) as f64 - p[a]) / dir[a];
            } else if dir[a] < 0.0 {
                step[a] = -1;
                t_delta[a] = -1.0 / dir[a];
                t_max[a] = t_start + (cell[a] as f64 - p[a]) / dir[a];
            }
        }
        CellWalk {
            cell,
            step,
            t_max,
            t_delta,
            t: t_start,
            t_end,
            dims,
        }
    }
}

impl Iterator for CellWalk {
    /// (cell, t_in, t_out)
    type Item = ([usize; 3], f64, f64);

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        if self.t >= self.t_end {
            return None;
        }
        if (0..3).any(|a| self.cell[a] < 0 || self.cell[a] >= self.dims[a]) {
            return None;
        }
        let a = if self.t_max[0] <= self.t_max[1] && self.t_max[0] <= self.t_max[2] {
            0
        } else if self.t_max[1] <= self.t_max[2] {
            1
        } else {
            2
        };
        let t_in = self.t;
        let t_out = self.t_max[a].min(self.t_end);
        let here = [
            self.cell[0] as usize,
            self.cell[1] as usize,
            self.cell[2] as usize,
        ];
        self.t = t_out;
        self.cell[a] += self.step[a];
        self.t_max[a] += self.t_delta[a];
        Some((here, t_in, t_out.max(t_in)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cell_grid_flags_exactly_the_candidate_cells() {
        use crate::field::FieldKind;
        use crate::volume::Mask;
        use glam::DMat4;
        // A ball, a plate one voxel thin, and a voxel alone; uneven dims (partial blocks).
        let mask = Mask::from_fn([37, 29, 23], DMat4::IDENTITY, |i, j, k| {
            let d = DVec3::new(i as f64 - 14.2, j as f64 - 13.7, k as f64 - 11.1).length();
            d < 8.5 || (i == 30 && j > 3 && k > 2) || [i, j, k] == [2, 25, 20]
        });
        let smooth = FieldKind::Smooth { margin: 0.03 };
        for kind in [FieldKind::default(), FieldKind::Binary, smooth] {
            let mut field = Field::from_mask(&mask, kind);
            // A value of the other sign in a block of one value (as an edit leaves it).
            field.values.set_at(1, 1, 1, -1.0);
            let grid = CellGrid::new(&field);
            let d = field.cell_dims();
            let mut count = 0;
            for k in 0..d[2] {
                for j in 0..d[1] {
                    for i in 0..d[0] {
                        let want = field.is_candidate_cell(i, j, k);
                        assert_eq!(grid.is_candidate([i, j, k]), want, "{kind:?} {i} {j} {k}");
                        count += usize::from(want);
                    }
                }
            }
            assert!(count > 100);
            assert_eq!(grid.candidate_count(), count);
        }
    }

    #[test]
    fn the_candidate_walk_meets_the_candidates_of_the_cell_walk() {
        use crate::field::FieldKind;
        use crate::volume::Mask;
        use glam::DMat4;
        let mask = Mask::from_fn([41, 37, 29], DMat4::IDENTITY, |i, j, k| {
            let d = DVec3::new(i as f64 - 20.2, j as f64 - 17.7, k as f64 - 13.1).length();
            (6.0..9.5).contains(&d) || [i, j, k] == [3, 30, 22]
        });
        let field = Field::from_mask(&mask, FieldKind::default());
        let grid = CellGrid::new(&field);
        let hi = DVec3::new(
            (field.dims[0] - 1) as f64,
            (field.dims[1] - 1) as f64,
            (field.dims[2] - 1) as f64,
        );
        let mut seen = 0;
        for n in 0..400 {
            let a = n as f64 * 0.731;
            let origin = DVec3::new(-10.0 + 3.0 * a.sin(), 18.0 + 9.0 * a.cos(), 15.0 + a % 7.0);
            let dir = DVec3::new(1.0, 0.3 * (a * 1.3).sin(), 0.25 * (a * 0.7).cos()).normalize();
            let Some((t0, t1)) = clip_to_box(origin, dir, DVec3::ZERO, hi) else {
                continue;
            };
            let want: Vec<[usize; 3]> = CellWalk::new(origin, dir, t0, t1, grid.dims)
                .filter(|&(c, t_in, t_out)| grid.is_candidate(c) && t_out > t_in)
                .map(|(c, _, _)| c)
                .collect();
            let mut got: Vec<[usize; 3]> = CandidateWalk::new(&grid, origin, dir, t0, t1)
                .filter(|&(_, t_in, t_out)| t_out > t_in + 1e-9)
                .map(|(c, _, _)| c)
                .collect();
            got.dedup();
            assert_eq!(got, want, "ray {n}");
            seen += want.len();
        }
        assert!(seen > 1000, "{seen} candidate cells on the rays");
    }

    #[test]
    fn axis_parallel_ray() {
        let cells: Vec<_> =
            CellWalk::new(DVec3::new(-1.0, 0.5, 0.5), DVec3::X, 1.0, 4.0, [3, 1, 1]).collect();
        assert_eq!(cells.len(), 3);
        assert_eq!(cells[0], ([0, 0, 0], 1.0, 2.0));
        assert_eq!(cells[2], ([2, 0, 0], 3.0, 4.0));
    }

    #[test]
    fn diagonal_ray_visits_connected_cells() {
        let o = DVec3::new(0.1, 0.2, 0.3);
        let d = DVec3::new(1.0, 0.7, 0.3).normalize();
        let (t0, t1) = clip_to_box(o, d, DVec3::ZERO, DVec3::splat(8.0)).unwrap();
        let cells: Vec<_> = CellWalk::new(o, d, t0, t1, [8, 8, 8]).collect();
        for w in cells.windows(2) {
            let (a, _, ta) = w[0];
            let (b, tb, _) = w[1];
            assert_eq!(ta, tb);
            let dist: i64 = (0..3).map(|i| (a[i] as i64 - b[i] as i64).abs()).sum();
            assert_eq!(dist, 1, "face-adjacent steps");
        }
        // Every sample point along the ray lies in the cell reported for it.
        for &(c, ta, tb) in &cells {
            let p = o + d * (0.5 * (ta + tb));
            for a in 0..3 {
                assert!(p[a] >= c[a] as f64 - 1e-9 && p[a] <= c[a] as f64 + 1.0 + 1e-9);
            }
        }
        assert!((cells.last().unwrap().2 - t1).abs() < 1e-9);
    }

    #[test]
    fn start_inside_a_cell_and_negative_direction() {
        let cells: Vec<_> =
            CellWalk::new(DVec3::new(2.5, 1.5, 1.5), -DVec3::X, 0.0, 2.5, [4, 4, 4]).collect();
        assert_eq!(
            cells.iter().map(|c| c.0[0]).collect::<Vec<_>>(),
            vec![2, 1, 0]
        );
        assert_eq!(cells[0].1, 0.0);
        assert_eq!(cells[0].2, 0.5);
    }

    #[test]
    fn clipping() {
        assert!(clip_to_box(
            DVec3::new(-1.0, 5.0, 0.5),
            DVec3::X,
            DVec3::ZERO,
            DVec3::ONE
        )
        .is_none());
        let (a, b) =
            clip_to_box(DVec3::new(0.5, 0.5, 0.5), DVec3::X, DVec3::ZERO, DVec3::ONE).unwrap();
        assert_eq!((a, b), (0.0, 0.5));
        let (a, b) = clip_to_box(
            DVec3::new(-2.0, 0.5, 0.5),
            DVec3::X,
            DVec3::ZERO,
            DVec3::ONE,
        )
        .unwrap();
        assert_eq!((a, b), (2.0, 3.0));
    }
}
