//! The sign-constrained smooth field (issue 6; after Lempitsky, "Surface Extraction from Binary
//! Volumes with Higher-Order Smoothness", CVPR 2010, in the form the issue measured).
//!
//! A binary mask only says which voxel centres are inside. Of the fields with the mask's signs
//! at the voxel centres (f ≤ −m inside, f ≥ +m outside, m = `margin`), this one bends least:
//!
//! - **Unknowns**: f on a narrow band `B`, the voxels with |g| ≤ [`DEFAULT_BAND`] (g: the chamfer
//!   distance of [`super::signed_distance`]), kept 2 voxels clear of the grid border. Off the band
//!   f is fixed: its two-voxel rim carries the boundary values; beyond, `g` is kept (there only
//!   its sign matters to the renderers).
//! - **Energy**: the squared discrete Laplacian `Σ_t (Δf)_t²` over every voxel `t` whose 7-point
//!   stencil touches the band (`T = B ⊕ 1`), second differences `(f₊ − 2f + f₋)/s_a²` in units of
//!   the smallest spacing. Its Hessian on the band is the bi-Laplacian `Δ²`, which is also that
//!   of the full-Hessian energy `Σ f_ab²` with forward mixed differences (the issue found both
//!   give the same figures: on the band they are the same operator).
//! - **Thin structures**: where the structure on one side of the surface is about one voxel
//!   thick (a plate, a rod of radius ≈ 1: no voxel on that side within 2 voxels is deeper than
//!   1–1.5, see [`thinness`]), curvature alone would hug the voxel centres and draw it at half its
//!   thickness. There the energy gets `λ (f_a + f_b)²` on each edge between an inside voxel `a` and
//!   an outside voxel `b`, pulling the crossing towards the edge midpoint, where the mask puts
//!   the surface on average. Smooth shapes have no such voxels and are not affected.
//! - **Solver**: a bound-constrained convex QP, solved matrix-free on the band by MPRGP (Dostál
//!   & Schöberl 2005: conjugate gradients on the free set, proportioning steps that release
//!   constraints), multi-threaded with rayon. Expansion is the projected CG step, whose
//!   projection touches few entries, so the gradient is corrected column by column, and the
//!   conjugate direction is kept within the new face instead of restarted. The band is thin and
//!   clamped on both sides, so `Δ²` is well conditioned there and needs no preconditioner.
//! - **Boundary values and volume matching**: the rim starts as the Euclidean distance to the
//!   faces between inside and outside voxels (closest-point propagation). Then, for
//!   [`DEFAULT_ROUNDS`] rounds, it becomes the signed distance to the current zero set (the roots
//!   of the tricubic interpolant on the grid edges that cross it, with its gradient there; the
//!   distance to the nearest root's tangent plane) plus one constant `C`, and the QP is solved
//!   again from the last solution. `C` integrates the volume error, `C += κ (V − N)/A` (V: the
//!   enclosed volume measured along the grid lines through the interpolant's crossings, N: the
//!   inside voxel count, A: the surface area, κ = [`VOLUME_GAIN`]), within ±[`MAX_SHIFT`]. (A
//!   fresh shift per round, as first tried, leaves the torus +0.6 % too large: the boundary moves
//!   the surface only weakly, so the correction has to accumulate.)
//!
//! Values are in voxels (smallest spacing), negative inside; every voxel centre keeps the mask's
//! sign, at least `margin` from zero.

use super::blocks::ActiveBlocks;
use super::{
    box_counts_sparse, distance_cap, relative_spacing, signed_distance_sparse, signed_distance_with,
};
use crate::interp::{hermite_weights, hermite_weights_derivative};
use crate::progress::{check, Cancelled, NoProgress, Progress};
use crate::volume::Mask;
use glam::DVec3;
use rayon::prelude::*;
use std::time::Instant;

/// Default margin: |f| at voxel centres is at least this, with the mask's sign.
pub const DEFAULT_MARGIN: f64 = 0.03;
/// Default band half-width (voxels): the unknowns are the voxels with |g| ≤ this.
pub const DEFAULT_BAND: f64 = 3.0;
/// Default number of distance-and-volume rounds after the first solve.
pub const DEFAULT_ROUNDS: usize = 4;
/// Gain of the volume integrator.
pub const VOLUME_GAIN: f64 = 2.0;
/// Largest boundary shift (voxels) the volume matching may apply.
pub const MAX_SHIFT: f64 = 0.25;
/// Default weight of the edge term on thin structures.
pub const DEFAULT_THIN_WEIGHT: f64 = 1.0;

/// Core-seconds of the smooth field per surface voxel, measured with `tricast bench-preprocess`
/// on bunny_256, the MNI brain mask, the atlas and a 512³ blob (BENCHMARKS.md, 2-core VM):
/// 0.10–0.20 ms; the upper end.
const CORE_SECONDS_PER_SURFACE_VOXEL: f64 = 1.9e-4;

/// A rough forecast of the smooth field's preprocessing time for a mask with `surface_voxels`
/// (inside voxels with an outside 6-neighbour) on `threads` cores: what the viewer uses to
/// decide whether to show the gray field first.
pub fn expected_seconds(surface_voxels: usize, threads: usize) -> f64 {
    surface_voxels as f64 * CORE_SECONDS_PER_SURFACE_VOXEL / threads.max(1) as f64
}

/// Settings of the smooth field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothOptions {
    /// |f| ≥ margin at voxel centres, with the mask's sign.
    pub margin: f64,
    /// Band half-width in voxels.
    pub band: f64,
    /// Rounds of boundary replacement (distance to the zero set + volume shift) after the
    /// first solve; 0 keeps the distance to the voxel faces.
    pub rounds: usize,
    /// Shift the boundary values so the enclosed volume matches the inside voxel count.
    pub volume_matching: bool,
    /// Stop the last solve when the largest entry of the projected gradient is below this.
    pub tolerance: f64,
    /// The same for the earlier solves (their zero set only feeds the next round's boundary).
    pub intermediate_tolerance: f64,
    /// Weight λ of the edge term `λ (f_a + f_b)²` on boundary edges of thin structures (it
    /// pulls their crossings towards the edge midpoints); 0 turns it off.
    pub thin_weight: f64,
    /// Iteration cap per solve.
    pub max_iterations: usize,
    /// Compute the distance and the band over the whole grid (the reference the sparse path,
    /// which visits only the active blocks near the surface, is tested against).
    pub whole_grid: bool,
    /// Iteration cap of the earlier solves (their zero set only feeds the next round's
    /// boundary, and each round starts from the last one's solution).
    pub intermediate_iterations: usize,
}

impl Default for SmoothOptions {
    fn default() -> Self {
        SmoothOptions {
            margin: DEFAULT_MARGIN,
            band: DEFAULT_BAND,
            rounds: DEFAULT_ROUNDS,
            volume_matching: true,
            tolerance: 5e-5,
            intermediate_tolerance: 5e-4,
            thin_weight: DEFAULT_THIN_WEIGHT,
            max_iterations: 5000,
            intermediate_iterations: 60,
            whole_grid: false,
        }
    }
}

/// What one solve did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RoundReport {
    /// MPRGP iterations (CG, expansion and proportioning steps).
    pub iterations: usize,
    /// Expansion steps among them: CG steps that were projected onto a bound.
    pub expansions: usize,
    /// Applications of the operator.
    pub matvecs: usize,
    /// Energy of the starting point (projected onto the constraints) and of the solution.
    pub initial_energy: f64,
    pub energy: f64,
    /// Largest entry of the projected gradient at the end.
    pub projected_gradient: f64,
    /// Largest constraint violation `m − σf` over the band (≤ 0 when satisfied).
    pub max_violation: f64,
    /// Unknowns at their bound at the end.
    pub active: usize,
    /// Enclosed volume (index voxels) after the solve, along the grid lines.
    pub volume: f64,
    /// Surface area (smallest-spacing units²).
    pub area: f64,
    /// The boundary shift this solve used.
    pub shift: f64,
    pub seconds: f64,
}

/// What [`smooth_field_with`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SmoothReport {
    /// Unknowns (band voxels).
    pub band_voxels: usize,
    /// Band plus its two-voxel rim.
    pub region_voxels: usize,
    /// Inside voxels: the volume target.
    pub target_volume: f64,
    pub rounds: Vec<RoundReport>,
    /// Time spent on the distance `g` and the band, on the solves, on the boundary values.
    pub setup_seconds: f64,
    pub solve_seconds: f64,
    pub boundary_seconds: f64,
    /// Wall time of the whole preprocessing.
    pub seconds: f64,
}

/// The smooth field on the (padded) mask's grid, in voxels, negative inside.
pub fn smooth_field(mask: &Mask, margin: f64) -> Vec<f64> {
    smooth_field_with(
        mask,
        &SmoothOptions {
            margin,
            ..SmoothOptions::default()
        },
    )
    .0
}

/// [`smooth_field`] with every setting exposed, and a report of what the solver did.
pub fn smooth_field_with(mask: &Mask, opts: &SmoothOptions) -> (Vec<f64>, SmoothReport) {
    match smooth_field_progress(mask, opts, &NoProgress) {
        Ok(r) => r,
        Err(Cancelled) => unreachable!("NoProgress never cancels"),
    }
}

/// [`smooth_field_with`] reporting its stages (distance, band, one stage per solve with the
/// iteration cap as its total) and stopping within one iteration of a cancel.
pub fn smooth_field_progress(
    mask: &Mask,
    opts: &SmoothOptions,
    progress: &dyn Progress,
) -> Result<(Vec<f64>, SmoothReport), Cancelled> {
    let t_all = Instant::now();
    let mut out = if opts.whole_grid {
        signed_distance_with(mask, progress)?
    } else {
        let cap = distance_cap(mask, opts.band);
        let blocks = ActiveBlocks::new(mask, cap.ceil() as usize);
        check(progress)?;
        let boxes = box_counts_sparse(mask, &blocks, progress)?;
        signed_distance_sparse(mask, &blocks, &boxes, cap, progress)?
    };
    progress.stage("smooth field: band", 0);
    let band = Band::new(mask, &out, opts.band, opts.thin_weight, opts.whole_grid);
    check(progress)?;

    let mut report = SmoothReport {
        band_voxels: band.n_unknown,
        region_voxels: band.len(),
        target_volume: mask.count_inside() as f64,
        ..SmoothReport::default()
    };
    let m = opts.margin.max(0.0);
    let s = band.s;
    let cell_volume = s[0] * s[1] * s[2];

    // Round 0: Euclidean distance to the faces between inside and outside voxels.
    let faces = face_samples(&band, mask);
    let mut nearest = band.nearest_samples(&faces, None);
    let mut dist = band.signed_distances(&faces, &nearest);
    let mut fixed = band.shifted(&dist, 0.0, m);
    let mut f: Vec<f64> = fixed[..band.n_unknown].to_vec();
    report.setup_seconds = t_all.elapsed().as_secs_f64();
    if band.n_unknown == 0 {
        band.write(&f, &fixed, &mut out);
        report.seconds = t_all.elapsed().as_secs_f64();
        return Ok((out, report));
    }

    let mut shift = 0.0;
    for round in 0..=opts.rounds {
        let t = Instant::now();
        let last = round == opts.rounds;
        let (tol, cap) = if last {
            (opts.tolerance, opts.max_iterations)
        } else {
            (opts.intermediate_tolerance, opts.intermediate_iterations)
        };
        progress.stage(
            &format!("smooth field: solve {}/{}", round + 1, opts.rounds + 1),
            cap as u64,
        );
        let mut rr = solve(&band, &fixed, &mut f, m, tol, cap, progress)?;
        rr.shift = shift;
        report.solve_seconds += t.elapsed().as_secs_f64();
        let tb = Instant::now();
        band.write(&f, &fixed, &mut out);
        let samples = edge_samples(&band, mask, &out);
        rr.volume = report.target_volume + line_volume_excess(&samples, &band, mask) / cell_volume;
        rr.area = area(&samples, s);
        if !last {
            if opts.volume_matching && rr.area > 0.0 {
                shift += VOLUME_GAIN * (rr.volume - report.target_volume) * cell_volume / rr.area;
                shift = shift.clamp(-MAX_SHIFT, MAX_SHIFT);
            }
            // The first round moves the samples from the voxel faces to the interpolant's
            // crossings (and gives them normals): find the nearest ones again. Later rounds
            // move them by small fractions of a voxel along the same edges: keep the
            // assignment (sphere 0.466° against 0.476° with the search every round, and
            // a third of the boundary time on bunny_256).
            if round == 0 {
                nearest = band.nearest_samples(&samples, Some(&nearest));
            }
            dist = band.signed_distances(&samples, &nearest);
            fixed = band.shifted(&dist, shift, m);
        }
        report.boundary_seconds += tb.elapsed().as_secs_f64();
        rr.seconds = t.elapsed().as_secs_f64();
        report.rounds.push(rr);
    }
    band.write(&f, &fixed, &mut out);
    report.seconds = t_all.elapsed().as_secs_f64();
    Ok((out, report))
}

// ---------------------------------------------------------------------------------------------
// The band.

const NONE: u32 = u32::MAX;
const CHUNK: usize = 4096;

/// The region `U = B ⊕ 2` (6-neighbour dilations of the band). Region indices run over the
/// unknowns `B` first, then the rest of the term voxels `T = B ⊕ 1` (whose Laplacian enters the
/// energy), then the rim `U \ T`, each group in raster order; so `u < n_unknown` is an unknown and
/// `u < n_term` a term voxel.
struct Band {
    dims: [usize; 3],
    /// Relative spacing (smallest = 1).
    s: [f64; 3],
    /// `1/s_a²`.
    w: [f64; 3],
    /// `2 Σ w_a`: the centre weight of the Laplacian.
    c0: f64,
    /// Voxel index of each region voxel.
    voxel: Vec<u32>,
    /// The mask's value at each region voxel.
    inside: Vec<bool>,
    /// Region indices of the 6 neighbours (−x, +x, −y, +y, −z, +z) of the term voxels (all in
    /// the region).
    nb: Vec<[u32; 6]>,
    /// Voxel index -> region index (NONE outside).
    index: Vec<u32>,
    n_unknown: usize,
    n_term: usize,
    /// For each unknown, bit k set when neighbour k has the other mask value (a boundary edge)
    /// and the edge term there has a nonzero weight.
    edges: Vec<u8>,
    /// Thinness of each unknown in [0, 1]: 1 where the structure on its side is at most about
    /// one voxel thick (see [`thinness`]).
    thin: Vec<f32>,
    /// Weight of the edge term `λ max(thin_a, thin_b) (f_a + f_b)²` at the boundary edges.
    lambda: f64,
}

impl Band {
    fn new(mask: &Mask, g: &[f64], half_width: f64, lambda: f64, whole_grid: bool) -> Band {
        let dims = mask.dims;
        let [nx, ny, nz] = dims;
        let n = nx * ny * nz;
        assert!(n < NONE as usize, "volume too large for the smooth field");
        let s = relative_spacing(mask);
        let w = [
            1.0 / (s[0] * s[0]),
            1.0 / (s[1] * s[1]),
            1.0 / (s[2] * s[2]),
        ];
        let interior = |i: usize, j: usize, k: usize, r: usize| {
            i >= r && j >= r && k >= r && i + r < nx && j + r < ny && k + r < nz
        };
        // The region lies within `half_width + 2` voxels of the surface's seeds: only the
        // active blocks are visited.
        let reach = if whole_grid {
            nx.max(ny).max(nz)
        } else {
            half_width.ceil() as usize + 2
        };
        let blocks = ActiveBlocks::new(mask, reach);
        let runs: Vec<Vec<(usize, usize)>> = (0..ny * nz)
            .into_par_iter()
            .map(|r| blocks.row_runs(r % ny, r / ny))
            .collect();
        // level: 0 unknown, 1 term, 2 rim, 3 not in the region.
        let mut level = vec![3u8; n];
        level
            .par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, slab)| {
                for j in 0..ny {
                    for &(start, end) in &runs[j + ny * k] {
                        for i in start..end {
                            let v = i + nx * (j + ny * k);
                            if g[v].abs() <= half_width && interior(i, j, k, 2) {
                                slab[i + nx * j] = 0;
                            }
                        }
                    }
                }
            });
        for l in 1..=2u8 {
            let level_ref = &level;
            let grow: Vec<Vec<u32>> = (0..nz)
                .into_par_iter()
                .map(|k| {
                    let mut out = Vec::new();
                    for j in 0..ny {
                        for &(start, end) in &runs[j + ny * k] {
                            for i in start..end {
                                let v = i + nx * (j + ny * k);
                                if level_ref[v] != 3 {
                                    continue;
                                }
                                let prev = |w: usize| level_ref[w] == l - 1;
                                let hit = (i > 0 && prev(v - 1))
                                    || (i + 1 < nx && prev(v + 1))
                                    || (j > 0 && prev(v - nx))
                                    || (j + 1 < ny && prev(v + nx))
                                    || (k > 0 && prev(v - nx * ny))
                                    || (k + 1 < nz && prev(v + nx * ny));
                                if hit {
                                    out.push(v as u32);
                                }
                            }
                        }
                    }
                    out
                })
                .collect();
            for v in grow.into_iter().flatten() {
                level[v as usize] = l;
            }
        }
        let group = |l: u8| -> Vec<u32> {
            (0..nz)
                .into_par_iter()
                .map(|k| {
                    let mut out = Vec::new();
                    for j in 0..ny {
                        for &(start, end) in &runs[j + ny * k] {
                            let row = nx * (j + ny * k);
                            out.extend(
                                (row + start..row + end)
                                    .filter(|&v| level[v] == l)
                                    .map(|v| v as u32),
                            );
                        }
                    }
                    out
                })
                .collect::<Vec<_>>()
                .concat()
        };
        let (g0, g1, g2) = (group(0), group(1), group(2));
        let n_unknown = g0.len();
        let n_term = n_unknown + g1.len();
        let voxel = [g0, g1, g2].concat();
        drop(level);
        let mut index = vec![NONE; n];
        for (u, &v) in voxel.iter().enumerate() {
            index[v as usize] = u as u32;
        }
        let inside: Vec<bool> = voxel.par_iter().map(|&v| mask.inside[v as usize]).collect();
        let nb: Vec<[u32; 6]> = voxel[..n_term]
            .par_iter()
            .map(|&v| {
                // Term voxels are at least one voxel from the grid border.
                let v = v as usize;
                [
                    index[v - 1],
                    index[v + 1],
                    index[v - nx],
                    index[v + nx],
                    index[v - nx * ny],
                    index[v + nx * ny],
                ]
            })
            .collect();
        let edges: Vec<u8> = (0..n_unknown)
            .into_par_iter()
            .map(|u| {
                let mut b = 0u8;
                for (k, &w) in nb[u].iter().enumerate() {
                    if inside[w as usize] != inside[u] {
                        b |= 1 << k;
                    }
                }
                b
            })
            .collect();
        let thin: Vec<f32> = (0..n_unknown)
            .into_par_iter()
            .map(|u| {
                if edges[u] == 0 {
                    0.0
                } else {
                    thinness(mask, g, voxel[u] as usize) as f32
                }
            })
            .collect();
        // Keep only the edges whose term has a weight: on smooth shapes none, so the operator
        // skips the edge term there.
        let weight = |a: usize, b: usize| {
            let tb = if b < n_unknown { thin[b] } else { 0.0 };
            thin[a].max(tb)
        };
        let edges: Vec<u8> = (0..n_unknown)
            .into_par_iter()
            .map(|u| {
                if lambda == 0.0 {
                    return 0;
                }
                let mut b = edges[u];
                for (k, &w) in nb[u].iter().enumerate() {
                    if b & (1 << k) != 0 && weight(u, w as usize) == 0.0 {
                        b &= !(1 << k);
                    }
                }
                b
            })
            .collect();
        Band {
            dims,
            s,
            w,
            c0: 2.0 * (w[0] + w[1] + w[2]),
            voxel,
            inside,
            nb,
            index,
            n_unknown,
            n_term,
            edges,
            thin,
            lambda,
        }
    }

    fn len(&self) -> usize {
        self.voxel.len()
    }

    #[inline]
    fn sigma(&self, u: usize) -> f64 {
        if self.inside[u] {
            -1.0
        } else {
            1.0
        }
    }

    #[inline]
    fn coords(&self, u: usize) -> [usize; 3] {
        let v = self.voxel[u] as usize;
        let [nx, ny, _] = self.dims;
        [v % nx, (v / nx) % ny, v / (nx * ny)]
    }

    /// Physical position (smallest spacing = 1) of region voxel `u`.
    #[inline]
    fn position(&self, u: usize) -> DVec3 {
        let c = self.coords(u);
        DVec3::new(
            c[0] as f64 * self.s[0],
            c[1] as f64 * self.s[1],
            c[2] as f64 * self.s[2],
        )
    }

    /// Write the region's values (`f` on the band, `fixed` elsewhere) into the dense field.
    fn write(&self, f: &[f64], fixed: &[f64], out: &mut [f64]) {
        for (u, &v) in self.voxel.iter().enumerate() {
            out[v as usize] = if u < self.n_unknown { f[u] } else { fixed[u] };
        }
    }

    /// `q = Δx` at the term voxels; `x` covers the whole region (the fixed values or zeros
    /// off the band).
    fn laplacian(&self, x: &[f64], q: &mut [f64]) {
        let (w, c0) = (self.w, self.c0);
        let x = &x[..self.len()];
        q.par_chunks_mut(CHUNK)
            .zip(self.nb.par_chunks(CHUNK))
            .enumerate()
            .for_each(|(c, (chunk, nbs))| {
                for (o, (out, nb)) in chunk.iter_mut().zip(nbs).enumerate() {
                    let u = c * CHUNK + o;
                    let at = |n: u32| x[n as usize];
                    *out = w[0] * (at(nb[0]) + at(nb[1]))
                        + w[1] * (at(nb[2]) + at(nb[3]))
                        + w[2] * (at(nb[4]) + at(nb[5]))
                        - c0 * x[u];
                }
            });
    }

    /// `(Δᵀq)_u` for an unknown `u` (Δ is symmetric; every neighbour of a band voxel is a term
    /// voxel).
    #[inline(always)]
    fn laplacian_at(&self, q: &[f64], u: usize) -> f64 {
        let (w, nb) = (self.w, &self.nb[u]);
        let at = |n: u32| q[n as usize];
        w[0] * (at(nb[0]) + at(nb[1]))
            + w[1] * (at(nb[2]) + at(nb[3]))
            + w[2] * (at(nb[4]) + at(nb[5]))
            - self.c0 * q[u]
    }

    /// `g += c A e_i` restricted to the band: column `i` of the Hessian, by the two Laplacian
    /// stencils and the edge term.
    fn add_column(&self, i: usize, c: f64, g: &mut [f64]) {
        let (w, c0, nu) = (self.w, self.c0, self.n_unknown);
        // Δ e_i at the term voxels t = i and its neighbours, then Δᵀ of that on the band.
        let mut terms = [(i, -c0); 7];
        for k in 0..6 {
            terms[k + 1] = (self.nb[i][k] as usize, w[k / 2]);
        }
        for &(t, lt) in &terms {
            if t < nu {
                g[t] += c * lt * -c0;
            }
            for k in 0..6 {
                let j = self.nb[t][k] as usize;
                if j < nu {
                    g[j] += c * lt * w[k / 2];
                }
            }
        }
        let e = self.edges[i];
        if e != 0 && self.lambda != 0.0 {
            for k in 0..6 {
                if e & (1 << k) != 0 {
                    let j = self.nb[i][k] as usize;
                    let lw = self.lambda * self.edge_weight(i, j);
                    g[i] += c * lw;
                    if j < nu {
                        g[j] += c * lw;
                    }
                }
            }
        }
    }

    /// A bound on ‖A‖: (2 c0)² for Δ² (Gershgorin on Δ, squared) plus 12 λ for the edge term.
    fn norm_bound(&self) -> f64 {
        (2.0 * self.c0).powi(2) + 12.0 * self.lambda
    }

    /// `x` on the band followed by `tail` off it.
    fn extend(&self, x: &[f64], tail: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(&x[..self.n_unknown]);
        out.extend_from_slice(&tail[self.n_unknown..]);
    }

    /// `y = Δᵀq` (+ the edge term of `x`) on the band, with `(xᵀy, gᵀx, gᵀy, yᵀy)` of the
    /// direction `x`, the last two over the free entries (slack `σf − m > 0`) only.
    fn laplacian_t(
        &self,
        q: &[f64],
        y: &mut [f64],
        x: &[f64],
        g: &[f64],
        f: &[f64],
        m: f64,
    ) -> [f64; 4] {
        let parts: Vec<[f64; 4]> = y
            .par_chunks_mut(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .enumerate()
            .map(|(c, (chunk, gc))| {
                let base = c * CHUNK;
                // Four lanes with constant indices (the inner loop unrolls), so the sums stay
                // in registers.
                let mut r = [[0.0f64; 4]; 4];
                let quads = chunk.len() / 4 * 4;
                for o in (0..quads).step_by(4) {
                    for l in 0..4 {
                        let t = self.laplacian_t_one(base + o + l, q, x, gc[o + l], f, m);
                        chunk[o + l] = t[0];
                        for (a, v) in r[l].iter_mut().zip(&t[1..]) {
                            *a += v;
                        }
                    }
                }
                for o in quads..chunk.len() {
                    let t = self.laplacian_t_one(base + o, q, x, gc[o], f, m);
                    chunk[o] = t[0];
                    for (a, v) in r[0].iter_mut().zip(&t[1..]) {
                        *a += v;
                    }
                }
                std::array::from_fn(|k| (r[0][k] + r[1][k]) + (r[2][k] + r[3][k]))
            })
            .collect();
        // Summed in chunk order: the same result whatever the thread count.
        parts
            .iter()
            .fold([0.0; 4], |a, b| std::array::from_fn(|k| a[k] + b[k]))
    }

    /// One entry of [`Band::laplacian_t`]: `y_u` and its four products.
    #[inline(always)]
    fn laplacian_t_one(
        &self,
        u: usize,
        q: &[f64],
        x: &[f64],
        gv: f64,
        f: &[f64],
        m: f64,
    ) -> [f64; 5] {
        let mut v = self.laplacian_at(q, u);
        if self.edges[u] != 0 {
            v += self.edge_term(u, x);
        }
        let xv = x[u];
        let free = self.sigma(u) * f[u] > m;
        [
            v,
            xv * v,
            gv * xv,
            if free { gv * v } else { 0.0 },
            if free { v * v } else { 0.0 },
        ]
    }

    /// `λ Σ_k (x_u + x_k)` over the boundary edges of unknown `u`: the gradient of the edge term.
    #[inline]
    fn edge_term(&self, u: usize, x: &[f64]) -> f64 {
        let e = self.edges[u];
        if e == 0 || self.lambda == 0.0 {
            return 0.0;
        }
        let mut sum = 0.0;
        for k in 0..6 {
            if e & (1 << k) != 0 {
                let w = self.nb[u][k] as usize;
                sum += self.edge_weight(u, w) * (x[u] + x[w]);
            }
        }
        self.lambda * sum
    }

    /// `max(thin_a, thin_b)` of a boundary edge.
    #[inline]
    fn edge_weight(&self, a: usize, b: usize) -> f64 {
        let tb = if b < self.n_unknown {
            self.thin[b]
        } else {
            0.0
        };
        self.thin[a].max(tb) as f64
    }

    /// Energy `Σ_T (Δf)² + λ Σ_edges (f_a + f_b)²`.
    fn energy(&self, f: &[f64], fixed: &[f64], q: &mut [f64]) -> f64 {
        let mut x = Vec::with_capacity(self.len());
        self.extend(f, fixed, &mut x);
        self.laplacian(&x, q);
        let smooth: f64 = q.par_iter().map(|v| v * v).sum();
        let edges: f64 = (0..self.n_unknown)
            .into_par_iter()
            .filter(|&u| self.inside[u])
            .map(|u| {
                let mut s = 0.0;
                for k in 0..6 {
                    if self.edges[u] & (1 << k) != 0 {
                        let w = self.nb[u][k] as usize;
                        let t = x[u] + x[w];
                        s += self.edge_weight(u, w) * t * t;
                    }
                }
                s
            })
            .sum();
        smooth + self.lambda * edges
    }

    /// For every region voxel, the sample closest to it (Euclidean, physical units), by
    /// closest-point propagation over the 26-neighbourhood from the samples' edge endpoints.
    fn nearest_samples(&self, samples: &[Sample], start: Option<&[u32]>) -> Vec<u32> {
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
                            out[k] = self.index[a as usize + nx * (b as usize + ny * e as usize)];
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
        // Propagate until nothing changes: full parallel passes while much changes, then only
        // the neighbours of what changed.
        let mut changed: Option<Vec<u32>> = None;
        let mut dirty = vec![false; n];
        for _ in 0..64 {
            let updates: Vec<(u32, u32, f64)> = match &changed {
                Some(list) if list.len() < n / 16 => {
                    let mut todo: Vec<u32> = Vec::new();
                    for &w in list {
                        for u in neighbours(w as usize) {
                            if u != NONE && !dirty[u as usize] {
                                dirty[u as usize] = true;
                                todo.push(u);
                            }
                        }
                    }
                    for &u in &todo {
                        dirty[u as usize] = false;
                    }
                    todo.par_iter()
                        .filter_map(|&u| pull(u as usize, &near, &best))
                        .collect()
                }
                _ => (0..n)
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
    fn shifted(&self, dist: &[f64], shift: f64, margin: f64) -> Vec<f64> {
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
    fn signed_distances(&self, samples: &[Sample], near: &[u32]) -> Vec<f64> {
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

/// How thin the structure on voxel `v`'s side of the surface is, in [0, 1]: from the deepest
/// same-side voxel (|g|) in its 5×5×5 neighbourhood: 1 up to [`THIN_DEPTH`], 0 from
/// [`THICK_DEPTH`] on, linear between. A boundary voxel of anything thicker than about two
/// voxels has a neighbour of depth ≥ 1.5 on its side; one of a one-voxel plate, of a rod of
/// radius ≈ 1 or of a one-voxel gap has none.
fn thinness(mask: &Mask, g: &[f64], v: usize) -> f64 {
    let [nx, ny, nz] = mask.dims;
    let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
    let me = mask.inside[v];
    let mut deepest: f64 = 0.0;
    for c in k.saturating_sub(2)..(k + 3).min(nz) {
        for b in j.saturating_sub(2)..(j + 3).min(ny) {
            for a in i.saturating_sub(2)..(i + 3).min(nx) {
                let w = a + nx * (b + ny * c);
                if mask.inside[w] == me {
                    deepest = deepest.max(g[w].abs());
                }
            }
        }
    }
    ((THICK_DEPTH - deepest) / (THICK_DEPTH - THIN_DEPTH)).clamp(0.0, 1.0)
}

/// Depth (voxels) up to which a structure counts as thin.
const THIN_DEPTH: f64 = 1.0;
/// Depth from which it counts as thick.
const THICK_DEPTH: f64 = 1.5;

// ---------------------------------------------------------------------------------------------
// Samples of the surface on grid edges.

/// A point of the surface on a grid edge between an inside and an outside voxel.
#[derive(Debug, Clone, Copy)]
struct Sample {
    /// Physical position (smallest spacing = 1).
    pos: DVec3,
    /// Physical unit normal (outward), or zero when unknown.
    normal: DVec3,
    /// Region indices of the edge's two voxels.
    ends: [u32; 2],
    /// The edge's axis.
    axis: u8,
}

/// Every edge of the grid between an inside and an outside voxel whose voxels are both in the
/// region, as (lower voxel, axis).
fn boundary_edges(band: &Band, mask: &Mask) -> Vec<(usize, usize)> {
    let [nx, ny, _] = band.dims;
    let stride = [1, nx, nx * ny];
    (0..band.len())
        .into_par_iter()
        .flat_map_iter(|u| {
            let v = band.voxel[u] as usize;
            let c = band.coords(u);
            (0..3).filter_map(move |a| {
                if c[a] + 1 >= band.dims[a] {
                    return None;
                }
                let w = v + stride[a];
                (mask.inside[v] != mask.inside[w] && band.index[w] != NONE).then_some((v, a))
            })
        })
        .collect()
}

/// Round 0: the centres of the faces between inside and outside voxels, without normals.
fn face_samples(band: &Band, mask: &Mask) -> Vec<Sample> {
    let [nx, ny, _] = band.dims;
    let stride = [1, nx, nx * ny];
    boundary_edges(band, mask)
        .into_par_iter()
        .map(|(v, a)| {
            let u = band.index[v];
            let mut pos = band.position(u as usize);
            pos[a] += 0.5 * band.s[a];
            Sample {
                pos,
                normal: DVec3::ZERO,
                ends: [u, band.index[v + stride[a]]],
                axis: a as u8,
            }
        })
        .collect()
}

/// The zero of the tricubic interpolant on every boundary edge, with its gradient there. On a
/// grid edge the interpolant is the cubic Hermite of the two end values and central-difference
/// derivatives; its cross derivatives are Hermite interpolations of the first and mixed
/// differences.
fn edge_samples(band: &Band, mask: &Mask, f: &[f64]) -> Vec<Sample> {
    let [nx, ny, nz] = band.dims;
    let stride = [1, nx, nx * ny];
    let n = [nx, ny, nz];
    boundary_edges(band, mask)
        .into_par_iter()
        .map(|(v, a)| {
            let u = band.index[v] as usize;
            let c = band.coords(u);
            let sa = stride[a];
            let w = v + sa;
            // The stencil reaches one voxel beyond both ends along the edge and across it; at
            // the grid border take the linear crossing, without a normal.
            if (0..3).any(|b| c[b] == 0 || c[b] + 1 + usize::from(b == a) >= n[b]) {
                let mut pos = band.position(u);
                pos[a] += f[v] / (f[v] - f[w]) * band.s[a];
                return Sample {
                    pos,
                    normal: DVec3::ZERO,
                    ends: [u as u32, band.index[w]],
                    axis: a as u8,
                };
            }
            let d1 = |x: usize, st: usize| 0.5 * (f[x + st] - f[x - st]);
            let (fa, fb) = (f[v], f[w]);
            let (da, db) = (d1(v, sa), d1(w, sa));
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
                let sb = stride[b];
                let mixed = |x: usize| {
                    0.25 * ((f[x + sa + sb] - f[x + sa - sb]) - (f[x - sa + sb] - f[x - sa - sb]))
                };
                *gb = hw[0][0] * d1(v, sb)
                    + hw[1][0] * d1(w, sb)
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
                ends: [u as u32, band.index[w]],
                axis: a as u8,
            }
        })
        .collect()
}

/// The root in [0, 1] of `h` with `h(0) = f0` and `h(1) = f1` of opposite signs: Newton steps
/// kept inside the bracket, bisection when a step leaves it.
fn bracketed_root(h: impl Fn(f64) -> f64, hd: impl Fn(f64) -> f64, f0: f64, f1: f64) -> f64 {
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
fn area(samples: &[Sample], s: [f64; 3]) -> f64 {
    samples
        .par_iter()
        .map(|smp| {
            let a = smp.axis as usize;
            smp.normal[a].abs() * s[(a + 1) % 3] * s[(a + 2) % 3]
        })
        .sum()
}

/// Enclosed volume minus the inside voxel count (physical units), measured along the grid lines:
/// along a line of axis `a` the mask's inside runs end at the edge midpoints and the surface's at
/// its crossings, so each crossing adds its outward offset from the midpoint times the dual face
/// `s_b s_c`. The mean over the three axes.
fn line_volume_excess(samples: &[Sample], band: &Band, mask: &Mask) -> f64 {
    let s = band.s;
    samples
        .par_iter()
        .map(|smp| {
            let a = smp.axis as usize;
            let u = smp.ends[0] as usize;
            let t = smp.pos[a] / s[a] - band.coords(u)[a] as f64;
            let exit = mask.inside[band.voxel[u] as usize];
            let offset = if exit { t - 0.5 } else { 0.5 - t } * s[a];
            offset * s[(a + 1) % 3] * s[(a + 2) % 3]
        })
        .sum::<f64>()
        / 3.0
}

// ---------------------------------------------------------------------------------------------
// The bound-constrained QP: min ½ fᵀAf − bᵀf over the band with σf ≥ m, where A is the
// Hessian of ½E on the band (Δ² restricted to it, plus the edge term) and b comes from the
// fixed values.

/// `(‖gᴾ‖∞, ‖β‖², φ̃ᵀφ, φᵀ(Ap))` in the z = σf variables: φ is the gradient on the free set, β
/// the chopped gradient on the active set (the part that would leave the bound), φ̃ the free
/// gradient reduced to the steps the bounds allow.
type Stats = (f64, f64, f64, f64);

const NO_STATS: Stats = (0.0, 0.0, 0.0, 0.0);

fn merge(a: Stats, b: Stats) -> Stats {
    (a.0.max(b.0), a.1 + b.1, a.2 + b.2, a.3 + b.3)
}

/// [`Stats`] accumulated in four interleaved lanes (independent dependency chains).
#[derive(Clone, Copy)]
struct Lanes {
    a: [[f64; 4]; 4],
    m: f64,
    inv_abar: f64,
}

impl Lanes {
    /// Add one entry (value, gradient, A p) with sign `sg` to lane `l`.
    #[inline(always)]
    fn add(&mut self, l: usize, sg: f64, f: f64, g: f64, ap: f64) {
        let slack = sg * f - self.m;
        let gz = sg * g;
        let free = slack > 0.0;
        let chopped = !free && gz < 0.0;
        let inv_abar = self.inv_abar;
        let a = &mut self.a;
        let ga = if free || chopped { g.abs() } else { 0.0 };
        if ga > a[0][l] {
            a[0][l] = ga;
        }
        let reduced = slack * inv_abar;
        let gm = if gz < reduced { gz } else { reduced };
        a[1][l] += if chopped { g * g } else { 0.0 };
        a[2][l] += if free { gz * gm } else { 0.0 };
        a[3][l] += if free { g * ap } else { 0.0 };
    }

    fn new(m: f64, inv_abar: f64) -> Lanes {
        Lanes {
            a: [[0.0; 4]; 4],
            m,
            inv_abar,
        }
    }

    fn total(&self) -> Stats {
        let a = &self.a;
        (
            a[0][0].max(a[0][1]).max(a[0][2].max(a[0][3])),
            (a[1][0] + a[1][1]) + (a[1][2] + a[1][3]),
            (a[2][0] + a[2][1]) + (a[2][2] + a[2][3]),
            (a[3][0] + a[3][1]) + (a[3][2] + a[3][3]),
        )
    }
}

/// A step that ends this close to a bound lands on it.
const SNAP: f64 = 1e-12;

/// The state of MPRGP on one band.
struct Mprgp<'a> {
    band: &'a Band,
    fixed: &'a [f64],
    m: f64,
    /// 1/ᾱ, ᾱ ≤ 2/‖A‖ the step of the projected gradient step (for the reduced gradient φ̃).
    inv_abar: f64,
    f: &'a mut [f64],
    g: Vec<f64>,
    /// The direction, over the whole region (zero off the band).
    p: Vec<f64>,
    ap: Vec<f64>,
    /// `f` followed by the fixed values.
    fx: Vec<f64>,
    /// Δ of something at the term voxels.
    q: Vec<f64>,
    matvecs: usize,
}

impl Mprgp<'_> {
    /// `g = Af − b` from scratch, and the stats.
    fn refresh_gradient(&mut self) -> Stats {
        self.band.extend(self.f, self.fixed, &mut self.fx);
        self.band.laplacian(&self.fx, &mut self.q);
        let band = self.band;
        let (q, fx) = (&self.q, &self.fx);
        self.g
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                for (o, out) in chunk.iter_mut().enumerate() {
                    let u = c * CHUNK + o;
                    *out = band.laplacian_at(q, u) + band.edge_term(u, fx);
                }
            });
        self.matvecs += 1;
        self.stats()
    }

    fn stats(&self) -> Stats {
        let (band, m, inv_abar) = (self.band, self.m, self.inv_abar);
        let (f, g, ap) = (&*self.f, &self.g, &self.ap);
        let parts: Vec<Stats> = f
            .par_chunks(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .zip(ap.par_chunks(CHUNK))
            .zip(band.inside.par_chunks(CHUNK))
            .map(|(((fc, gc), ac), ic)| {
                let mut acc = Lanes::new(m, inv_abar);
                let (len, quads) = (fc.len(), fc.len() / 4 * 4);
                for o in (0..quads).step_by(4) {
                    for l in 0..4 {
                        let sg = if ic[o + l] { -1.0 } else { 1.0 };
                        acc.add(l, sg, fc[o + l], gc[o + l], ac[o + l]);
                    }
                }
                for o in quads..len {
                    let sg = if ic[o] { -1.0 } else { 1.0 };
                    acc.add(0, sg, fc[o], gc[o], ac[o]);
                }
                acc.total()
            })
            .collect();
        parts.into_iter().fold(NO_STATS, merge)
    }

    /// `ap = A p`, with `(pᵀAp, gᵀp, (gᵀAp)_free, (‖Ap‖²)_free)`.
    fn apply(&mut self) -> [f64; 4] {
        self.band.laplacian(&self.p, &mut self.q);
        self.matvecs += 1;
        self.band
            .laplacian_t(&self.q, &mut self.ap, &self.p, &self.g, self.f, self.m)
    }

    /// p = φ − β p on the free set, 0 on the active set (β = 0: restart).
    fn conjugate(&mut self, beta: f64) {
        let (band, m) = (self.band, self.m);
        let (f, g) = (&*self.f, &self.g);
        self.p[..band.n_unknown]
            .par_iter_mut()
            .enumerate()
            .for_each(|(u, pv)| {
                let sg = band.sigma(u);
                *pv = if sg * f[u] > m {
                    g[u] - beta * *pv
                } else {
                    0.0
                };
            });
    }

    /// The projected step `f ← P(f − α p)`, `g ← g − α Ap + A r` with `r` the (sparse)
    /// projection correction, and with `beta` the next direction `p ← φ − β p` (0 on the active
    /// set). Returns the stats after (taken before the sparse correction of `g` when a bound was
    /// hit: then approximate) and whether a bound was hit.
    fn step(&mut self, alpha: f64, beta: Option<f64>) -> (Stats, bool) {
        let (band, m, inv_abar) = (self.band, self.m, self.inv_abar);
        let ap = &self.ap;
        let parts: Vec<(Stats, Vec<(u32, f64)>)> = self
            .f
            .par_chunks_mut(CHUNK)
            .zip(self.g.par_chunks_mut(CHUNK))
            .zip(self.p[..band.n_unknown].par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, ((fc, gc), pc))| {
                let mut acc = Lanes::new(m, inv_abar);
                let mut clamped: Vec<(u32, f64)> = Vec::new();
                let base = c * CHUNK;
                let len = fc.len();
                let mut chunk = StepChunk {
                    f: fc,
                    g: &mut gc[..len],
                    p: &mut pc[..len],
                    ap: &ap[base..base + len],
                    inside: &band.inside[base..base + len],
                    alpha,
                    beta,
                    m,
                };
                // Four lanes with constant indices (the inner loop unrolls), so the
                // accumulators stay in registers.
                let quads = len / 4 * 4;
                for o in (0..quads).step_by(4) {
                    for l in 0..4 {
                        if let Some(r) = chunk.entry(o + l, l, &mut acc) {
                            clamped.push(((base + o + l) as u32, r));
                        }
                    }
                }
                for o in quads..len {
                    if let Some(r) = chunk.entry(o, 0, &mut acc) {
                        clamped.push(((base + o) as u32, r));
                    }
                }
                (acc.total(), clamped)
            })
            .collect();
        // In chunk order: the same result whatever the thread count.
        let stats = parts.iter().fold(NO_STATS, |a, p| merge(a, p.0));
        let count: usize = parts.iter().map(|p| p.1.len()).sum();
        if count == 0 {
            return (stats, false);
        }
        if count < band.n_unknown / 64 {
            for (_, clamped) in &parts {
                for &(u, r) in clamped {
                    band.add_column(u as usize, r, &mut self.g);
                }
            }
        } else {
            // Many columns: one application of the operator to the sparse correction, in
            // parallel, costs less than the columns one by one.
            let mut r = vec![0.0; band.len()];
            for (_, clamped) in &parts {
                for &(u, v) in clamped {
                    r[u as usize] = v;
                }
            }
            band.laplacian(&r, &mut self.q);
            let q = &self.q;
            self.g
                .par_chunks_mut(CHUNK)
                .enumerate()
                .for_each(|(c, chunk)| {
                    for (o, out) in chunk.iter_mut().enumerate() {
                        let u = c * CHUNK + o;
                        *out += band.laplacian_at(q, u) + band.edge_term(u, &r);
                    }
                });
            self.matvecs += 1;
        }
        (stats, true)
    }
}

/// One chunk of [`Mprgp::step`]'s vectors.
struct StepChunk<'a> {
    f: &'a mut [f64],
    g: &'a mut [f64],
    p: &'a mut [f64],
    ap: &'a [f64],
    inside: &'a [bool],
    alpha: f64,
    beta: Option<f64>,
    m: f64,
}

impl StepChunk<'_> {
    /// Step entry `o` (accumulated in lane `l`); the projection correction `sg m − (f − α p)`
    /// when the step was clamped onto the bound.
    #[inline(always)]
    fn entry(&mut self, o: usize, l: usize, acc: &mut Lanes) -> Option<f64> {
        let (alpha, m) = (self.alpha, self.m);
        let sg = if self.inside[o] { -1.0 } else { 1.0 };
        let pv = self.p[o];
        let nf = self.f[o] - alpha * pv;
        let mut clamped = None;
        let fv = if sg * nf - m < SNAP && pv != 0.0 {
            clamped = Some(sg * m - nf);
            sg * m
        } else {
            nf
        };
        self.f[o] = fv;
        let av = self.ap[o];
        let gv = self.g[o] - alpha * av;
        self.g[o] = gv;
        acc.add(l, sg, fv, gv, av);
        if let Some(b) = self.beta {
            self.p[o] = if sg * fv > m { gv - b * pv } else { 0.0 };
        }
        clamped
    }
}

/// Solve the QP by MPRGP from `f` (projected onto the constraints first); `f` holds the
/// solution on return. The expansion step is the projected CG step (its projection is sparse,
/// so the gradient is updated column by column), after which the conjugate direction is kept
/// within the new face.
fn solve(
    band: &Band,
    fixed: &[f64],
    f: &mut [f64],
    m: f64,
    tol: f64,
    max_iter: usize,
    progress: &dyn Progress,
) -> Result<RoundReport, Cancelled> {
    let n = band.n_unknown;
    f.par_iter_mut().enumerate().for_each(|(u, v)| {
        let sg = band.sigma(u);
        if sg * *v < m {
            *v = sg * m;
        }
    });
    let mut st = Mprgp {
        band,
        fixed,
        m,
        inv_abar: band.norm_bound() / 1.9,
        f,
        g: vec![0.0; n],
        p: vec![0.0; band.len()],
        ap: vec![0.0; n],
        fx: Vec::with_capacity(band.len()),
        q: vec![0.0; band.n_term],
        matvecs: 0,
    };
    let mut rr = RoundReport {
        initial_energy: band.energy(st.f, fixed, &mut st.q),
        ..RoundReport::default()
    };
    // Proportioning threshold Γ².
    let gamma2 = 1.0;
    let mut stats = st.refresh_gradient();
    st.conjugate(0.0);
    let mut since_refresh = 0;
    let mut exact = true;
    loop {
        if stats.0 <= tol && !exact {
            // The stats after a step that hit a bound are approximate: confirm.
            stats = st.stats();
        }
        rr.projected_gradient = stats.0;
        if stats.0 <= tol || rr.iterations >= max_iter {
            break;
        }
        check(progress)?;
        progress.advance(1);
        rr.iterations += 1;
        since_refresh += 1;
        if since_refresh >= 100 {
            // Guard against drift of the recurrences.
            stats = st.refresh_gradient();
            st.conjugate(0.0);
            since_refresh = 0;
            exact = true;
            continue;
        }
        if stats.1 <= gamma2 * stats.2 {
            // CG step (projected when it would cross a bound: the expansion); the next
            // direction's β = φ₊ᵀAp / pᵀAp with φ₊ = φ − α Ap on the free set.
            let [pap, gp, gap, apap] = st.apply();
            if pap <= 0.0 {
                break;
            }
            let alpha = gp / pap;
            let (s, hit) = st.step(alpha, Some((gap - alpha * apap) / pap));
            stats = s;
            exact = !hit;
            rr.expansions += usize::from(hit);
        } else {
            // Proportioning: release constraints along the chopped gradient β.
            {
                let (band, mm) = (st.band, st.m);
                let (fv, gv) = (&*st.f, &st.g);
                st.p[..n].par_iter_mut().enumerate().for_each(|(u, pv)| {
                    let sg = band.sigma(u);
                    *pv = if sg * fv[u] <= mm && sg * gv[u] < 0.0 {
                        gv[u]
                    } else {
                        0.0
                    };
                });
            }
            let [pap, gp, _, _] = st.apply();
            if pap <= 0.0 {
                break;
            }
            st.step(gp / pap, None);
            st.conjugate(0.0);
            stats = st.stats();
            exact = true;
        }
    }
    rr.matvecs = st.matvecs;
    let f = st.f;
    rr.energy = band.energy(f, fixed, &mut st.q);
    rr.max_violation = (0..n)
        .into_par_iter()
        .map(|u| m - band.sigma(u) * f[u])
        .reduce(|| f64::NEG_INFINITY, f64::max);
    rr.active = (0..n)
        .into_par_iter()
        .filter(|&u| band.sigma(u) * f[u] <= m)
        .count();
    Ok(rr)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{pad_mask, signed_distance};
    use glam::DMat4;

    fn wall() -> Mask {
        pad_mask(
            &Mask::from_fn([16, 12, 12], DMat4::IDENTITY, |i, _, _| i >= 8),
            2,
        )
    }

    #[test]
    fn face_distances_of_a_wall_are_exact() {
        let m = wall();
        let g = signed_distance(&m);
        let band = Band::new(&m, &g, DEFAULT_BAND, DEFAULT_THIN_WEIGHT, false);
        let faces = face_samples(&band, &m);
        let near = band.nearest_samples(&faces, None);
        let d = band.signed_distances(&faces, &near);
        for (u, &du) in d.iter().enumerate().skip(band.n_unknown) {
            let c = band.coords(u);
            if c[0] > 13 || (c[1] as f64 - 7.5).abs() > 1.0 || (c[2] as f64 - 7.5).abs() > 1.0 {
                continue; // nearer the faces at the volume border or the far side
            }
            // The wall is at padded x = 9.5.
            let want = 9.5 - c[0] as f64;
            assert!((du - want).abs() < 1e-9, "{c:?}: {du} vs {want}");
        }
    }

    #[test]
    fn face_distances_of_a_block_match_the_chamfer_distance_near_faces() {
        let m = pad_mask(
            &Mask::from_fn([40, 40, 40], DMat4::IDENTITY, |i, j, k| {
                (12..30).contains(&i) && (11..29).contains(&j) && (11..29).contains(&k)
            }),
            2,
        );
        let g = signed_distance(&m);
        let band = Band::new(&m, &g, DEFAULT_BAND, DEFAULT_THIN_WEIGHT, false);
        let faces = face_samples(&band, &m);
        let near = band.nearest_samples(&faces, None);
        let d = band.signed_distances(&faces, &near);
        // Off the band (|g| > 3, next to the faces' middles or the edges), chamfer and Euclidean
        // distances agree to a few percent.
        for (u, &du) in d.iter().enumerate().skip(band.n_unknown) {
            let gv = g[band.voxel[u] as usize];
            assert!((du - gv).abs() <= 0.1 * gv.abs() + 0.05, "{du} vs {gv}");
        }
    }

    #[test]
    fn edge_root_of_a_cubic() {
        // h(t) = (t − 0.3)(1 + t²): a Hermite cubic with h(0) = −0.3, h(1) = 1.4.
        let h = |t: f64| (t - 0.3) * (1.0 + t * t);
        let hd = |t: f64| 1.0 + 3.0 * t * t - 0.6 * t;
        let t = bracketed_root(h, hd, h(0.0), h(1.0));
        assert!((t - 0.3).abs() < 1e-12, "{t}");
        // A linear one from the other side.
        let t = bracketed_root(|t| 0.25 - t, |_| -1.0, 0.25, -0.75);
        assert!((t - 0.25).abs() < 1e-12);
    }

    /// A small band around a sphere of radius 4.5 in a 16³ grid.
    fn small_case() -> (Mask, Band, Vec<f64>) {
        let m = pad_mask(
            &Mask::from_fn([16, 16, 16], DMat4::IDENTITY, |i, j, k| {
                let d = DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(7.6, 7.3, 7.9);
                d.length() <= 4.5
            }),
            2,
        );
        let g = signed_distance(&m);
        let band = Band::new(&m, &g, DEFAULT_BAND, DEFAULT_THIN_WEIGHT, false);
        let faces = face_samples(&band, &m);
        let near = band.nearest_samples(&faces, None);
        let d = band.signed_distances(&faces, &near);
        (m, band, d)
    }

    #[test]
    fn sparse_columns_match_the_operator() {
        let (_, band, _) = small_case();
        let n = band.n_unknown;
        let mut q = vec![0.0; band.n_term];
        for i in [0, n / 3, n / 2, n - 1] {
            let mut e = vec![0.0; band.len()];
            e[i] = 1.0;
            band.laplacian(&e, &mut q);
            let mut y = vec![0.0; n];
            let zeros = vec![0.0; n];
            band.laplacian_t(&q, &mut y, &e, &zeros, &zeros, 0.0);
            let mut col = vec![0.0; n];
            band.add_column(i, 1.0, &mut col);
            for j in 0..n {
                assert!((y[j] - col[j]).abs() < 1e-12, "column {i}, row {j}");
            }
        }
    }

    #[test]
    fn solver_keeps_the_constraints_and_reaches_the_optimum() {
        let (_, band, d) = small_case();
        let m = DEFAULT_MARGIN;
        let fixed = band.shifted(&d, 0.0, m);
        let mut f = fixed[..band.n_unknown].to_vec();
        let rr = solve(&band, &fixed, &mut f, m, 1e-9, 20_000, &NoProgress).unwrap();
        assert!(rr.projected_gradient <= 1e-9, "{rr:?}");
        assert!(rr.max_violation <= 0.0);
        assert!(rr.energy < 0.5 * rr.initial_energy, "{rr:?}");
        assert!(rr.active > 0);
        // Plain projected gradient descent from the same start reaches the same energy.
        let mut h = fixed[..band.n_unknown].to_vec();
        let mut q = vec![0.0; band.n_term];
        let mut x = Vec::new();
        let step = 1.0 / band.norm_bound();
        let zeros = vec![0.0; band.n_unknown];
        let mut grad = vec![0.0; band.n_unknown];
        for _ in 0..60_000 {
            band.extend(&h, &fixed, &mut x);
            band.laplacian(&x, &mut q);
            band.laplacian_t(&q, &mut grad, &x, &zeros, &zeros, 0.0);
            for u in 0..band.n_unknown {
                let sg = band.sigma(u);
                let v = h[u] - step * grad[u];
                h[u] = if sg * v < m { sg * m } else { v };
            }
        }
        let e_pg = band.energy(&h, &fixed, &mut q);
        assert!(
            (e_pg - rr.energy).abs() <= 1e-6 * rr.energy && rr.energy <= e_pg * (1.0 + 1e-9),
            "MPRGP {} vs projected gradient {e_pg}",
            rr.energy
        );
    }

    #[test]
    fn thin_plates_are_thin_and_spheres_are_not() {
        let plate = pad_mask(
            &Mask::from_fn([20, 20, 9], DMat4::IDENTITY, |i, j, k| {
                k == 4 && (3..17).contains(&i) && (3..17).contains(&j)
            }),
            2,
        );
        let g = signed_distance(&plate);
        let v = plate.index(12, 12, 6);
        assert!(plate.inside[v]);
        assert_eq!(thinness(&plate, &g, v), 1.0);
        // The outside next to it is not thin.
        assert_eq!(thinness(&plate, &g, plate.index(12, 12, 7)), 0.0);
        let (m, band, _) = small_case();
        let g = signed_distance(&m);
        for u in 0..band.n_unknown {
            assert_eq!(thinness(&m, &g, band.voxel[u] as usize), 0.0);
        }
    }

    #[test]
    fn line_volume_of_the_voxel_faces_is_the_voxel_count() {
        let (m, band, _) = small_case();
        let faces = face_samples(&band, &m);
        assert!(line_volume_excess(&faces, &band, &m).abs() < 1e-9);
        // Moving every crossing outward by δ adds δ · (the dual faces' area) / 3 per axis.
        let delta = 0.1;
        let moved: Vec<Sample> = faces
            .iter()
            .map(|smp| {
                let mut s = *smp;
                let a = s.axis as usize;
                let outward = if m.inside[band.voxel[s.ends[0] as usize] as usize] {
                    1.0
                } else {
                    -1.0
                };
                s.pos[a] += outward * delta;
                s
            })
            .collect();
        let want = delta * faces.len() as f64 / 3.0;
        assert!((line_volume_excess(&moved, &band, &m) - want).abs() < 1e-9);
    }
}
