//! Samples of the surface on the grid edges between inside and outside voxels: the voxel faces
//! (round 0) or the tricubic interpolant's roots with its gradient, and what they measure (area,
//! the enclosed volume along the grid lines).

use super::band::{Band, CHUNK, NONE};
use super::region_index::RegionIndex;
use crate::field::block_grid::BlockGrid;
use crate::interp::{hermite_weights, hermite_weights_derivative};
use crate::volume::Mask;
use glam::DVec3;
use rayon::prelude::*;

// ---------------------------------------------------------------------------------------------
// Samples of the surface on grid edges.

/// A point of the surface on a grid edge between an inside and an outside voxel.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    /// Physical position (smallest spacing = 1).
    pub(super) pos: DVec3,
    /// Physical unit normal (outward), or zero when unknown.
    pub(super) normal: DVec3,
    /// Region indices of the edge's two voxels.
    pub(super) ends: [u32; 2],
    /// The edge's axis.
    pub(super) axis: u8,
}

/// An edge of the grid between an inside and an outside voxel, both in the region.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct BoundaryEdge {
    /// The lower voxel's index.
    pub(super) voxel: u32,
    /// The edge's axis.
    pub(super) axis: u8,
    /// Region indices of the lower and the upper voxel.
    pub(super) ends: [u32; 2],
}

/// Every [`BoundaryEdge`] of the region, in region order (then axis order): what every round's
/// samples are taken on.
pub(super) fn boundary_edges(
    mask: &Mask,
    voxel: &[u32],
    index: &RegionIndex,
    dims: [usize; 3],
) -> Vec<BoundaryEdge> {
    let [nx, ny, _] = dims;
    let stride = [1, nx, nx * ny];
    voxel
        .par_iter()
        .enumerate()
        .flat_map_iter(|(u, &v)| {
            let v = v as usize;
            let c = [v % nx, (v / nx) % ny, v / (nx * ny)];
            (0..3).filter_map(move |a| {
                if c[a] + 1 >= dims[a] {
                    return None;
                }
                let w = v + stride[a];
                let upper = index[w];
                (mask.inside[v] != mask.inside[w] && upper != NONE).then_some(BoundaryEdge {
                    voxel: v as u32,
                    axis: a as u8,
                    ends: [u as u32, upper],
                })
            })
        })
        .collect()
}

/// For every boundary edge, the boundary edges near it: those incident to its two voxels or to
/// their 6-neighbours (itself left out), as one flat list with offsets. A surface sample's
/// neighbours on the surface lie on them, which is what [`Band::climb_nearest`] walks.
pub(super) struct EdgeNeighbours {
    /// Edge `e`'s neighbours are `ids[offsets[e]..offsets[e + 1]]`, ascending.
    offsets: Vec<u32>,
    ids: Vec<u32>,
}

impl EdgeNeighbours {
    pub(super) fn new(
        edges: &[BoundaryEdge],
        index: &RegionIndex,
        region_len: usize,
        dims: [usize; 3],
    ) -> EdgeNeighbours {
        let [nx, ny, _] = dims;
        // The edges incident to each region voxel.
        let mut start = vec![0u32; region_len + 1];
        for &u in edges.iter().flat_map(|e| &e.ends) {
            start[u as usize + 1] += 1;
        }
        for u in 0..region_len {
            start[u + 1] += start[u];
        }
        let mut fill = start.clone();
        let mut incident = vec![0u32; start[region_len] as usize];
        for (e, edge) in edges.iter().enumerate() {
            for &u in &edge.ends {
                incident[fill[u as usize] as usize] = e as u32;
                fill[u as usize] += 1;
            }
        }
        let incident_to =
            |u: u32| &incident[start[u as usize] as usize..start[u as usize + 1] as usize];
        // Per chunk of edges: their lists one after the other, and each list's length (no
        // allocation per edge).
        let chunks: Vec<(Vec<u32>, Vec<u32>)> = edges
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, chunk)| {
                let (mut ids, mut lens) = (Vec::with_capacity(chunk.len() * 12), Vec::new());
                let mut near = Vec::with_capacity(96);
                for (o, edge) in chunk.iter().enumerate() {
                    let e = (c * CHUNK + o) as u32;
                    near.clear();
                    let v = edge.voxel as usize;
                    let mut at = [v % nx, (v / nx) % ny, v / (nx * ny)];
                    for (end, u) in edge.ends.into_iter().enumerate() {
                        if end == 1 {
                            at[edge.axis as usize] += 1;
                        }
                        near.extend_from_slice(incident_to(u));
                        for a in 0..3 {
                            let mut q = at;
                            for step in [-1i64, 1] {
                                let x = at[a] as i64 + step;
                                if x < 0 || x as usize >= dims[a] {
                                    continue;
                                }
                                q[a] = x as usize;
                                // Beyond the stored blocks the index answers NONE.
                                let w = index.at(q[0], q[1], q[2]);
                                if w != NONE {
                                    near.extend_from_slice(incident_to(w));
                                }
                            }
                        }
                    }
                    near.sort_unstable();
                    near.dedup();
                    let before = ids.len();
                    ids.extend(near.iter().filter(|&&o| o != e));
                    lens.push((ids.len() - before) as u32);
                }
                (ids, lens)
            })
            .collect();
        let mut offsets = Vec::with_capacity(edges.len() + 1);
        offsets.push(0u32);
        for len in chunks.iter().flat_map(|(_, lens)| lens) {
            offsets.push(offsets[offsets.len() - 1] + len);
        }
        let ids = chunks
            .iter()
            .map(|(ids, _)| ids.as_slice())
            .collect::<Vec<_>>()
            .concat();
        EdgeNeighbours { offsets, ids }
    }

    /// The boundary edges near edge `e`.
    #[inline]
    pub(super) fn of(&self, e: u32) -> &[u32] {
        &self.ids[self.offsets[e as usize] as usize..self.offsets[e as usize + 1] as usize]
    }
}

/// Round 0: the centres of the faces between inside and outside voxels, without normals.
pub(super) fn face_samples(band: &Band) -> Vec<Sample> {
    band.boundary
        .par_iter()
        .map(|e| {
            let a = e.axis as usize;
            let mut pos = band.position(e.ends[0] as usize);
            pos[a] += 0.5 * band.s[a];
            Sample {
                pos,
                normal: DVec3::ZERO,
                ends: e.ends,
                axis: a as u8,
            }
        })
        .collect()
}

/// The zero of the tricubic interpolant on every boundary edge, with its gradient there. On a
/// grid edge the interpolant is the cubic Hermite of the two end values and central-difference
/// derivatives; its cross derivatives are Hermite interpolations of the first and mixed
/// differences.
pub(super) fn edge_samples(band: &Band, grid: &BlockGrid<f32>) -> Vec<Sample> {
    let n = band.dims;
    // Offsets from a voxel.
    let unit = |b: usize, s: isize| {
        let mut o = [0isize; 3];
        o[b] = s;
        o
    };
    let plus = |p: [isize; 3], q: [isize; 3]| [p[0] + q[0], p[1] + q[1], p[2] + q[2]];
    band.boundary
        .par_iter()
        .map(|e| {
            let a = e.axis as usize;
            let u = e.ends[0] as usize;
            let c = band.coords(u);
            // By coordinates from the edge's first voxel: a voxel index would cost three
            // divisions per value read.
            let f = |o: [isize; 3]| {
                let at = |b: usize| c[b].wrapping_add_signed(o[b]);
                f64::from(grid.at(at(0), at(1), at(2)))
            };
            let (v, w) = ([0isize; 3], unit(a, 1));
            // The stencil reaches one voxel beyond both ends along the edge and across it; at
            // the grid border take the linear crossing, without a normal.
            if (0..3).any(|b| c[b] == 0 || c[b] + 1 + usize::from(b == a) >= n[b]) {
                let mut pos = band.position(u);
                pos[a] += f(v) / (f(v) - f(w)) * band.s[a];
                return Sample {
                    pos,
                    normal: DVec3::ZERO,
                    ends: e.ends,
                    axis: a as u8,
                };
            }
            let d1 =
                |x: [isize; 3], b: usize| 0.5 * (f(plus(x, unit(b, 1))) - f(plus(x, unit(b, -1))));
            let (fa, fb) = (f(v), f(w));
            let (da, db) = (d1(v, a), d1(w, a));
            let h = |t: f64| {
                let hw = hermite_weights(t);
                hw[0][0] * fa + hw[1][0] * fb + hw[0][1] * da + hw[1][1] * db
            };
            let hd = |t: f64| {
                let hw = hermite_weights_derivative(t);
                hw[0][0] * fa + hw[1][0] * fb + hw[0][1] * da + hw[1][1] * db
            };
            let t = bracketed_root(h, hd, fa, fb);
            let hw = hermite_weights(t);
            let mut grad = [0.0; 3];
            grad[a] = hd(t);
            for (b, gb) in grad.iter_mut().enumerate() {
                if b == a {
                    continue;
                }
                let (pa, ma, pb, mb) = (unit(a, 1), unit(a, -1), unit(b, 1), unit(b, -1));
                let mixed = |x: [isize; 3]| {
                    0.25 * ((f(plus(plus(x, pa), pb)) - f(plus(plus(x, pa), mb)))
                        - (f(plus(plus(x, ma), pb)) - f(plus(plus(x, ma), mb))))
                };
                *gb = hw[0][0] * d1(v, b)
                    + hw[1][0] * d1(w, b)
                    + hw[0][1] * mixed(v)
                    + hw[1][1] * mixed(w);
            }
            let s = band.s;
            let gp = DVec3::new(grad[0] / s[0], grad[1] / s[1], grad[2] / s[2]);
            let mut pos = band.position(u);
            pos[a] += t * s[a];
            Sample {
                pos,
                normal: gp.normalize_or_zero(),
                ends: e.ends,
                axis: a as u8,
            }
        })
        .collect()
}

/// The root in [0, 1] of `h` with `h(0) = f0` and `h(1) = f1` of opposite signs: Newton steps
/// kept inside the bracket, bisection when a step leaves it.
pub(super) fn bracketed_root(
    h: impl Fn(f64) -> f64,
    hd: impl Fn(f64) -> f64,
    f0: f64,
    f1: f64,
) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let neg_at_lo = f0 < 0.0;
    let mut t = f0 / (f0 - f1);
    for _ in 0..60 {
        let v = h(t);
        if v == 0.0 {
            return t;
        }
        if (v < 0.0) == neg_at_lo {
            lo = t;
        } else {
            hi = t;
        }
        let d = hd(t);
        let mut next = if d != 0.0 { t - v / d } else { f64::NAN };
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        if (next - t).abs() < 1e-13 || hi - lo < 1e-13 {
            return next;
        }
        t = next;
    }
    t
}

/// Surface area from the boundary edges: an edge along axis `a` stands for the dual face of area
/// `s_b s_c`, which the surface crosses with the projected share `|n_a|`.
pub(super) fn area(samples: &[Sample], s: [f64; 3]) -> f64 {
    ordered_sum(samples, |smp| {
        let a = smp.axis as usize;
        smp.normal[a].abs() * s[(a + 1) % 3] * s[(a + 2) % 3]
    })
}

/// `Σ term(sample)` summed per chunk and the chunks in order: the same whatever the thread
/// count (rayon's `sum` adds in an order that depends on how the work was split).
fn ordered_sum(samples: &[Sample], term: impl Fn(&Sample) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = samples
        .par_chunks(CHUNK)
        .map(|c| c.iter().map(&term).sum::<f64>())
        .collect();
    parts.iter().sum()
}

/// Enclosed volume minus the inside voxel count (physical units), measured along the grid lines:
/// along a line of axis `a` the mask's inside runs end at the edge midpoints and the surface's at
/// its crossings, so each crossing adds its outward offset from the midpoint times the dual face
/// `s_b s_c`. The mean over the three axes.
pub(super) fn line_volume_excess(samples: &[Sample], band: &Band, mask: &Mask) -> f64 {
    let s = band.s;
    ordered_sum(samples, |smp| {
        let a = smp.axis as usize;
        let u = smp.ends[0] as usize;
        let t = smp.pos[a] / s[a] - band.coords(u)[a] as f64;
        let exit = mask.inside[band.voxel[u] as usize];
        let offset = if exit { t - 0.5 } else { 0.5 - t } * s[a];
        offset * s[(a + 1) % 3] * s[(a + 2) % 3]
    }) / 3.0
}
