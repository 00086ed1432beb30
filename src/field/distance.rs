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
mod tests {
    use super::*;
    use glam::{DMat4, DVec3};

    const S2: f64 = std::f64::consts::SQRT_2;

    /// The distance in double, to compare with exact values (to its single-precision rounding).
    fn wide(g: &[f32]) -> Vec<f64> {
        g.iter().map(|&v| f64::from(v)).collect()
    }

    #[test]
    fn one_inside_voxel() {
        let m = Mask::from_fn([7, 7, 7], DMat4::IDENTITY, |i, j, k| (i, j, k) == (3, 3, 3));
        let g = wide(&signed_distance(&m));
        assert_eq!(g[m.index(3, 3, 3)], -0.5);
        assert_eq!(g[m.index(4, 3, 3)], 0.5);
        assert!((g[m.index(4, 4, 3)] - S2 / 2.0).abs() < 1e-6);
        assert!((g[m.index(4, 4, 4)] - 3f64.sqrt() / 2.0).abs() < 1e-6);
        // Two steps out along x: seed 1/2 at (4,3,3) plus one step of 1.
        assert!((g[m.index(5, 3, 3)] - 1.5).abs() < 1e-6);
        // (5,5,3): from (4,4,3) (√2/2) plus a diagonal step √2.
        assert!((g[m.index(5, 5, 3)] - 1.5 * S2).abs() < 1e-6);
        // (6,4,3): from (4,3,3)? 0.5 + √2 + 1 vs (4,4,3) √2/2 + 2 -> min.
        let want = (0.5 + S2 + 1.0f64).min(S2 / 2.0 + 2.0);
        assert!((g[m.index(6, 4, 3)] - want).abs() < 1e-6);
    }

    #[test]
    fn flat_wall_is_symmetric() {
        // Inside for x < 4: the surface is the plane x = 3.5.
        let m = Mask::from_fn([8, 6, 6], DMat4::IDENTITY, |i, _, _| i < 4);
        let g = wide(&signed_distance(&m));
        for (i, want) in [
            (1, -2.5),
            (2, -1.5),
            (3, -0.5),
            (4, 0.5),
            (5, 1.5),
            (6, 2.5),
        ] {
            assert!((g[m.index(i, 3, 3)] - want).abs() < 1e-6, "x={i}");
        }
    }

    #[test]
    fn block_2x2x2() {
        let m = Mask::from_fn([8, 8, 8], DMat4::IDENTITY, |i, j, k| {
            (3..5).contains(&i) && (3..5).contains(&j) && (3..5).contains(&k)
        });
        let g = wide(&signed_distance(&m));
        // Every block voxel has a 6-adjacent outside voxel.
        assert_eq!(g[m.index(3, 3, 3)], -0.5);
        assert_eq!(g[m.index(4, 4, 4)], -0.5);
        assert_eq!(g[m.index(2, 3, 3)], 0.5); // face neighbour
        assert!((g[m.index(2, 2, 3)] - S2 / 2.0).abs() < 1e-6); // edge
        assert!((g[m.index(2, 2, 2)] - 3f64.sqrt() / 2.0).abs() < 1e-6); // corner
        assert!((g[m.index(1, 3, 3)] - 1.5).abs() < 1e-6);
    }

    #[test]
    fn anisotropic_spacing_uses_physical_steps() {
        // z spacing twice x/y: a wall normal to z has seeds at half the physical step (1.0).
        let aff = DMat4::from_scale(DVec3::new(1.0, 1.0, 2.0));
        let m = Mask::from_fn([5, 5, 8], aff, |_, _, k| k < 4);
        let g = wide(&signed_distance(&m));
        assert!((g[m.index(2, 2, 3)] + 1.0).abs() < 1e-6);
        assert!((g[m.index(2, 2, 4)] - 1.0).abs() < 1e-6);
        assert!((g[m.index(2, 2, 5)] - 3.0).abs() < 1e-6);
        // A wall normal to x keeps unit steps.
        let m = Mask::from_fn([8, 5, 5], aff, |i, _, _| i < 4);
        let g = wide(&signed_distance(&m));
        assert!((g[m.index(4, 2, 2)] - 0.5).abs() < 1e-6);
        assert!((g[m.index(6, 2, 2)] - 2.5).abs() < 1e-6);
    }

    #[test]
    fn wavefront_sweeps_equal_the_sequential_sweeps_bit_for_bit() {
        use crate::progress::testing::Recorder;
        let aff = DMat4::from_scale(DVec3::new(0.8, 1.1, 2.3));
        for dims in [[23, 17, 11], [1, 9, 4], [12, 1, 1], [5, 31, 2]] {
            let m = Mask::from_fn(dims, aff, |i, j, k| {
                let h = (i * 7 + j * 13 + k * 29) % 11;
                h < 3 || (i + 2 * j) % 7 == 0 && k > 0
            });
            let want = sequential_sweeps(&m);
            let rec = Recorder::new(None);
            let got = signed_distance_with(&m, &rec).unwrap();
            for (n, (&a, &b)) in got.iter().zip(&want).enumerate() {
                assert_eq!(a.abs().to_bits(), b.to_bits(), "{dims:?} voxel {n}");
            }
            let st = rec.stages();
            let seeds = 4 * dims[2] as u64;
            assert_eq!(st[0], ("distance seeds".into(), seeds, seeds));
            let fronts = (dims[1] + 2 * dims[2] - 2) as u64;
            assert_eq!(st[1], ("distance sweeps".into(), 2 * fronts, 2 * fronts));
        }
    }

    #[test]
    fn sparse_distance_is_the_whole_grid_distance_clamped() {
        // A tilted torus, a thin plate and a lone voxel, isotropic and anisotropic.
        let shape = |i: usize, j: usize, k: usize| {
            let p = DVec3::new(i as f64, j as f64, k as f64);
            let q = p - DVec3::new(21.3, 19.7, 18.4);
            let (a, b) = (q.x * 0.9 + q.z * 0.43, q.y);
            let ring = ((a * a + b * b).sqrt() - 11.0).hypot(q.z * 0.9 - q.x * 0.43);
            ring < 4.2 || (k == 36 && (4..30).contains(&i)) || (i, j, k) == (40, 3, 3)
        };
        for spacing in [DVec3::ONE, DVec3::new(0.8, 1.0, 2.1)] {
            let m = Mask::from_fn([45, 42, 40], DMat4::from_scale(spacing), shape);
            let dense = signed_distance(&m);
            for cap in [3.0f64, 6.06] {
                let blocks = ActiveBlocks::new(&m, cap.ceil() as usize);
                let boxes = box_counts_sparse(&m, &blocks, &NoProgress).unwrap();
                let sparse = signed_distance_sparse(&m, &blocks, &boxes, cap, &NoProgress)
                    .unwrap()
                    .to_dense();
                assert!(blocks.count() < blocks.active.len(), "every block active");
                for (v, (&a, &b)) in dense.iter().zip(&sparse).enumerate() {
                    let want = a.signum() * a.abs().min(cap as f32);
                    assert_eq!(
                        want.to_bits(),
                        b.to_bits(),
                        "voxel {v}: {a} → {b}, cap {cap}"
                    );
                }
            }
        }
    }

    #[test]
    fn distance_stops_when_cancelled() {
        use crate::progress::testing::Recorder;
        let m = Mask::from_fn([20, 20, 20], DMat4::IDENTITY, |i, _, _| i < 9);
        let rec = Recorder::new(Some(25));
        assert_eq!(signed_distance_with(&m, &rec), Err(Cancelled));
        // It stopped in the seeds (80 units), soon after the 25th unit.
        let st = rec.stages();
        assert_eq!(st.len(), 1);
        assert!(st[0].2 <= 27, "{st:?}");
        let rec = Recorder::new(Some(85));
        assert_eq!(signed_distance_with(&m, &rec), Err(Cancelled));
        let st = rec.stages();
        assert_eq!(st.len(), 2, "stopped in the sweeps");
        assert!(st[1].2 <= 6, "{st:?}");
    }

    #[test]
    fn sweeps_match_dijkstra() {
        // Irregular shape: compare the two-sweep result with a brute-force Bellman-Ford.
        let m = Mask::from_fn([9, 8, 7], DMat4::IDENTITY, |i, j, k| {
            let h = (i * 7 + j * 13 + k * 29) % 11;
            h < 3 || (i + j) % 5 == 0 && k > 2
        });
        let g = wide(&signed_distance(&m));
        let mut d = wide(&seed_distance(&m));
        let [nx, ny, nz] = m.dims;
        loop {
            let mut changed = false;
            for k in 0..nz as i64 {
                for j in 0..ny as i64 {
                    for i in 0..nx as i64 {
                        for dk in -1i64..=1 {
                            for dj in -1i64..=1 {
                                for di in -1i64..=1 {
                                    let (a, b, c) = (i + di, j + dj, k + dk);
                                    if a < 0
                                        || b < 0
                                        || c < 0
                                        || a >= nx as i64
                                        || b >= ny as i64
                                        || c >= nz as i64
                                    {
                                        continue;
                                    }
                                    let len = ((di * di + dj * dj + dk * dk) as f64).sqrt();
                                    let from = d[m.index(a as usize, b as usize, c as usize)] + len;
                                    let me = m.index(i as usize, j as usize, k as usize);
                                    if from < d[me] - 1e-6 {
                                        d[me] = from;
                                        changed = true;
                                    }
                                }
                            }
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        for (n, (&a, &b)) in g.iter().zip(&d).enumerate() {
            assert!((a.abs() - b).abs() < 1e-9, "voxel {n}: {a} vs {b}");
        }
    }
}
