//! Pass 1: one ray through the field — traversal, the case analysis and root finding (SPEC §4).

use super::roots::root_in_cell;
use super::traverse::{clip_to_box, CandidateWalk, CellGrid, CellWalk};
use crate::field::{cell_coefficients, Field};
use crate::interp::CellCoefficients;
use crate::interp::{tricubic_gradient, tricubic_value, trilinear_gradient, trilinear_value};
use crate::render::{clip_interval, Filter, IndexPlane, RenderStats};
use glam::DVec3;

/// A hit found by casting: distance along the ray and the cell it lies in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    pub t: f64,
    pub cell: [usize; 3],
}

/// The most crossings [`RayCaster::crossings`] reports for one ray.
pub const MAX_CROSSINGS: usize = 16;

/// A crossing of the surface along a ray (see [`RayCaster::crossings`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Distance along the ray (world units).
    pub t: f64,
    /// From outside to inside.
    pub entering: bool,
    /// The cut face where the ray enters the kept side of a clipping plane inside the mask.
    pub cap: bool,
}

/// Value of the chosen interpolant at a local cell point.
#[inline]
pub fn interp_value(filter: Filter, c: &CellCoefficients, p: DVec3) -> f64 {
    match filter {
        Filter::Tricubic => tricubic_value(c, p),
        Filter::Trilinear => trilinear_value(c, p),
    }
}

/// Value and gradient (field index coordinates) of the chosen interpolant at a local cell point.
#[inline]
pub fn interp_gradient(filter: Filter, c: &CellCoefficients, p: DVec3) -> (f64, DVec3) {
    match filter {
        Filter::Tricubic => tricubic_gradient(c, p),
        Filter::Trilinear => trilinear_gradient(c, p),
    }
}

/// Casts rays through one field with one filter. `origin` and `dir` are in field index space;
/// `dir` is the index-space image of a unit world direction, so `t` is world distance.
pub struct RayCaster<'a> {
    pub field: &'a Field,
    pub grid: &'a CellGrid,
    pub filter: Filter,
    /// Constant-step sampling (in voxels) instead of the case analysis, for the baseline mode.
    pub step: Option<f64>,
    /// Clipping planes in index space.
    pub clip: &'a [IndexPlane],
}

impl RayCaster<'_> {
    /// Cast one ray; `hint` is a neighbouring ray's hit (ray-to-ray coherence). GPU twin:
    /// `cast_ray` (which walks bricks, then cells; this walks the cells of the candidate grid).
    pub fn cast_ray(
        &self,
        origin: DVec3,
        dir: DVec3,
        hint: Option<RayHit>,
        stats: &mut RenderStats,
    ) -> Option<RayHit> {
        stats.rays_cast += 1;
        let (t0, t1, on_plane) = self.segment(origin, dir, f64::INFINITY)?;
        let sign = self.start_sign(origin + dir * t0, stats);
        if on_plane && sign < 0.0 {
            // The ray enters the kept part through a plane, inside the mask: the cap.
            let (cell, _) = self.field.locate(origin + dir * t0);
            return Some(RayHit { t: t0, cell });
        }
        match self.step {
            Some(step) => self.cast_steps(origin, dir, t0, t1, sign, step, stats),
            None => self.cast_cases(origin, dir, t0, t1, sign, hint, stats),
        }
    }

    /// Every crossing of the surface along the ray from its entry into the grid (and the kept
    /// side of the clipping planes) up to `t_max`, in order, at most [`MAX_CROSSINGS`]: what a
    /// translucent surface composites (`cpu::composite`). Each root [`RayCaster::cast_ray`]'s
    /// case analysis finds is a crossing when the side changes past it (a touching root is
    /// not one). Where the ray enters the kept part through a plane, inside, the first crossing
    /// is that cap. `coefficients` gives a cell's coefficients ([`cell_coefficients`] of this
    /// field, or a cache of them).
    pub fn crossings(
        &self,
        origin: DVec3,
        dir: DVec3,
        t_max: f64,
        coefficients: &mut dyn FnMut([usize; 3]) -> CellCoefficients,
        stats: &mut RenderStats,
    ) -> Vec<Crossing> {
        stats.rays_cast += 1;
        let mut out = Vec::new();
        let Some((t0, t1, on_plane)) = self.segment(origin, dir, t_max) else {
            return out;
        };
        let mut sign = self.start_sign(origin + dir * t0, stats);
        if on_plane && sign < 0.0 {
            out.push(Crossing {
                t: t0,
                entering: true,
                cap: true,
            });
        }
        // Each candidate cell once (its coefficients once), every root in it in turn; a
        // search goes on 1e-4 voxel past the last root.
        let filter = self.filter;
        let tol = 1e-6 / dir.length();
        let nudge = 1e-4 / dir.length();
        let mut from = t0;
        'cells: for (cell, t_in, t_out) in CandidateWalk::new(self.grid, origin, dir, t0, t1) {
            let mut lo = t_in.max(from);
            if t_out <= lo {
                continue;
            }
            stats.candidate_cells += 1;
            let c = coefficients(cell);
            let base = DVec3::new(cell[0] as f64, cell[1] as f64, cell[2] as f64);
            let local = |t: f64| origin + dir * t - base;
            for _ in 0..MAX_CROSSINGS {
                let phi = |t: f64| sign * interp_value(filter, &c, local(t));
                let phi_d = |t: f64| {
                    let (v, g) = interp_gradient(filter, &c, local(t));
                    (sign * v, sign * g.dot(dir))
                };
                let (f_in, d_in) = phi_d(lo);
                let (root, n) = root_in_cell(phi, phi_d, lo, t_out, f_in, d_in, None, tol);
                stats.evaluations += 2 + n as u64;
                let Some(t) = root else {
                    break;
                };
                from = t + nudge;
                // A touching root leaves the ray on the side it was on: not a crossing.
                let side = if interp_value(filter, &c, local(from)) > 0.0 {
                    1.0
                } else {
                    -1.0
                };
                if side != sign {
                    out.push(Crossing {
                        t,
                        entering: sign > 0.0,
                        cap: false,
                    });
                    if out.len() == MAX_CROSSINGS {
                        break 'cells;
                    }
                    sign = side;
                }
                lo = from;
                if lo >= t_out {
                    break;
                }
            }
        }
        out
    }

    /// The part `[t0, t1]` (t1 ≤ `t_max`) of the ray inside the grid and on the kept side of the
    /// clipping planes, and whether it starts on a plane ([`clip_interval`]).
    fn segment(&self, origin: DVec3, dir: DVec3, t_max: f64) -> Option<(f64, f64, bool)> {
        let hi = DVec3::new(
            (self.field.dims[0] - 1) as f64,
            (self.field.dims[1] - 1) as f64,
            (self.field.dims[2] - 1) as f64,
        );
        let (t0, t1) = clip_to_box(origin, dir, DVec3::ZERO, hi)?;
        clip_interval(self.clip, origin, dir, t0, t1.min(t_max))
    }

    /// Which side the ray starts on, +1 outside or −1 inside: usually outside; inside when the
    /// eye is in the solid, and then the first crossing out is the surface seen.
    fn start_sign(&self, p: DVec3, stats: &mut RenderStats) -> f64 {
        let (c0, l0) = self.field.locate(p);
        let start_value = if self.grid.is_candidate(c0) {
            stats.evaluations += 1;
            interp_value(
                self.filter,
                &cell_coefficients(self.field, c0[0], c0[1], c0[2]),
                l0,
            )
        } else {
            self.field.get(c0[0], c0[1], c0[2])
        };
        if start_value > 0.0 {
            1.0
        } else {
            -1.0
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn cast_cases(
        &self,
        origin: DVec3,
        dir: DVec3,
        t0: f64,
        t1: f64,
        sign: f64,
        hint: Option<RayHit>,
        stats: &mut RenderStats,
    ) -> Option<RayHit> {
        let filter = self.filter;
        // Tolerance in t for 1e-6 voxel along the ray.
        let tol = 1e-6 / dir.length();
        for (cell, t_in, t_out) in CellWalk::new(origin, dir, t0, t1, self.grid.dims) {
            if !self.grid.is_candidate(cell) || t_out <= t_in {
                continue;
            }
            stats.candidate_cells += 1;
            let c = cell_coefficients(self.field, cell[0], cell[1], cell[2]);
            let base = DVec3::new(cell[0] as f64, cell[1] as f64, cell[2] as f64);
            let local = |t: f64| origin + dir * t - base;
            let phi = |t: f64| sign * interp_value(filter, &c, local(t));
            let phi_d = |t: f64| {
                let (v, g) = interp_gradient(filter, &c, local(t));
                (sign * v, sign * g.dot(dir))
            };
            let (f_in, d_in) = phi_d(t_in);
            let guess = hint.filter(|h| h.cell == cell).map(|h| h.t);
            let (root, n) = root_in_cell(phi, phi_d, t_in, t_out, f_in, d_in, guess, tol);
            stats.evaluations += 1 + n as u64;
            if let Some(t) = root {
                return Some(RayHit { t, cell });
            }
        }
        None
    }

    #[allow(clippy::too_many_arguments)]
    fn cast_steps(
        &self,
        origin: DVec3,
        dir: DVec3,
        t0: f64,
        t1: f64,
        sign: f64,
        step: f64,
        stats: &mut RenderStats,
    ) -> Option<RayHit> {
        let dt = step / dir.length();
        // The last sample taken, as long as the cells since then were all sampled.
        let mut last: Option<(f64, f64)> = None;
        for (cell, t_in, t_out) in CellWalk::new(origin, dir, t0, t1, self.grid.dims) {
            if !self.grid.is_candidate(cell) {
                last = None;
                continue;
            }
            stats.candidate_cells += 1;
            let c = cell_coefficients(self.field, cell[0], cell[1], cell[2]);
            let base = DVec3::new(cell[0] as f64, cell[1] as f64, cell[2] as f64);
            let ray = (origin, dir, t0, dt, sign);
            if let Some(t) = self.step_cell(&c, base, ray, t_in, t_out, &mut last, stats) {
                return Some(RayHit { t, cell });
            }
        }
        None
    }

    /// Constant-step sampling inside one candidate cell: the samples t0 + n·dt in
    /// [t_in, t_out] of `ray` = (origin, dir, t0, dt, sign); `last` is the previous sample while
    /// the cells since it were all sampled, so a crossing between cells is interpolated.
    /// GPU twin: `step_cell`.
    #[allow(clippy::too_many_arguments)]
    fn step_cell(
        &self,
        c: &CellCoefficients,
        base: DVec3,
        ray: (DVec3, DVec3, f64, f64, f64),
        t_in: f64,
        t_out: f64,
        last: &mut Option<(f64, f64)>,
        stats: &mut RenderStats,
    ) -> Option<f64> {
        let (origin, dir, t0, dt, sign) = ray;
        let mut n = ((t_in - t0) / dt).ceil();
        loop {
            let t = t0 + n * dt;
            if t > t_out {
                return None;
            }
            let v = sign * interp_value(self.filter, c, origin + dir * t - base);
            stats.evaluations += 1;
            if v <= 0.0 {
                return Some(match *last {
                    Some((tp, vp)) => tp + (t - tp) * vp / (vp - v),
                    None => t,
                });
            }
            *last = Some((t, v));
            n += 1.0;
        }
    }
}
