//! The band's boundary values: for every region voxel the nearest surface sample (closest-point
//! propagation, then a descent over the samples' neighbours) and the signed distance to it,
//! shifted by the volume matching. Units as in the parent module (physical, smallest spacing =
//! 1).

use super::band::{Band, NONE};
use super::samples::Sample;
use crate::field::blocks::{voxel_in_block, BLOCK};
use glam::DVec3;
use rayon::prelude::*;

const B3: usize = BLOCK * BLOCK * BLOCK;

/// How much more of the volume matching's shift the ridge voxels take than the rim. Where the
/// band holds a structure's whole inside (a tube of radius 2–4), the fixed ridge voxels anchor
/// it, and a shift of the rim alone moves its surface only weakly: at radius 3.2 the volume was
/// still 1.3 % too large after the last round, at 2.2 the shift reached its clamp. With twice
/// the shift on the ridge (`tricast accuracy --builtin`): r3.2 +1.23 % → −0.01 % and its mean
/// position error 0.074 → 0.059 voxel, r2.2 +4.7 % → −1.9 % and 0.104 → 0.057; shapes whose
/// band has no ridge are untouched (BENCHMARKS.md, session 15).
pub(super) const RIDGE_SHIFT_GAIN: f64 = 2.0;

/// The region voxels' nearest samples during the propagation, in the region index's block
/// layout; the flags apart, so that finding a block's changed voxels reads a byte per voxel.
/// (Their distances are recomputed where compared: storing them would triple the bytes.)
struct Nearest {
    id: Vec<u32>,
    /// Whether the last pass changed it.
    changed: Vec<bool>,
}

impl Band {
    /// For every region voxel, the sample closest to it (Euclidean, physical units): by
    /// closest-point propagation, then improved by [`Band::climb_nearest`].
    pub(super) fn nearest_samples(&self, samples: &[Sample]) -> Vec<u32> {
        let mut near = self.propagate_nearest(samples);
        self.climb_nearest(samples, &mut near);
        near
    }

    /// [`Band::nearest_samples`] for samples that moved a little along their edges since
    /// `last` was their answer: the descent from `last`; then the propagation, but only from
    /// the blocks where a voxel finds a 6-neighbour's answer nearer than its own (where the
    /// descent stopped in a local minimum: the two sides of a thin structure, the middle of
    /// a small one). Elsewhere the distance to the moved samples has one minimum near the old
    /// one, which the descent finds.
    pub(super) fn nearest_samples_again(&self, samples: &[Sample], last: &[u32]) -> Vec<u32> {
        let mut near = last.to_vec();
        self.climb_nearest(samples, &mut near);
        let flagged = self.inconsistent_blocks(samples, &near);
        if !flagged.iter().any(|&b| b) {
            return near;
        }
        let mut again = self.propagate_from(samples, Some((&near, &flagged)));
        // Where the propagation kept the descent's answer, that answer is already where
        // the descent stops.
        again
            .par_iter_mut()
            .zip(&near)
            .enumerate()
            .for_each(|(u, (s, &was))| {
                if *s != was {
                    *s = self.descend(samples, u, *s);
                }
            });
        again
    }

    /// Per stored block (slot order): whether one of its voxels has a 6-neighbour whose
    /// sample in `near` is nearer to it than its own.
    fn inconsistent_blocks(&self, samples: &[Sample], near: &[u32]) -> Vec<bool> {
        let [nx, ny, nz] = self.dims;
        let s = self.s;
        self.index
            .stored_blocks()
            .par_iter()
            .enumerate()
            .map(|(slot, b)| {
                let origin = b.map(|c| c * BLOCK);
                self.index
                    .block_entries(slot)
                    .iter()
                    .enumerate()
                    .any(|(l, &u)| {
                        if u == NONE {
                            return false;
                        }
                        // The coordinates from the block's origin: no divisions by the grid's
                        // dimensions.
                        let [i, j, k] = voxel_in_block(origin, l);
                        let p = DVec3::new(i as f64 * s[0], j as f64 * s[1], k as f64 * s[2]);
                        let dist = |id: u32| match id {
                            NONE => f64::INFINITY,
                            id => (samples[id as usize].pos - p).length_squared(),
                        };
                        let mine = near[u as usize];
                        let own = dist(mine);
                        let nearer = |a: usize, b: usize, c: usize| {
                            let w = self.index.at(a, b, c);
                            w != NONE && {
                                let theirs = near[w as usize];
                                theirs != mine && dist(theirs) < own
                            }
                        };
                        (i > 0 && nearer(i - 1, j, k))
                            || (i + 1 < nx && nearer(i + 1, j, k))
                            || (j > 0 && nearer(i, j - 1, k))
                            || (j + 1 < ny && nearer(i, j + 1, k))
                            || (k > 0 && nearer(i, j, k - 1))
                            || (k + 1 < nz && nearer(i, j, k + 1))
                    })
            })
            .collect()
    }

    /// Each voxel's sample replaced by the nearest of its neighbours on the surface (the samples of
    /// the boundary edges near its edge, `samples::EdgeNeighbours`) while one is nearer: a descent
    /// of the distance over the surface, which near the surface has one minimum (two where both
    /// sides of a thin structure are about equally near: there the propagation's answer picks the
    /// side). Closest-point propagation alone misses the nearest sample where a sample's Voronoi
    /// cell holds no chain of voxels from its edge: on one voxel in ten after the samples move to
    /// the crossings, and on anisotropic grids (the sphere at 0.8×0.8×2.0: 1.12° → 0.64° mean
    /// normal error, BENCHMARKS.md, session 18). Each voxel on its own: the result does not depend
    /// on the order or the thread count.
    pub(super) fn climb_nearest(&self, samples: &[Sample], near: &mut [u32]) {
        near.par_iter_mut().enumerate().for_each(|(u, s)| {
            if *s != NONE {
                *s = self.descend(samples, u, *s);
            }
        });
    }

    /// [`Band::climb_nearest`]'s descent for region voxel `u` from sample `start`.
    fn descend(&self, samples: &[Sample], u: usize, start: u32) -> u32 {
        let p = self.position(u);
        let dist = |id: u32| (samples[id as usize].pos - p).length_squared();
        let (mut best, mut best_d) = (start, dist(start));
        loop {
            let from = best;
            for &id in self.boundary_neighbours.of(from) {
                let d = dist(id);
                if d < best_d || (d == best_d && id < best) {
                    (best, best_d) = (id, d);
                }
            }
            if best == from {
                return best;
            }
        }
    }

    /// For every region voxel, the sample closest to it by closest-point propagation over the
    /// 26-neighbourhood from the samples' edge endpoints.
    pub(super) fn propagate_nearest(&self, samples: &[Sample]) -> Vec<u32> {
        self.propagate_from(samples, None)
    }

    /// The propagation from the samples' edge endpoints (`start` None), or from an answer
    /// `start.0` with only the voxels of the blocks `start.1` flags (and those the endpoints
    /// improve) as its first sources.
    fn propagate_from(&self, samples: &[Sample], start: Option<(&[u32], &[bool])>) -> Vec<u32> {
        let n = self.len();
        let mut near = match start {
            Some((last, _)) => last.to_vec(),
            None => vec![NONE; n],
        };
        // The squared distance of each endpoint's current sample, computed when first needed
        // (NaN: not yet).
        let mut best = vec![f64::NAN; n];
        // Each endpoint's distance to its sample in parallel, then the minima in sample order
        // (the first of equally near samples wins, as in one pass over them).
        let ends: Vec<[(u32, f64); 2]> = samples
            .par_iter()
            .map(|smp| {
                smp.ends.map(|u| match u {
                    NONE => (NONE, 0.0),
                    u => (u, (self.position(u as usize) - smp.pos).length_squared()),
                })
            })
            .collect();
        for (id, pair) in ends.iter().enumerate() {
            for &(u, d) in pair {
                if u == NONE {
                    continue;
                }
                let u = u as usize;
                if best[u].is_nan() {
                    best[u] = match near[u] {
                        NONE => f64::INFINITY,
                        s => (self.position(u) - samples[s as usize].pos).length_squared(),
                    };
                }
                if d < best[u] {
                    best[u] = d;
                    near[u] = id as u32;
                }
            }
        }
        let positions: Vec<DVec3> = samples.par_iter().map(|s| s.pos).collect();
        let blocks = self.index.stored_blocks();
        // The passes work in the region index's block layout (`BLOCK`³ entries per stored
        // block, NONE where no region voxel is): a block and its apron are then a few
        // contiguous runs, where the region order (raster per group) would scatter them over
        // 200 cache lines a block.
        let entries = blocks.len() * B3;
        let mut state = Nearest {
            id: vec![NONE; entries],
            changed: vec![false; entries],
        };
        state
            .id
            .par_chunks_mut(B3)
            .zip(state.changed.par_chunks_mut(B3))
            .enumerate()
            .for_each(|(slot, (ids, cs))| {
                let source = |u: usize| match start {
                    None => true,
                    Some((last, flagged)) => flagged[slot] || near[u] != last[u],
                };
                for (l, &u) in self.index.block_entries(slot).iter().enumerate() {
                    if u != NONE {
                        ids[l] = near[u as usize];
                        cs[l] = ids[l] != NONE && source(u as usize);
                    }
                }
            });
        drop((near, best));
        // Jacobi passes (every pull reads the last pass's state: the result does not depend on
        // the order or the thread count), block by block; a block is visited again only when
        // it or one of its 26 neighbours changed. A voxel weighs only the candidates of the
        // neighbours that changed in the last pass: the others' it has already weighed, and
        // its own best only falls since, so the result is that of weighing them all (and the
        // passes after the first touch only the moving front, not the whole region).
        let mut block_changed: Vec<bool> = state
            .changed
            .par_chunks(B3)
            .map(|cs| cs.iter().any(|&c| c))
            .collect();
        // A block is visited when it or one of its 26 neighbours changed (the relation is
        // symmetric: each block asks its neighbours).
        let around_changed = |changed: &[bool]| -> Vec<bool> {
            blocks
                .par_iter()
                .map(|&b| self.index.blocks_around(b).iter().any(|&(_, s)| changed[s]))
                .collect()
        };
        let mut todo = around_changed(&block_changed);
        for _ in 0..64 {
            // Block coordinates in slot order: block i is in slot i.
            let updates: Vec<Vec<(u16, u32)>> = blocks
                .par_iter()
                .enumerate()
                .zip(&todo)
                .map(|((slot, &b), &visit)| {
                    if visit {
                        self.pull_block(b, slot, &state, &block_changed, &positions)
                    } else {
                        Vec::new()
                    }
                })
                .collect();
            let updated: Vec<bool> = updates.par_iter().map(|up| !up.is_empty()).collect();
            if !updated.contains(&true) {
                break;
            }
            let next = around_changed(&updated);
            state
                .id
                .par_chunks_mut(B3)
                .zip(state.changed.par_chunks_mut(B3))
                .zip(&mut block_changed)
                .zip(&updates)
                .for_each(|(((ids, cs), bc), up)| {
                    if *bc {
                        cs.fill(false);
                    }
                    for &(l, id) in up {
                        (ids[l as usize], cs[l as usize]) = (id, true);
                    }
                    *bc = !up.is_empty();
                });
            todo = next;
        }
        (0..n)
            .into_par_iter()
            .map(|u| {
                self.index
                    .entry(self.voxel[u] as usize)
                    .map_or(NONE, |e| state.id[e])
            })
            .collect()
    }

    /// One Jacobi pass over the region voxels of block `b` (stored in `slot`): each takes the
    /// nearest of its own candidate and those of its 26 neighbours that changed in the last
    /// pass (ties: its own, then the first neighbour in x-fastest offset order). The changed
    /// neighbours push their candidates, so the work follows the moving front. Returns the
    /// changes (voxel within the block, sample).
    fn pull_block(
        &self,
        b: [usize; 3],
        slot: usize,
        state: &Nearest,
        block_changed: &[bool],
        positions: &[DVec3],
    ) -> Vec<(u16, u32)> {
        let origin = [b[0] * BLOCK, b[1] * BLOCK, b[2] * BLOCK];
        let own = self.index.block_entries(slot);
        let own_id = &state.id[slot * B3..(slot + 1) * B3];
        let origin_at = DVec3::new(
            origin[0] as f64 * self.s[0],
            origin[1] as f64 * self.s[1],
            origin[2] as f64 * self.s[2],
        );
        // The changed candidates of the block and a one-voxel apron, from the 27 blocks
        // around (along each axis the neighbour's last layer, the block, the next one's
        // first layer): (coordinates in the block + 1, sample).
        let span = |d: usize| match d {
            0 => (BLOCK - 1..BLOCK, 0),
            1 => (0..BLOCK, 1),
            _ => (0..1, BLOCK + 1),
        };
        let mut sources: Vec<([usize; 3], u32)> = Vec::new();
        for ([dx, dy, dz], nslot) in self.index.blocks_around(b) {
            if !block_changed[nslot] {
                continue;
            }
            let changed = &state.changed[nslot * B3..(nslot + 1) * B3];
            let ids = &state.id[nslot * B3..(nslot + 1) * B3];
            let ((xs, tx), (ys, ty), (zs, tz)) = (span(dx), span(dy), span(dz));
            for (oz, z) in zs.enumerate() {
                for (oy, y) in ys.clone().enumerate() {
                    for (ox, x) in xs.clone().enumerate() {
                        let e = x + BLOCK * (y + BLOCK * z);
                        if changed[e] {
                            sources.push(([tx + ox, ty + oy, tz + oz], ids[e]));
                        }
                    }
                }
            }
        }
        if sources.is_empty() {
            return Vec::new();
        }
        // Per voxel of the block: the best pushed candidate (squared distance, rank of the
        // source's offset as seen from the voxel, sample).
        let mut cand_d = [f64::INFINITY; B3];
        let mut cand_rank = [u8::MAX; B3];
        let mut cand_id = [NONE; B3];
        for &(t, id) in &sources {
            // The sample relative to the block's origin; the squared distance summed axis by
            // axis over the source's 26 neighbours inside the block (block coordinates t − 1;
            // the source itself weighs its own candidate again, which changes nothing).
            let q = positions[id as usize] - origin_at;
            let lo = |c: usize| c.saturating_sub(2);
            let hi = |c: usize| (c + 1).min(BLOCK);
            for lz in lo(t[2])..hi(t[2]) {
                let dz = lz as f64 * self.s[2] - q.z;
                for ly in lo(t[1])..hi(t[1]) {
                    let dy = ly as f64 * self.s[1] - q.y;
                    let dyz = dy * dy + dz * dz;
                    // The source's offset from the voxel, + 1 along each axis, as the rank
                    // in the x-fastest order of the 26 offsets (the centre skipped).
                    let code_yz = 3 * (t[1] - ly) + 9 * (t[2] - lz);
                    for lx in lo(t[0])..hi(t[0]) {
                        let dx = lx as f64 * self.s[0] - q.x;
                        let d = dx * dx + dyz;
                        let l = lx + BLOCK * (ly + BLOCK * lz);
                        let code = t[0] - lx + code_yz;
                        let rank = (code - usize::from(code > 13)) as u8;
                        // Selects, not a branch: which candidate wins follows the geometry,
                        // which the branch predictor cannot.
                        let (cd, cr, ci) = (cand_d[l], cand_rank[l], cand_id[l]);
                        let better = (d < cd) | ((d == cd) & (rank < cr));
                        cand_d[l] = if better { d } else { cd };
                        cand_rank[l] = if better { rank } else { cr };
                        cand_id[l] = if better { id } else { ci };
                    }
                }
            }
        }
        let mut out = Vec::new();
        for l in 0..B3 {
            let (id, mine) = (cand_id[l], own_id[l]);
            if own[l] == NONE || id == NONE || id == mine {
                continue;
            }
            // The voxel's own distance, summed as the pushes sum theirs.
            let better = mine == NONE || {
                let q = positions[mine as usize] - origin_at;
                let (lx, ly, lz) = (l % BLOCK, (l / BLOCK) % BLOCK, l / (BLOCK * BLOCK));
                let dx = lx as f64 * self.s[0] - q.x;
                let dy = ly as f64 * self.s[1] - q.y;
                let dz = lz as f64 * self.s[2] - q.z;
                cand_d[l] < dx * dx + (dy * dy + dz * dz)
            };
            if better {
                out.push((l as u16, id));
            }
        }
        out
    }

    /// Values from distances: `d + shift`, with the mask's sign and at least `margin` in size
    /// (off the band: the fixed values; on it: a feasible starting point); the ridge voxels
    /// take [`RIDGE_SHIFT_GAIN`] times the shift.
    pub(super) fn shifted(&self, dist: &[f64], shift: f64, margin: f64) -> Vec<f64> {
        let value = |u: usize, shift: f64| {
            let sg = self.sigma(u);
            sg * (sg * (dist[u] + shift)).max(margin)
        };
        let mut out: Vec<f64> = (0..self.len())
            .into_par_iter()
            .map(|u| value(u, shift))
            .collect();
        for &u in &self.ridge {
            out[u as usize] = value(u as usize, RIDGE_SHIFT_GAIN * shift);
        }
        out
    }

    /// Move the last solution `f` as the boundary values moved from `before` to `now` (both
    /// from [`Band::shifted`]): each unknown by the change of its own distance-plus-shift
    /// value. A new shift then moves the whole band at once (a constant has no Laplacian)
    /// instead of diffusing in from the rim through the next solve's capped iterations, and
    /// a moved zero set moves the unknowns near it.
    pub(super) fn move_start(&self, f: &mut [f64], now: &[f64], before: &[f64]) {
        let nu = self.n_unknown;
        f.par_iter_mut()
            .zip(now[..nu].par_iter().zip(&before[..nu]))
            .for_each(|(x, (now, was))| *x += now - was);
    }

    /// Aitken's extrapolation of the rim from its last three rounds `[a, b, c]` (fixed voxels,
    /// `c` the latest, which `fixed` holds): where the changes `b − a` and `c − b` have the same
    /// sign, `c + (c − b) r/(1 − r)` with `r` their ratio capped at `max_ratio`; with the mask's
    /// sign and at least `margin` in size.
    pub(super) fn extrapolate_rim(
        &self,
        fixed: &mut [f64],
        [a, b, c]: [&[f64]; 3],
        max_ratio: f64,
        margin: f64,
    ) {
        let nu = self.n_unknown;
        fixed[nu..].par_iter_mut().enumerate().for_each(|(i, x)| {
            let (d1, d2) = (b[i] - a[i], c[i] - b[i]);
            if d1 * d2 > 0.0 {
                let r = (d2 / d1).min(max_ratio);
                let sg = self.sigma(nu + i);
                *x = sg * (sg * (c[i] + d2 * r / (1.0 - r))).max(margin);
            }
        });
    }

    /// The signed distance of every region voxel to its nearest sample (see
    /// [`sample_distance`]), with the mask's sign. The ridge voxels take the distance to the
    /// point: they lie where the samples of the
    /// structure's two sides are about equally near, and the tangent plane would jump with the
    /// nearest sample from one side to the other.
    pub(super) fn signed_distances(&self, samples: &[Sample], near: &[u32]) -> Vec<f64> {
        let distance = |u: usize, plane: bool| {
            let sg = self.sigma(u);
            let id = near[u];
            if id == NONE {
                return sg * 1e3;
            }
            let smp = &samples[id as usize];
            let normal = if plane { smp.normal } else { DVec3::ZERO };
            sg * sample_distance(self.position(u) - smp.pos, normal, sg)
        };
        let mut out: Vec<f64> = (0..self.len())
            .into_par_iter()
            .map(|u| distance(u, true))
            .collect();
        for &u in &self.ridge {
            out[u as usize] = distance(u as usize, false);
        }
        out
    }
}

/// The cosines of the angle between a sample's normal (towards the voxel's side) and the
/// direction from the sample to a voxel over which the voxel's distance goes from the point's
/// (at or below the first) to the tangent plane's (at or above the second).
pub(super) const PLANE_BLEND: [f64; 2] = [0.4, 0.6];

/// The distance (≥ 0) from a voxel at `r` from its nearest sample, on the side `sg` (the
/// voxel's σ), of the sample with unit `normal` (zero when unknown): the distance to the
/// sample's tangent plane where the direction to the voxel is close to the normal, to the
/// point where it is far off it, blended in between ([`PLANE_BLEND`]). The blend keeps the
/// distance continuous as the zero set moves from round to round: a switch at one angle changes
/// it by up to a factor of two, the fixed voxels inside thin structures then jump between
/// rounds, and the field depends on where the rounds stop (0.8 voxel on the atlas's union).
pub(super) fn sample_distance(r: DVec3, normal: DVec3, sg: f64) -> f64 {
    let point = r.length();
    if normal == DVec3::ZERO || point == 0.0 {
        return point;
    }
    let plane = sg * r.dot(normal);
    let [lo, hi] = PLANE_BLEND;
    let t = ((plane / point - lo) / (hi - lo)).clamp(0.0, 1.0);
    point + t * (plane - point)
}
