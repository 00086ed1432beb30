//! The smooth field's operator on its band, laid out for speed: the region's voxels in raster
//! order, cut into runs along x whose ±y and ±z neighbours sit at fixed offsets, so the
//! Laplacian is a few contiguous slices added per run (no neighbour index per voxel; the loops
//! vectorise). The band keeps its grouped order (unknowns, term voxels, rim) for everything
//! else; this layout is only what the operator reads and writes. Units as in the parent module.
//!
//! Why the offsets are constant along a run: every 6-neighbour of a term voxel lies in the
//! region, so the voxels next to a run of term voxels in the row above (or below, or the
//! neighbouring slices) are consecutive voxels of the region, and consecutive in raster order.
//! The same holds for runs of unknowns, whose neighbours are term voxels.

use super::band::CHUNK;
use super::vector::{self, Kernel, Vector};
use rayon::prelude::*;
use std::ops::{Add, Mul, Range, Sub};

/// The precision the operator runs in: `f64` for the fields (gradient from scratch, energy),
/// `f32` for the solver's iteration (`mprgp`).
pub(super) trait Real:
    Copy + Default + Send + Sync + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self>
{
    fn of(v: f64) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn of(v: f64) -> f64 {
        v
    }
}

impl Real for f32 {
    #[inline(always)]
    fn of(v: f64) -> f32 {
        v as f32
    }
}

/// A run of consecutive region voxels along x.
#[derive(Debug, Clone, Copy)]
pub(super) struct Run {
    /// Raster index of its first voxel.
    pub(super) raster: u32,
    /// Index of its first voxel among the unknowns (runs of unknowns only).
    pub(super) compact: u32,
    pub(super) len: u32,
    /// Raster offsets of the −y, +y, −z, +z neighbours.
    pub(super) offsets: [i32; 4],
}

/// Runs processed together (one parallel task; the sums are added in chunk order, so the
/// result does not depend on the thread count), and the part of the output they own.
#[derive(Debug, Clone)]
struct Chunk {
    runs: Range<usize>,
    out: Range<usize>,
    /// The raster range its runs lie in (the chunks' ranges tile the raster order).
    raster: Range<usize>,
}

/// The edge term `λ w (x_a + x_b)²` of one unknown: its index, the region indices (band order)
/// of its 6 neighbours and the weight `λ max(thin_a, thin_b)` of each (0 where there is no term).
#[derive(Debug, Clone, Copy)]
pub(super) struct EdgeTerm {
    pub(super) compact: u32,
    pub(super) neighbours: [u32; 6],
    pub(super) weights: [f64; 6],
    /// The unknown is inside (each edge's energy is counted once, from its inside end).
    pub(super) inside: bool,
}

/// One edge of an edge term as the operator reads it: `y[compact] += weight (x[a] + x[b])`
/// (raster indices), sorted by `compact`; the flat form of [`EdgeTerm`] (one indirection and
/// a quarter of the bytes less per application, which thin structures have many of).
#[derive(Debug, Clone, Copy)]
struct EdgePair {
    compact: u32,
    a: u32,
    b: u32,
    weight: f64,
}

/// The operator's layout.
pub(super) struct Stencil {
    /// Region voxels.
    pub(super) raster_len: usize,
    /// Raster index of each region voxel, in the band's grouped order.
    pub(super) raster_of: Vec<u32>,
    /// The region voxel (grouped order) at each raster index: the inverse of `raster_of`.
    grouped_of: Vec<u32>,
    term_runs: Vec<Run>,
    term_chunks: Vec<Chunk>,
    unknown_runs: Vec<Run>,
    unknown_chunks: Vec<Chunk>,
    /// The thin structures' edge terms, sorted by unknown.
    pub(super) edges: Vec<EdgeTerm>,
    /// The same edges, flat, for the operator.
    edge_pairs: Vec<EdgePair>,
    w: [f64; 3],
    c0: f64,
}

/// Scratch vectors in raster order.
pub(super) struct Scratch<T> {
    /// The operand (zero off the unknowns when it is a direction).
    pub(super) x: Vec<T>,
    /// Its Laplacian at the term voxels (zero elsewhere).
    pub(super) q: Vec<T>,
}

impl Stencil {
    /// `voxel`: the band's region voxels in grouped order (`n_unknown` unknowns, then term
    /// voxels up to `n_term`, then the rim).
    pub(super) fn new(
        dims: [usize; 3],
        voxel: &[u32],
        n_unknown: usize,
        n_term: usize,
        w: [f64; 3],
        mut edges: Vec<EdgeTerm>,
    ) -> Stencil {
        let [nx, ny, _] = dims;
        let n = voxel.len();
        // Region voxels in raster order, with their class (0 unknown, 1 term, 2 rim) and their
        // index among the unknowns.
        let order = merge_groups(voxel, [0, n_unknown, n_term, n]);
        let mut raster_of = vec![0u32; n];
        for (r, &u) in order.iter().enumerate() {
            raster_of[u as usize] = r as u32;
        }
        let class = |r: usize| {
            let u = order[r] as usize;
            if u < n_unknown {
                0
            } else if u < n_term {
                1
            } else {
                2
            }
        };
        let vox = |r: usize| voxel[order[r] as usize] as usize;
        // Raster index of voxel `v` of the region (binary search in raster order).
        let sorted: Vec<u32> = order.par_iter().map(|&u| voxel[u as usize]).collect();
        let raster = |v: usize| -> i64 {
            match sorted.binary_search(&(v as u32)) {
                Ok(r) => r as i64,
                Err(_) => unreachable!("a stencil neighbour outside the region"),
            }
        };
        // A run starts where a voxel of the classes up to `max_class` does not continue the
        // one before it along x; the starts are found, and each run is built, in parallel.
        let runs_of = |max_class: u8| -> Vec<Run> {
            let member = |r: usize| class(r) <= max_class;
            let continues = |r: usize| r > 0 && member(r - 1) && vox(r) == vox(r - 1) + 1;
            let starts: Vec<usize> = (0..n)
                .into_par_iter()
                .with_min_len(CHUNK)
                .filter(|&r| member(r) && !continues(r))
                .collect();
            starts
                .par_iter()
                .map(|&start| {
                    let mut r = start + 1;
                    while r < n && member(r) && continues(r) {
                        r += 1;
                    }
                    let v = vox(start);
                    let s = start as i64;
                    Run {
                        raster: start as u32,
                        compact: if max_class == 0 {
                            order[start]
                        } else {
                            u32::MAX
                        },
                        len: (r - start) as u32,
                        offsets: [
                            (raster(v - nx) - s) as i32,
                            (raster(v + nx) - s) as i32,
                            (raster(v - nx * ny) - s) as i32,
                            (raster(v + nx * ny) - s) as i32,
                        ],
                    }
                })
                .collect()
        };
        let term_runs = runs_of(1);
        let unknown_runs = runs_of(0);
        let term_chunks = chunks(&term_runs, |run| run.raster as usize, n, n);
        let unknown_chunks = chunks(&unknown_runs, |run| run.compact as usize, n_unknown, n);
        edges.sort_unstable_by_key(|e| e.compact);
        let edge_pairs = edges
            .iter()
            .flat_map(|e| {
                let a = raster_of[e.compact as usize];
                let b = e.neighbours.map(|nb| raster_of[nb as usize]);
                (0..6)
                    .filter(|&k| e.weights[k] != 0.0)
                    .map(move |k| EdgePair {
                        compact: e.compact,
                        a,
                        b: b[k],
                        weight: e.weights[k],
                    })
            })
            .collect();
        Stencil {
            raster_len: n,
            raster_of,
            grouped_of: order,
            term_runs,
            term_chunks,
            unknown_runs,
            unknown_chunks,
            edges,
            edge_pairs,
            w,
            c0: 2.0 * (w[0] + w[1] + w[2]),
        }
    }

    pub(super) fn scratch<T: Real>(&self) -> Scratch<T> {
        Scratch {
            x: vec![T::default(); self.raster_len],
            q: vec![T::default(); self.raster_len],
        }
    }

    /// Write the unknowns `p` into raster vector `x` (its other entries untouched).
    pub(super) fn scatter<T: Real>(&self, p: &[T], x: &mut [T]) {
        let mut parts = Vec::with_capacity(self.unknown_chunks.len());
        let mut rest = x;
        for c in &self.unknown_chunks {
            let (head, tail) = rest.split_at_mut(c.raster.len());
            parts.push(head);
            rest = tail;
        }
        self.unknown_chunks
            .par_iter()
            .zip(parts)
            .for_each(|(chunk, out)| {
                for run in &self.unknown_runs[chunk.runs.clone()] {
                    let (r, c, len) = (run.raster as usize, run.compact as usize, run.len as usize);
                    let r = r - chunk.raster.start;
                    out[r..r + len].copy_from_slice(&p[c..c + len]);
                }
            });
    }

    /// `x` in raster order from the unknowns `f` and the fixed values `fixed` (grouped order,
    /// read off the unknowns).
    pub(super) fn gather_full(&self, f: &[f64], fixed: &[f64], n_unknown: usize, x: &mut [f64]) {
        self.set_fixed(n_unknown, x, |u| fixed[u]);
        self.scatter(f, x);
    }

    /// Zero `x` off the unknowns (undoes [`Stencil::gather_full`]'s fixed values).
    pub(super) fn clear_fixed(&self, n_unknown: usize, x: &mut [f64]) {
        self.set_fixed(n_unknown, x, |_| 0.0);
    }

    /// `x[r] = value(u)` at the raster index `r` of every region voxel `u` off the unknowns.
    fn set_fixed(&self, n_unknown: usize, x: &mut [f64], value: impl Fn(usize) -> f64 + Sync) {
        x.par_iter_mut()
            .zip(&self.grouped_of)
            .with_min_len(CHUNK)
            .for_each(|(x, &u)| {
                if u as usize >= n_unknown {
                    *x = value(u as usize);
                }
            });
    }

    /// `q = Δx` at the term voxels.
    pub(super) fn laplacian<T: Real>(&self, x: &[T], q: &mut [T]) {
        let (w, c0) = (self.w.map(T::of), T::of(self.c0));
        let outs = split_by(q, &self.term_chunks);
        self.term_chunks
            .par_iter()
            .zip(outs)
            .for_each(|(chunk, out)| {
                vector::run(LaplacianRuns {
                    runs: &self.term_runs[chunk.runs.clone()],
                    by_unknown: false,
                    base: chunk.out.start,
                    x,
                    w,
                    c0,
                    out,
                })
            });
    }

    /// `y = Δᵀq` (plus the edge term of `x`, raster order) on the unknowns; then `per_chunk`
    /// on each chunk of `y` (its entries, their first index) while it is in the cache, its
    /// answers in chunk order.
    pub(super) fn laplacian_t<T: Real, R: Send>(
        &self,
        q: &[T],
        x: &[T],
        y: &mut [T],
        per_chunk: impl Fn(&[T], usize) -> R + Sync,
    ) -> Vec<R> {
        let (w, c0) = (self.w.map(T::of), T::of(self.c0));
        let outs = split_by(y, &self.unknown_chunks);
        self.unknown_chunks
            .par_iter()
            .zip(outs)
            .map(|(chunk, out)| {
                let base = chunk.out.start;
                vector::run(LaplacianRuns {
                    runs: &self.unknown_runs[chunk.runs.clone()],
                    by_unknown: true,
                    base,
                    x: q,
                    w,
                    c0,
                    out: &mut *out,
                });
                let from = self
                    .edge_pairs
                    .partition_point(|e| (e.compact as usize) < chunk.out.start);
                for e in self.edge_pairs[from..]
                    .iter()
                    .take_while(|e| (e.compact as usize) < chunk.out.end)
                {
                    let o = &mut out[e.compact as usize - base];
                    *o = *o + T::of(e.weight) * (x[e.a as usize] + x[e.b as usize]);
                }
                per_chunk(out, base)
            })
            .collect()
    }

    /// `Σ_T q² + Σ_edges w (x_a + x_b)²` (each edge from its inside unknown).
    pub(super) fn energy(&self, x: &[f64], q: &[f64]) -> f64 {
        let smooth: f64 = self
            .term_chunks
            .par_iter()
            .map(|chunk| {
                let mut s = 0.0;
                for run in &self.term_runs[chunk.runs.clone()] {
                    let r = run.raster as usize;
                    s += q[r..r + run.len as usize]
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>();
                }
                s
            })
            .collect::<Vec<_>>()
            .iter()
            .sum();
        let edges: f64 = self
            .edges
            .iter()
            .filter(|e| e.inside)
            .map(|e| {
                let at = |u: u32| x[self.raster_of[u as usize] as usize];
                let xa = at(e.compact);
                (0..6)
                    .map(|k| {
                        let t = xa + at(e.neighbours[k]);
                        e.weights[k] * t * t
                    })
                    .sum::<f64>()
            })
            .sum();
        smooth + edges
    }
}

/// The indices of `voxel` in the order of its values, where `voxel[bounds[g]..bounds[g + 1]]`
/// are three ascending groups of distinct values: a merge, linear in the region.
pub(super) fn merge_groups(voxel: &[u32], bounds: [usize; 4]) -> Vec<u32> {
    let mut at = [bounds[0], bounds[1], bounds[2]];
    let mut order = Vec::with_capacity(bounds[3] - bounds[0]);
    loop {
        // The group whose next value is least (an exhausted group offers u64::MAX).
        let next = |g: usize| {
            if at[g] < bounds[g + 1] {
                u64::from(voxel[at[g]])
            } else {
                u64::MAX
            }
        };
        let (a, b, c) = (next(0), next(1), next(2));
        let g = if a <= b && a <= c {
            0
        } else if b <= c {
            1
        } else {
            2
        };
        if next(g) == u64::MAX {
            return order;
        }
        order.push(at[g] as u32);
        at[g] += 1;
    }
}

/// The Laplacian of `x` at one chunk's runs, written into `out` (the chunk's part of the output,
/// from index `base`): by raster index for [`Stencil::laplacian`]'s term runs, by unknown index
/// for [`Stencil::laplacian_t`]'s unknown runs. A [`Kernel`] without vectors of its own: where
/// [`vector::run`] enables AVX, the loops of [`laplacian_run`] vectorise 8 lanes wide.
struct LaplacianRuns<'a, T> {
    runs: &'a [Run],
    /// Whether `out` is indexed by unknown (`Run::compact`) rather than by raster index.
    by_unknown: bool,
    base: usize,
    x: &'a [T],
    w: [T; 3],
    c0: T,
    out: &'a mut [T],
}

impl<T: Real> Kernel for LaplacianRuns<'_, T> {
    type Output = ();
    #[inline(always)]
    fn run<V: Vector>(self) {
        for run in self.runs {
            let r = run.raster as usize;
            let o = if self.by_unknown {
                run.compact as usize
            } else {
                r
            } - self.base;
            let dst = &mut self.out[o..o + run.len as usize];
            laplacian_run(self.x, r, run, self.w, self.c0, dst);
        }
    }
}

/// `dst[t] = (Δx)` at the run's voxels: contiguous slices, so the loop vectorises.
#[inline(always)]
fn laplacian_run<T: Real>(x: &[T], r: usize, run: &Run, w: [T; 3], c0: T, dst: &mut [T]) {
    let len = dst.len();
    let at = |off: i32| &x[(r as i64 + off as i64) as usize..][..len];
    let (xm, xc, xp) = (at(-1), at(0), at(1));
    let (ym, yp, zm, zp) = (
        at(run.offsets[0]),
        at(run.offsets[1]),
        at(run.offsets[2]),
        at(run.offsets[3]),
    );
    for t in 0..len {
        dst[t] =
            w[0] * (xm[t] + xp[t]) + w[1] * (ym[t] + yp[t]) + w[2] * (zm[t] + zp[t]) - c0 * xc[t];
    }
}

/// Group runs into chunks of about [`CHUNK`] voxels; chunk `i` owns the output range from its
/// first run's start (`start_of`) to the next chunk's (the last one to `len`).
fn chunks(
    runs: &[Run],
    start_of: impl Fn(&Run) -> usize,
    len: usize,
    raster_len: usize,
) -> Vec<Chunk> {
    let mut out = Vec::new();
    let mut first = 0;
    let mut size = 0;
    for (i, run) in runs.iter().enumerate() {
        size += run.len as usize;
        if size >= CHUNK || i + 1 == runs.len() {
            out.push(Chunk {
                runs: first..i + 1,
                out: 0..0,
                raster: 0..0,
            });
            first = i + 1;
            size = 0;
        }
    }
    let starts = |at: &dyn Fn(&Run) -> usize| -> Vec<usize> {
        out.iter()
            .enumerate()
            .map(|(i, c)| if i == 0 { 0 } else { at(&runs[c.runs.start]) })
            .collect()
    };
    let (outs, rasters) = (starts(&start_of), starts(&|r: &Run| r.raster as usize));
    for (i, c) in out.iter_mut().enumerate() {
        c.out = outs[i]..outs.get(i + 1).copied().unwrap_or(len);
        c.raster = rasters[i]..rasters.get(i + 1).copied().unwrap_or(raster_len);
    }
    out
}

/// `v` cut into the chunks' output ranges (which tile it in order).
fn split_by<'a, T>(mut v: &'a mut [T], chunks: &[Chunk]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(chunks.len());
    for c in chunks {
        let (head, tail) = v.split_at_mut(c.out.len());
        out.push(head);
        v = tail;
    }
    out
}
