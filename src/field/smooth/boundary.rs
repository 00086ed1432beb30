//! The band's boundary values: for every region voxel the nearest surface sample (closest-point
//! propagation) and the signed distance to it, shifted by the volume matching. Units as in the
//! parent module (physical, smallest spacing = 1).

use super::band::{Band, NONE};
use super::samples::Sample;
use glam::DVec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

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
        let [nx, ny, nz] = self.dims;
        // The region indices of the 26 neighbours of region voxel u (NONE where outside).
        let neighbours = |u: usize| {
            let c = self.coords(u);
            let mut out = [NONE; 26];
            let mut k = 0;
            for dk in -1i64..=1 {
                for dj in -1i64..=1 {
                    for di in -1i64..=1 {
                        if (di, dj, dk) == (0, 0, 0) {
                            continue;
                        }
                        let (a, b, e) = (c[0] as i64 + di, c[1] as i64 + dj, c[2] as i64 + dk);
                        if a >= 0
                            && b >= 0
                            && e >= 0
                            && a < nx as i64
                            && b < ny as i64
                            && e < nz as i64
                        {
                            out[k] = self.index.at(a as usize, b as usize, e as usize);
                        }
                        k += 1;
                    }
                }
            }
            out
        };
        // The best of a voxel's own candidate and its neighbours' (None: no better one).
        let pull = |u: usize, near: &[u32], best: &[f64]| -> Option<(u32, u32, f64)> {
            let p = self.position(u);
            let (mut id, mut d) = (near[u], best[u]);
            for w in neighbours(u) {
                if w == NONE {
                    continue;
                }
                let cand = near[w as usize];
                if cand == NONE || cand == id {
                    continue;
                }
                let dc = (p - samples[cand as usize].pos).length_squared();
                if dc < d {
                    d = dc;
                    id = cand;
                }
            }
            (id != near[u]).then_some((u as u32, id, d))
        };
        // Propagate until nothing changes. Without a start, from the seeds outwards: each pass
        // re-pulls only the neighbours of what changed in the last (a wavefront). With one, a
        // full pass first (every sample moved a little), then the same.
        let seeds: Vec<u32> = (0..n as u32)
            .into_par_iter()
            .filter(|&u| near[u as usize] != NONE)
            .collect();
        let mut changed: Option<Vec<u32>> = start.is_none().then_some(seeds);
        let dirty: Vec<AtomicBool> = (0..n).map(|_| AtomicBool::new(false)).collect();
        for _ in 0..64 {
            let updates: Vec<(u32, u32, f64)> = match &changed {
                Some(list) => {
                    // Each neighbour once (the claim on `dirty` decides which task takes it; the
                    // pulls read the last pass's state, so the result does not depend on it).
                    let todo: Vec<u32> = list
                        .par_iter()
                        .flat_map_iter(|&w| {
                            neighbours(w as usize).into_iter().filter(|&u| {
                                u != NONE && !dirty[u as usize].swap(true, Ordering::Relaxed)
                            })
                        })
                        .collect();
                    todo.par_iter()
                        .for_each(|&u| dirty[u as usize].store(false, Ordering::Relaxed));
                    todo.par_iter()
                        .filter_map(|&u| pull(u as usize, &near, &best))
                        .collect()
                }
                None => (0..n)
                    .into_par_iter()
                    .filter_map(|u| pull(u, &near, &best))
                    .collect(),
            };
            if updates.is_empty() {
                break;
            }
            let mut list = Vec::with_capacity(updates.len());
            for (u, id, d) in updates {
                near[u as usize] = id;
                best[u as usize] = d;
                list.push(u);
            }
            changed = Some(list);
        }
        near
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
