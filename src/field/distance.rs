//! `g`: signed distance to the surface between inside and outside voxels (SPEC §2).
//!
//! Seeds: a voxel with a 26-neighbour of the opposite value gets half the (physical) distance to
//! its closest such neighbour: 1/2, √2/2 or √3/2 for unit spacing. Propagation: the chamfer
//! distance over 26-neighbour steps of physical length, by one forward and one backward raster
//! sweep. On an obstacle-free lattice every shortest path can be reordered into its
//! lexicographically-positive steps followed by its negative ones, so two sweeps are exact.
//! Sign: + outside, − inside. Units: the smallest spacing is 1. Stored in single precision (the
//! sums of step lengths round at 1e-7 relative; the sweeps' minima are exact).

use super::block_grid::BlockGrid;
use super::blocks::ActiveBlocks;
use super::neighbours::box_counts;
#[cfg(test)]
use super::neighbours::box_counts_sparse;
use super::relative_spacing;
use crate::progress::{check, Cancelled, NoProgress, Progress};
use crate::volume::Mask;
use rayon::prelude::*;
use std::ops::Range;

/// The 13 neighbour offsets that come before a voxel in raster order (z slowest, x fastest),
/// with their step lengths. The backward sweep uses their negations.
fn half_neighbourhood(s: [f64; 3]) -> Vec<([i64; 3], f64)> {
    let mut out = Vec::with_capacity(13);
    for dk in -1i64..=1 {
        for dj in -1i64..=1 {
            for di in -1i64..=1 {
                let before = dk < 0 || (dk == 0 && (dj < 0 || (dj == 0 && di < 0)));
                if before {
                    let len = ((di as f64 * s[0]).powi(2)
                        + (dj as f64 * s[1]).powi(2)
                        + (dk as f64 * s[2]).powi(2))
                    .sqrt();
                    out.push(([di, dj, dk], len));
                }
            }
        }
    }
    out
}

/// Seed values: half the distance to the nearest opposite 26-neighbour, or +∞ where none is.
#[cfg(test)]
fn seed_distance(mask: &Mask) -> Vec<f32> {
    match seed_distance_with(mask, &NoProgress) {
        Ok(d) => d,
        Err(Cancelled) => unreachable!("NoProgress never cancels"),
    }
}

/// Seeds, z-slabs in parallel. Only voxels whose 3×3×3 box is mixed ([`box_counts`]: an
/// inside voxel with an outside voxel around it, or the reverse) can have an opposite
/// neighbour; the exact minimum is computed for those alone.
fn seed_distance_with(mask: &Mask, p: &dyn Progress) -> Result<Vec<f32>, Cancelled> {
    let [nx, ny, nz] = mask.dims;
    let s = relative_spacing(mask);
    p.stage("distance seeds", 4 * nz as u64);
    let boxes = box_counts(mask, p)?;
    let mut d = vec![f32::INFINITY; nx * ny * nz];
    d.par_chunks_mut(nx * ny)
        .enumerate()
        .try_for_each(|(k, slab)| {
            check(p)?;
            for j in 0..ny {
                for i in 0..nx {
                    let me = mask.get(i, j, k);
                    let b = boxes[i + nx * (j + ny * k)];
                    if (me && b == 27) || (!me && b == 0) {
                        continue; // no opposite voxel around: stays +∞
                    }
                    slab[i + nx * j] = seed_at(mask, s, i, j, k) as f32;
                }
            }
            p.advance(1);
            Ok(())
        })?;
    Ok(d)
}

/// Signed distance `g` for every voxel of the mask (+ outside, − inside).
pub fn signed_distance(mask: &Mask) -> Vec<f32> {
    match signed_distance_with(mask, &NoProgress) {
        Ok(d) => d,
        Err(Cancelled) => unreachable!("NoProgress never cancels"),
    }
}

/// [`signed_distance`] with progress (per slab of seeds, per wavefront of the sweeps) and
/// cancellation.
///
/// The sweeps run in parallel by wavefronts of x-rows: in the forward sweep row `(j, k)` reads
/// rows `(j−1, k)` and `(j−1..=j+1, k−1)` only (and itself, left to right), so all rows with the
/// same `j + 2k` are independent once the smaller wavefronts are done. Each row is updated
/// from the finished rows exactly as the raster sweep would, so the result is bit-identical
/// to the sequential sweep (pinned by a test).
pub fn signed_distance_with(mask: &Mask, p: &dyn Progress) -> Result<Vec<f32>, Cancelled> {
    let nx = mask.dims[0];
    let mut d = seed_distance_with(mask, p)?;
    let dims = mask.dims;
    sweeps(&mut Dense(&mut d, dims), mask, p, &|_, _| vec![(0, nx)])?;
    d.par_iter_mut()
        .zip(mask.inside.par_iter())
        .for_each(|(v, &inside)| {
            if inside {
                *v = -*v;
            }
        });
    Ok(d)
}

/// [`signed_distance`] computed on the active blocks only (`boxes`: the mask's box counts
/// there, [`super::neighbours::box_counts_sparse`]), clamped: `sign · min(|g|, cap)`, stored
/// per block ([`BlockGrid`]: the active blocks per voxel, every other block `±cap` with its
/// sign), equal to the whole-grid distance clamped the same way (pinned by a test) when
/// `blocks.reach ≥ cap`. Why that holds: a chamfer path of length ≤ cap takes at most `cap`
/// steps (every step is at least the smallest spacing, 1), so it stays within `cap` voxels
/// (chessboard) of its seed, inside the active blocks; the voxels outside them hold `cap` and
/// can only offer longer paths.
pub fn signed_distance_sparse(
    mask: &Mask,
    blocks: &ActiveBlocks,
    boxes: &BlockGrid<u8>,
    cap: f64,
    p: &dyn Progress,
) -> Result<BlockGrid<f32>, Cancelled> {
    debug_assert!(blocks.reach as f64 >= cap.floor());
    let cap = cap as f32;
    let [_, _, nz] = mask.dims;
    let s = relative_spacing(mask);
    p.stage("distance seeds", nz as u64);
    let mut d = BlockGrid::new(blocks, f32::INFINITY, |_| cap);
    check(p)?;
    // Only a mixed box holds an opposite neighbour.
    d.fill_stored(|i, j, k| match boxes.at(i, j, k) {
        0 | 27 => f32::INFINITY,
        _ => seed_at(mask, s, i, j, k) as f32,
    });
    p.advance(nz as u64);
    sweeps(&mut d, mask, p, &|j, k| blocks.row_runs(j, k))?;
    // An inactive block is all inside or all outside: its origin gives its sign.
    d.map_in_place(|v, i, j, k| {
        let a = v.min(cap);
        if mask.get(i, j, k) {
            -a
        } else {
            a
        }
    });
    Ok(d)
}

/// Half the physical distance from voxel (i, j, k) to its nearest 26-neighbour of the other
/// value, or +∞ where it has none.
fn seed_at(mask: &Mask, s: [f64; 3], i: usize, j: usize, k: usize) -> f64 {
    let [nx, ny, nz] = mask.dims;
    let me = mask.get(i, j, k);
    let mut best = f64::INFINITY;
    for dk in -1i64..=1 {
        for dj in -1i64..=1 {
            for di in -1i64..=1 {
                let (a, b, c) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                if a < 0
                    || b < 0
                    || c < 0
                    || a as usize >= nx
                    || b as usize >= ny
                    || c as usize >= nz
                {
                    continue; // beyond the grid: outside, but the pad makes it moot
                }
                if mask.get(a as usize, b as usize, c as usize) != me {
                    let len = ((di as f64 * s[0]).powi(2)
                        + (dj as f64 * s[1]).powi(2)
                        + (dk as f64 * s[2]).powi(2))
                    .sqrt();
                    best = best.min(0.5 * len);
                }
            }
        }
    }
    best
}

/// Where the sweeps read and write their rows: a dense grid or a [`BlockGrid`].
trait Rows: Sync {
    /// Row (j, k) over the x-range `span`, into `out` (of the span's length).
    fn read(&self, j: usize, k: usize, span: Range<usize>, out: &mut [f32]);
    /// Write `row` (x from `span_start`) into row (j, k) over the x-ranges `runs`.
    fn write(
        &mut self,
        j: usize,
        k: usize,
        runs: &[(usize, usize)],
        span_start: usize,
        row: &[f32],
    );
}

/// A dense grid with its dimensions.
struct Dense<'a>(&'a mut [f32], [usize; 3]);

impl Rows for Dense<'_> {
    fn read(&self, j: usize, k: usize, span: Range<usize>, out: &mut [f32]) {
        let [nx, ny, _] = self.1;
        let at = nx * (j + ny * k);
        out.copy_from_slice(&self.0[at + span.start..at + span.end]);
    }

    fn write(
        &mut self,
        j: usize,
        k: usize,
        runs: &[(usize, usize)],
        span_start: usize,
        row: &[f32],
    ) {
        let [nx, ny, _] = self.1;
        let at = nx * (j + ny * k);
        for &(s, e) in runs {
            self.0[at + s..at + e].copy_from_slice(&row[s - span_start..e - span_start]);
        }
    }
}

impl Rows for BlockGrid<f32> {
    fn read(&self, j: usize, k: usize, span: Range<usize>, out: &mut [f32]) {
        self.read_row(j, k, span, out);
    }

    fn write(
        &mut self,
        j: usize,
        k: usize,
        runs: &[(usize, usize)],
        span_start: usize,
        row: &[f32],
    ) {
        for &(s, e) in runs {
            self.write_row(j, k, s..e, &row[s - span_start..e - span_start]);
        }
    }
}

/// The forward and backward chamfer sweeps over the x-ranges `runs(j, k)` of every row (the
/// other voxels are read, never written), by wavefronts of rows.
fn sweeps<R: Rows>(
    d: &mut R,
    mask: &Mask,
    p: &dyn Progress,
    runs: &(dyn Fn(usize, usize) -> Vec<(usize, usize)> + Sync),
) -> Result<(), Cancelled> {
    let [nx, ny, nz] = mask.dims;
    let back = half_neighbourhood(relative_spacing(mask));
    let fronts = ny + 2 * nz - 2;
    p.stage("distance sweeps", 2 * fronts as u64);
    for forward in [true, false] {
        let offsets: Vec<([i64; 3], f32)> = back
            .iter()
            .map(|&(o, l)| {
                let o = if forward { o } else { o.map(|a| -a) };
                (o, l as f32)
            })
            .collect();
        for t in 0..fronts {
            check(p)?;
            // Rows (j, k) of this wavefront, in the sweep's own coordinates (jj, kk) with
            // jj + 2 kk = t.
            let rows: Vec<(usize, usize)> = (0..nz)
                .filter_map(|kk| {
                    let jj = t.checked_sub(2 * kk)?;
                    (jj < ny).then(|| {
                        if forward {
                            (jj, kk)
                        } else {
                            (ny - 1 - jj, nz - 1 - kk)
                        }
                    })
                })
                .collect();
            let d_ref: &R = d;
            let updated: Vec<Option<SweptRow>> = rows
                .par_iter()
                .map(|&(j, k)| {
                    let r = runs(j, k);
                    if r.is_empty() {
                        return None;
                    }
                    let (start, values) =
                        sweep_row(d_ref, [nx, ny, nz], j, k, &offsets, forward, &r);
                    Some(SweptRow {
                        runs: r,
                        start,
                        values,
                    })
                })
                .collect();
            for (&(j, k), row) in rows.iter().zip(updated) {
                if let Some(row) = row {
                    d.write(j, k, &row.runs, row.start, &row.values);
                }
            }
            p.advance(1);
        }
    }
    Ok(())
}

/// A row's (j, k).
type RowAt = (i64, i64);

/// A row's new values over its runs' span (from x = `start`).
struct SweptRow {
    runs: Vec<(usize, usize)>,
    start: usize,
    values: Vec<f32>,
}

/// One x-row of a chamfer sweep over `runs`: the row's new values from the finished rows of
/// `d`, left to right (forward) or right to left (backward), over the runs' span widened by
/// one voxel each side (what the steps read); returns the span's start and the values. The
/// neighbour rows are read once per row, so the inner loop only checks `i ± 1`.
fn sweep_row<R: Rows>(
    d: &R,
    dims: [usize; 3],
    j: usize,
    k: usize,
    offsets: &[([i64; 3], f32)],
    forward: bool,
    runs: &[(usize, usize)],
) -> (usize, Vec<f32>) {
    let [nx, ny, nz] = dims;
    let span = runs[0].0.saturating_sub(1)..(runs[runs.len() - 1].1 + 1).min(nx);
    let o = span.start as i64;
    let w = span.len();
    let mut row = vec![0.0; w];
    d.read(j, k, span.clone(), &mut row);
    // The row's own predecessor (same j, k), and the other rows' ((j, k), [(di, len)]).
    let mut own: Vec<(i64, f32)> = Vec::new();
    let mut others: Vec<(RowAt, Vec<(i64, f32)>)> = Vec::new();
    for &([di, dj, dk], len) in offsets {
        if dj == 0 && dk == 0 {
            own.push((di, len));
            continue;
        }
        let (b, c) = (j as i64 + dj, k as i64 + dk);
        if b < 0 || c < 0 || b >= ny as i64 || c >= nz as i64 {
            continue;
        }
        match others.iter_mut().find(|(at, _)| *at == (b, c)) {
            Some((_, list)) => list.push((di, len)),
            None => others.push(((b, c), vec![(di, len)])),
        }
    }
    // The finished neighbour rows over the span, one after the other in one buffer.
    let mut finished = vec![0.0; others.len() * w];
    for (((b, c), _), out) in others.iter().zip(finished.chunks_exact_mut(w)) {
        d.read(*b as usize, *c as usize, span.clone(), out);
    }
    // The other rows are finished: their terms for every voxel of the runs first (no
    // dependency between voxels, so the loops vectorise), then the row's own predecessor in
    // sweep order. min is exact, so the order of the terms does not change the result.
    let n = nx as i64;
    for &(start, end) in runs {
        for ((_, list), r) in others.iter().zip(finished.chunks_exact(w)) {
            for &(di, len) in list {
                let lo = (start as i64).max(-di);
                let hi = (end as i64).min(n - di).max(lo);
                let src = &r[(lo + di - o) as usize..(hi + di - o) as usize];
                for (v, &x) in row[(lo - o) as usize..(hi - o) as usize]
                    .iter_mut()
                    .zip(src)
                {
                    // `min` rather than a compare and store: it vectorises (no NaN here).
                    *v = v.min(x + len);
                }
            }
        }
    }
    for r in 0..runs.len() {
        let (start, end) = runs[if forward { r } else { runs.len() - 1 - r }];
        for step in 0..end - start {
            let i = if forward {
                start + step
            } else {
                end - 1 - step
            } as i64;
            let mut best = row[(i - o) as usize];
            for &(di, len) in &own {
                let a = i + di;
                if a >= 0 && a < n {
                    let c = row[(a - o) as usize] + len;
                    if c < best {
                        best = c;
                    }
                }
            }
            row[(i - o) as usize] = best;
        }
    }
    (span.start, row)
}

/// The plain raster sweeps (forward, then backward), unsigned: the reference the wavefront
/// version is tested against.
#[cfg(test)]
fn sequential_sweeps(mask: &Mask) -> Vec<f32> {
    let [nx, ny, nz] = mask.dims;
    let s = relative_spacing(mask);
    let mut d = seed_distance(mask);
    let back: Vec<([i64; 3], f32)> = half_neighbourhood(s)
        .into_iter()
        .map(|(o, l)| (o, l as f32))
        .collect();
    let idx = |i: i64, j: i64, k: i64| (i + nx as i64 * (j + ny as i64 * k)) as usize;
    let inb = |i: i64, j: i64, k: i64| {
        i >= 0 && j >= 0 && k >= 0 && (i as usize) < nx && (j as usize) < ny && (k as usize) < nz
    };
    for k in 0..nz as i64 {
        for j in 0..ny as i64 {
            for i in 0..nx as i64 {
                let mut best = d[idx(i, j, k)];
                for &([di, dj, dk], len) in &back {
                    if inb(i + di, j + dj, k + dk) {
                        best = best.min(d[idx(i + di, j + dj, k + dk)] + len);
                    }
                }
                d[idx(i, j, k)] = best;
            }
        }
    }
    for k in (0..nz as i64).rev() {
        for j in (0..ny as i64).rev() {
            for i in (0..nx as i64).rev() {
                let mut best = d[idx(i, j, k)];
                for &([di, dj, dk], len) in &back {
                    if inb(i - di, j - dj, k - dk) {
                        best = best.min(d[idx(i - di, j - dj, k - dk)] + len);
                    }
                }
                d[idx(i, j, k)] = best;
            }
        }
    }
    d
}

#[cfg(test)]
mod tests;
