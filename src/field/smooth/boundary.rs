//! The band's boundary values: for every region voxel the nearest surface sample (closest-point
//! propagation) and the signed distance to it, shifted by the volume matching. Units as in the
//! parent module (physical, smallest spacing = 1).

use super::band::{Band, NONE};
use super::samples::Sample;
use crate::field::blocks::BLOCK;
use glam::DVec3;
use rayon::prelude::*;

impl Band {
    /// For every region voxel, the sample closest to it (Euclidean, physical units), by
    /// closest-point propagation over the 26-neighbourhood from the samples' edge endpoints.
    pub(super) fn nearest_samples(&self, samples: &[Sample], start: Option<&[u32]>) -> Vec<u32> {
        let n = self.len();
        let (mut near, mut best) = match start {
            // The samples of the last round sit on the same edges: start from its answer.
            Some(prev) => {
                let near = prev.to_vec();
                let best = (0..n)
                    .into_par_iter()
                    .map(|u| match near[u] {
                        NONE => f64::INFINITY,
                        id => (self.position(u) - samples[id as usize].pos).length_squared(),
                    })
                    .collect();
                (near, best)
            }
            None => (vec![NONE; n], vec![f64::INFINITY; n]),
        };
        for (id, smp) in samples.iter().enumerate() {
            for &u in &smp.ends {
                if u == NONE {
                    continue;
                }
                let u = u as usize;
                let d = (self.position(u) - smp.pos).length_squared();
                if d < best[u] {
                    best[u] = d;
                    near[u] = id as u32;
                }
            }
        }
        let positions: Vec<DVec3> = samples.par_iter().map(|s| s.pos).collect();
        let blocks = self.index.stored_blocks();
        // Jacobi passes (every pull reads the last pass's state: the result does not depend on
        // the order or the thread count), block by block, each block's candidates read once
        // into a local tile; a block is visited again only when it or one of its 26
        // neighbours changed.
        let mut todo = vec![true; blocks.len()];
        for _ in 0..64 {
            // Block coordinates in slot order: block i is in slot i.
            let updates: Vec<Vec<(u32, u32, f64)>> = blocks
                .par_iter()
                .enumerate()
                .zip(&todo)
                .map(|((slot, &b), &visit)| {
                    if visit {
                        self.pull_block(b, slot, &near, &best, &positions)
                    } else {
                        Vec::new()
                    }
                })
                .collect();
            let mut next = vec![false; blocks.len()];
            let mut any = false;
            for (&b, up) in blocks.iter().zip(&updates) {
                if up.is_empty() {
                    continue;
                }
                any = true;
                for (_, slot) in self.index.blocks_around(b) {
                    next[slot] = true;
                }
            }
            if !any {
                break;
            }
            for (u, id, d) in updates.into_iter().flatten() {
                near[u as usize] = id;
                best[u as usize] = d;
            }
            todo = next;
        }
        near
    }

    /// One Jacobi pass over the region voxels of block `b` (stored in `slot`): each takes the nearest of its own
    /// candidate and its 26 neighbours'. Returns the changes (voxel, sample, squared distance).
    fn pull_block(
        &self,
        b: [usize; 3],
        slot: usize,
        near: &[u32],
        best: &[f64],
        positions: &[DVec3],
    ) -> Vec<(u32, u32, f64)> {
        const T: usize = BLOCK + 2;
        let origin = [b[0] * BLOCK, b[1] * BLOCK, b[2] * BLOCK];
        let own = self.index.block_entries(slot);
        if own.iter().all(|&u| u == NONE) {
            return Vec::new();
        }
        // Candidates of the block and a one-voxel apron (NONE outside the region), copied from
        // the 27 blocks around: along each axis the neighbour's last layer, the block, the
        // next one's first layer.
        let mut tile = [NONE; T * T * T];
        let span = |d: usize| match d {
            0 => (BLOCK - 1..BLOCK, 0),
            1 => (0..BLOCK, 1),
            _ => (0..1, BLOCK + 1),
        };
        for ([dx, dy, dz], slot) in self.index.blocks_around(b) {
            let entries = self.index.block_entries(slot);
            let ((xs, tx), (ys, ty), (zs, tz)) = (span(dx), span(dy), span(dz));
            for (oz, z) in zs.enumerate() {
                for (oy, y) in ys.clone().enumerate() {
                    for (ox, x) in xs.clone().enumerate() {
                        let u = entries[x + BLOCK * (y + BLOCK * z)];
                        if u != NONE {
                            tile[(tx + ox) + T * ((ty + oy) + T * (tz + oz))] = near[u as usize];
                        }
                    }
                }
            }
        }
        let offsets: [isize; 26] = {
            let mut o = [0isize; 26];
            let mut k = 0;
            for dz in -1isize..=1 {
                for dy in -1isize..=1 {
                    for dx in -1isize..=1 {
                        if (dx, dy, dz) != (0, 0, 0) {
                            o[k] = dx + T as isize * (dy + T as isize * dz);
                            k += 1;
                        }
                    }
                }
            }
            o
        };
        let mut out = Vec::new();
        for lz in 0..BLOCK {
            for ly in 0..BLOCK {
                for lx in 0..BLOCK {
                    let u = own[lx + BLOCK * (ly + BLOCK * lz)];
                    if u == NONE {
                        continue;
                    }
                    let (i, j, k) = (origin[0] + lx, origin[1] + ly, origin[2] + lz);
                    let p = DVec3::new(
                        i as f64 * self.s[0],
                        j as f64 * self.s[1],
                        k as f64 * self.s[2],
                    );
                    let (mut id, mut d) = (near[u as usize], best[u as usize]);
                    let t = ((lx + 1) + T * ((ly + 1) + T * (lz + 1))) as isize;
                    for off in offsets {
                        let cand = tile[(t + off) as usize];
                        if cand == NONE || cand == id {
                            continue;
                        }
                        let dc = (p - positions[cand as usize]).length_squared();
                        if dc < d {
                            d = dc;
                            id = cand;
                        }
                    }
                    if id != near[u as usize] {
                        out.push((u, id, d));
                    }
                }
            }
        }
        out
    }

    /// Values from distances: `d + shift`, with the mask's sign and at least `margin` in size
    /// (off the band: the fixed values; on it: a feasible starting point).
    pub(super) fn shifted(&self, dist: &[f64], shift: f64, margin: f64) -> Vec<f64> {
        (0..self.len())
            .into_par_iter()
            .map(|u| {
                let sg = self.sigma(u);
                sg * (sg * (dist[u] + shift)).max(margin)
            })
            .collect()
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

    /// The signed distance of every region voxel to its nearest sample: to the sample's tangent
    /// plane where it has a normal (and the plane is not far off the direction to the sample),
    /// else to the point; with the mask's sign.
    pub(super) fn signed_distances(&self, samples: &[Sample], near: &[u32]) -> Vec<f64> {
        (0..self.len())
            .into_par_iter()
            .map(|u| {
                let sg = self.sigma(u);
                let id = near[u];
                if id == NONE {
                    return sg * 1e3;
                }
                let smp = &samples[id as usize];
                let r = self.position(u) - smp.pos;
                let pp = r.length();
                if smp.normal != DVec3::ZERO {
                    let pl = r.dot(smp.normal);
                    if pl * sg > 0.5 * pp {
                        return pl;
                    }
                }
                sg * pp
            })
            .collect()
    }
}
