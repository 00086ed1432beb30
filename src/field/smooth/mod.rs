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
//! - **Curvature source** (`target`): from the second solve on, the energy is `Σ_t (Δf − τ)²`
//!   with τ the Laplacian of the distance to a surface with the last zero set's principal
//!   curvatures, averaged along the surface (its linear part, soft-thresholded against the
//!   estimate's noise, enters the gradient). Without it the optimum is biharmonic, which the
//!   distance field of a sphere is and that of a tube or a tip is not: their caps and tips
//!   were pulled in (the ellipsoid 12 × 8 × 6: 1.73° → 1.34° mean normal error; BENCHMARKS.md,
//!   session 33).
//! - **Thin structures**: where the structure on one side of the surface is about one voxel
//!   thick (a plate, a rod of radius ≈ 1: no voxel on that side within 2 voxels is deeper than
//!   1–1.5, see `band::thinness`), curvature alone would hug the voxel centres and draw it at half its
//!   thickness. There the energy gets `λ (f_a + f_b)²` on each edge between an inside voxel `a` and
//!   an outside voxel `b`, pulling the crossing towards the edge midpoint, where the mask puts
//!   the surface on average. Smooth shapes have no such voxels and are not affected.
//! - **Solver**: a bound-constrained convex QP, solved matrix-free on the band by MPRGP (Dostál
//!   & Schöberl 2005: conjugate gradients on the free set, proportioning steps that release
//!   constraints), multi-threaded with rayon. Expansion is the projected CG step, whose
//!   projection touches few entries, so the gradient is corrected column by column, and the
//!   conjugate direction is kept within the new face instead of restarted. The iteration runs
//!   in single precision, in SIMD lanes (`wide`); the gradient from scratch, the energy and
//!   the rounds are double. Sums are taken per chunk and added in chunk order, so the field
//!   is the same whatever the thread count. No preconditioner: one along grid lines across the band was measured and dropped (the slow
//!   modes vary along the surface; BENCHMARKS.md).
//! - **Where it works**: the distance and the band are computed on the blocks near the surface
//!   (`field::blocks`); `g` is exact up to [`super::distance_cap`] and clamped beyond. Every
//!   solve stops after 60 iterations or at a projected gradient of 5e-4: the earlier ones only
//!   feed the next round's boundary, and solving the last one to 5e-5 (another 90 iterations
//!   on bunny_256) changes the bars' figures by less than 0.003° (BENCHMARKS.md).
//! - **Boundary values and volume matching**: the rim starts as the Euclidean distance to the faces
//!   between inside and outside voxels (closest-point propagation, then a descent over each
//!   sample's neighbours on the surface, which finds the nearest one where propagation misses it:
//!   `boundary::Band::climb_nearest`). Then, for [`DEFAULT_ROUNDS`] rounds, it becomes the signed
//!   distance to the current zero set (the roots of the tricubic interpolant on the grid edges that
//!   cross it, with its gradient there; the distance to the nearest root's tangent plane, blended
//!   into the distance to the root where the direction turns away from its normal, and to the root
//!   on the ridge voxels: `boundary::sample_distance`) plus one constant `C` (twice `C` on the
//!   fixed ridge voxels inside thin structures, where the rim's shift alone moves the surface only
//!   weakly: `boundary::RIDGE_SHIFT_GAIN`), and the QP is solved again from the last solution, each
//!   unknown moved by the change of its own distance-plus-shift value (so a new shift does not have
//!   to diffuse in from the rim through capped iterations). `C` integrates the volume error,
//!   `C += κ (V − N)/A` (V: the enclosed volume measured along the grid lines through the
//!   interpolant's crossings, N: the inside voxel count, A: the surface area, κ =
//!   [`VOLUME_GAIN`]), within ±[`MAX_SHIFT`]. It accumulates because the boundary moves the
//!   surface only weakly (a fresh shift per round leaves the torus +0.6 % too large).
//! - **Extrapolated rounds**: the rim and the zero set converge to each other geometrically,
//!   each rim voxel at its own rate. Once three rounds' rims are known, each rim voxel whose
//!   last two changes have the same sign takes Aitken's extrapolation of its sequence, the
//!   ratio of the changes capped at [`MAX_EXTRAPOLATION_RATIO`]: three rounds then do what
//!   four did (BENCHMARKS.md, session 9).
//!
//! - **Windows** (live edits, `field::edit`): the same rounds on a crop of the edited mask, with
//!   the unknowns limited to a box around the edit ([`SmoothWindow`]); every region voxel beyond
//!   the box keeps the old field's value, and each solve takes the shift the old field's solve
//!   used instead of matching the volume again. Over the whole grid it is the whole solve.
//!
//! Values are in voxels (smallest spacing), negative inside; every voxel centre keeps the mask's
//! sign, at least `margin` from zero (to the single precision the field is stored in).
//!
//! Files: `band` (the band, the operator's columns), `stencil` (the operator in a run layout
//! that vectorises), `dots` (the products taken with its image), `boundary` (nearest samples
//! and the boundary values), `samples` (the surface on the grid edges, area and volume),
//! `target` (the curvature source), `region_index`, `mprgp` (the solver) and `lanes` (its
//! SIMD lanes and sums); this file the rounds.

mod band;
mod boundary;
mod dots;
mod lanes;
mod mprgp;
mod region_index;
mod samples;
mod stencil;
mod target;
mod vector;

use super::block_grid::BlockGrid;
use super::blocks::ActiveBlocks;
use super::edit::VoxelBox;
use super::{box_counts_sparse, distance_cap, signed_distance_sparse, signed_distance_with};
use crate::progress::{check, Cancelled, NoProgress, Progress};
use crate::volume::Mask;
use band::Band;
use mprgp::{solve, Stop};
use rayon::prelude::*;
use samples::{area, edge_samples, face_samples, line_volume_excess};
use std::time::Instant;

/// Default margin: |f| at voxel centres is at least this, with the mask's sign.
pub const DEFAULT_MARGIN: f64 = 0.03;
/// Default band half-width (voxels): the unknowns are the voxels with |g| ≤ this.
pub const DEFAULT_BAND: f64 = 3.0;
/// Default number of distance-and-volume rounds after the first solve.
pub const DEFAULT_ROUNDS: usize = 3;
/// The largest ratio of successive rim changes the extrapolation assumes (the rim moves on by
/// at most `r/(1 − r)` = once its last change).
pub const MAX_EXTRAPOLATION_RATIO: f64 = 0.5;
/// Gain of the volume integrator.
pub const VOLUME_GAIN: f64 = 2.0;
/// Largest boundary shift (voxels) the volume matching may apply.
pub const MAX_SHIFT: f64 = 0.25;
/// Default weight of the edge term on thin structures.
pub const DEFAULT_THIN_WEIGHT: f64 = 1.0;

/// Core-seconds of the smooth field per surface voxel, measured with `tricast bench-preprocess
/// --field smooth --runs 1` on 2 cores, a fresh process each (as the viewer's first field;
/// BENCHMARKS.md, session 27): bunny_256 0.031 ms, the MNI brain mask 0.033–0.035, the atlas's
/// labels 0.022; the upper end and a tenth more for this VM's slow phases.
const CORE_SECONDS_PER_SURFACE_VOXEL: f64 = 3.8e-5;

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
    /// Extrapolate the rim from its last three rounds (Aitken, the ratio capped at this; 0
    /// turns it off).
    pub extrapolation: f64,
    /// Compute the distance and the band over the whole grid (the reference the sparse path,
    /// which visits only the active blocks near the surface, is tested against).
    pub whole_grid: bool,
    /// Iteration cap of the earlier solves (their zero set only feeds the next round's
    /// boundary, and each round starts from the last one's solution).
    pub intermediate_iterations: usize,
    /// Weight of the curvature source from the last zero set (`target`: it keeps tips and
    /// thin tubes from being pulled in) in the solves after the first; 0 turns it off.
    pub curvature_source: f64,
}

impl Default for SmoothOptions {
    fn default() -> Self {
        SmoothOptions {
            margin: DEFAULT_MARGIN,
            band: DEFAULT_BAND,
            rounds: DEFAULT_ROUNDS,
            volume_matching: true,
            tolerance: 5e-4,
            intermediate_tolerance: 5e-4,
            thin_weight: DEFAULT_THIN_WEIGHT,
            max_iterations: 60,
            intermediate_iterations: 60,
            extrapolation: MAX_EXTRAPOLATION_RATIO,
            whole_grid: false,
            curvature_source: 1.0,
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

/// What [`smooth_field_report`] did.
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
pub fn smooth_field(mask: &Mask, margin: f64) -> BlockGrid<f32> {
    smooth_field_report(
        mask,
        &SmoothOptions {
            margin,
            ..SmoothOptions::default()
        },
    )
    .0
}

/// [`smooth_field`] with every setting exposed, and a report of what the solver did.
pub fn smooth_field_report(mask: &Mask, opts: &SmoothOptions) -> (BlockGrid<f32>, SmoothReport) {
    match smooth_field_with(mask, opts, &NoProgress) {
        Ok(r) => r,
        Err(Cancelled) => unreachable!("NoProgress never cancels"),
    }
}

/// [`smooth_field_report`] reporting its stages (distance, band, one stage per solve with the
/// iteration cap as its total) and stopping within one iteration of a cancel.
pub fn smooth_field_with(
    mask: &Mask,
    opts: &SmoothOptions,
    progress: &dyn Progress,
) -> Result<(BlockGrid<f32>, SmoothReport), Cancelled> {
    solve_field(mask, opts, None, progress)
}

/// A local re-solve after an edit (issue 15): on a crop of the edited mask, the unknowns are
/// the band voxels inside `free`; every other voxel keeps the value of the field before the
/// edit, and each solve's boundary shift is the one that field's solve used (the volume
/// matching is global: one edit would otherwise move the whole surface).
pub struct SmoothWindow<'a> {
    /// The box (crop voxel indices) whose values are solved again.
    pub free: VoxelBox,
    /// The field before the edit at a crop voxel.
    pub old: &'a (dyn Fn(usize, usize, usize) -> f32 + Sync),
    /// The boundary shift of each of that field's solves ([`RoundReport::shift`]).
    pub shifts: &'a [f64],
}

/// How far (voxels) beyond the changed box a smooth edit solves again: the change of the
/// solution decays along the surface, and freezing it this far out leaves the zero set within
/// a few hundredths of a voxel of preprocessing the edited mask from scratch (`field::edit`'s
/// tests; BENCHMARKS.md, session 12).
pub const EDIT_APRON: usize = 16;

/// How far (voxels) a [`SmoothWindow`]'s crop must reach beyond its free box: the distance and
/// the band beside the free box must be those of the whole mask.
pub fn window_margin(mask: &Mask, opts: &SmoothOptions) -> usize {
    (distance_cap(mask, opts.band).ceil() as usize).max(opts.band.ceil() as usize + 2) + 2
}

/// The smooth field of `mask` in a [`SmoothWindow`] (`mask`: the crop, its free box at least
/// [`window_margin`] from its border), the values outside the free box those of the window's
/// old field.
pub fn smooth_window_with(
    mask: &Mask,
    opts: &SmoothOptions,
    window: &SmoothWindow,
    progress: &dyn Progress,
) -> Result<(BlockGrid<f32>, SmoothReport), Cancelled> {
    let opts = SmoothOptions {
        volume_matching: false,
        whole_grid: false,
        ..*opts
    };
    solve_field(mask, &opts, Some(window), progress)
}

/// The smooth field, whole or in a window: the distance, the band, then the rounds.
fn solve_field(
    mask: &Mask,
    opts: &SmoothOptions,
    window: Option<&SmoothWindow>,
    progress: &dyn Progress,
) -> Result<(BlockGrid<f32>, SmoothReport), Cancelled> {
    let t_all = Instant::now();
    // The distance's active blocks reach `cap` ≥ band + 1 voxels; the band's region needs
    // band + 2 (its rim), so they are made to reach both.
    let cap = distance_cap(mask, opts.band);
    let reach = (cap.ceil() as usize).max(opts.band.ceil() as usize + 2);
    let (mut out, blocks) = if opts.whole_grid {
        let g = signed_distance_with(mask, progress)?;
        (
            BlockGrid::from_dense(mask.dims, &g),
            ActiveBlocks::all(mask),
        )
    } else {
        let blocks = ActiveBlocks::new(mask, reach);
        check(progress)?;
        let boxes = box_counts_sparse(mask, &blocks, progress)?;
        let g = signed_distance_sparse(mask, &blocks, &boxes, cap, progress)?;
        (g, blocks)
    };
    progress.stage("smooth field: band", 0);
    let band = Band::new(
        mask,
        &out,
        opts.band,
        opts.thin_weight,
        &blocks,
        window.map(|w| &w.free),
    );
    drop(blocks);
    check(progress)?;
    if let Some(w) = window {
        // Beside the free box the zero set, and the differences the samples take there, are
        // the old field's.
        out.map_in_place(|v, i, j, k| {
            if !w.free.contains([i, j, k]) {
                (w.old)(i, j, k)
            } else {
                v
            }
        });
    }

    let mut report = SmoothReport {
        band_voxels: band.n_unknown,
        region_voxels: band.len(),
        target_volume: mask.count_inside() as f64,
        ..SmoothReport::default()
    };
    let m = opts.margin.max(0.0);
    let s = band.s;
    let cell_volume = s[0] * s[1] * s[2];
    // In a window, solve `r` takes the old field's shift of solve `r`.
    let window_shift = |r: usize| window.and_then(|w| w.shifts.get(r).or(w.shifts.last()).copied());
    let mut shift = window_shift(0).unwrap_or(0.0);

    // Round 0: Euclidean distance to the faces between inside and outside voxels.
    progress.stage("smooth field: nearest faces", 0);
    let faces = face_samples(&band);
    let mut nearest = band.nearest_samples(&faces);
    let mut dist = band.signed_distances(&faces, &nearest);
    let mut fixed = band.shifted(&dist, shift, m);
    // Beyond the volume (the padding) the voxels are outside by construction and the faces
    // between them and the mask are where the volume ends: they keep their distance to the
    // voxel faces in every round. (Followed to the zero set like the rest of the rim, they
    // would let it drift outwards with nothing on the far side to hold it: 0.2 voxel on a box
    // touching the border, `tests/borders.rs`.) In a window, the voxels beside the free box
    // keep the old field's values.
    let beyond: Vec<(usize, f64)> = (band.n_unknown..band.len())
        .into_par_iter()
        .filter_map(|u| {
            let c = band.coords(u);
            match window {
                Some(w) if !w.free.contains(c) => Some((u, f64::from((w.old)(c[0], c[1], c[2])))),
                _ => band.near_the_grid_border(c).then_some((u, fixed[u])),
            }
        })
        .collect();
    for &(u, v) in &beyond {
        fixed[u] = v;
    }
    let mut f: Vec<f64> = fixed[..band.n_unknown].to_vec();
    report.setup_seconds = t_all.elapsed().as_secs_f64();
    if band.n_unknown == 0 {
        band.write(&f, &fixed, &mut out);
        report.seconds = t_all.elapsed().as_secs_f64();
        return Ok((out, report));
    }

    // The rims (fixed voxels) of the last rounds before extrapolation, oldest first.
    let mut history: Vec<Vec<f64>> = Vec::new();
    // The curvature source of the next solve (none in the first: the voxel faces' zero set
    // has the terraces' curvature).
    let mut source: Vec<f64> = Vec::new();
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
        let stop = Stop {
            tolerance: tol,
            iterations: cap,
        };
        let mut rr = solve(&band, &fixed, &source, &mut f, m, stop, progress)?;
        rr.shift = shift;
        report.solve_seconds += t.elapsed().as_secs_f64();
        let tb = Instant::now();
        band.write(&f, &fixed, &mut out);
        let samples = edge_samples(&band, &out);
        rr.volume = report.target_volume + line_volume_excess(&samples, &band, mask) / cell_volume;
        rr.area = area(&samples, s);
        if !last {
            if opts.volume_matching && rr.area > 0.0 {
                shift += VOLUME_GAIN * (rr.volume - report.target_volume) * cell_volume / rr.area;
                shift = shift.clamp(-MAX_SHIFT, MAX_SHIFT);
            }
            if let Some(next) = window_shift(round + 1) {
                shift = next;
            }
            // The first round moves the samples from the voxel faces to the interpolant's
            // crossings (and gives them normals): find the nearest ones again, from the
            // faces' answer (`Band::nearest_samples_again`). Later rounds
            // move them by small fractions of a voxel along the same edges: keep the
            // assignment (sphere 0.466° against 0.476° with the search every round, and
            // a third of the boundary time on bunny_256).
            if round == 0 {
                nearest = band.nearest_samples_again(&samples, &nearest);
            }
            dist = band.signed_distances(&samples, &nearest);
            if opts.curvature_source > 0.0 {
                source = target::curvature_source(
                    &band,
                    &out,
                    &samples,
                    &nearest,
                    &dist,
                    opts.curvature_source,
                );
            }
            let before = std::mem::replace(&mut fixed, band.shifted(&dist, shift, m));
            band.move_start(&mut f, &fixed, &before);
            if opts.extrapolation > 0.0 {
                history.push(fixed[band.n_unknown..].to_vec());
                if history.len() > 3 {
                    history.remove(0);
                }
                if let [a, b, c] = &history[..] {
                    band.extrapolate_rim(&mut fixed, [a, b, c], opts.extrapolation, m);
                }
            }
            for &(u, v) in &beyond {
                fixed[u] = v;
            }
        }
        report.boundary_seconds += tb.elapsed().as_secs_f64();
        rr.seconds = t.elapsed().as_secs_f64();
        report.rounds.push(rr);
    }
    band.write(&f, &fixed, &mut out);
    report.seconds = t_all.elapsed().as_secs_f64();
    Ok((out, report))
}

#[cfg(test)]
mod tests;
