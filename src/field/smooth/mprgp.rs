//! The bound-constrained QP of the smooth field on its band, solved by MPRGP.

use super::band::{Band, CHUNK};
use super::stencil::{Dots, Scratch};
use super::RoundReport;
use crate::progress::{check, Cancelled, Progress};
use rayon::prelude::*;

// ---------------------------------------------------------------------------------------------
// The bound-constrained QP: min ½ fᵀAf − bᵀf over the band with σf ≥ m, where A is the
// Hessian of ½E on the band (Δ² restricted to it, plus the edge term) and b comes from the
// fixed values.

/// What the solver steers by, in the z = σf variables: φ is the gradient on the free set, β the
/// chopped gradient on the active set (the part that would leave the bound), φ̃ the free gradient
/// reduced to the steps the bounds allow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Stats {
    /// ‖gᴾ‖∞: the largest entry of the projected gradient (the stopping test).
    pub(super) projected_gradient: f64,
    /// ‖β‖².
    pub(super) chopped_sq: f64,
    /// φ̃ᵀφ (with ‖β‖², the proportioning test).
    pub(super) reduced_free: f64,
}

pub(super) const NO_STATS: Stats = Stats {
    projected_gradient: 0.0,
    chopped_sq: 0.0,
    reduced_free: 0.0,
};

pub(super) fn merge(a: Stats, b: Stats) -> Stats {
    Stats {
        projected_gradient: a.projected_gradient.max(b.projected_gradient),
        chopped_sq: a.chopped_sq + b.chopped_sq,
        reduced_free: a.reduced_free + b.reduced_free,
    }
}

/// Entries the step and the stats handle together: each lane keeps its own sums (fixed order,
/// so the result does not depend on the thread count) and the per-lane loops vectorise.
pub(super) const LANES: usize = 8;

/// [`Stats`] accumulated in [`LANES`] interleaved lanes.
#[derive(Clone, Copy)]
pub(super) struct Lanes {
    projected: [f64; LANES],
    chopped: [f64; LANES],
    reduced: [f64; LANES],
    m: f64,
    inv_abar: f64,
}

impl Lanes {
    pub(super) fn new(m: f64, inv_abar: f64) -> Lanes {
        Lanes {
            projected: [0.0; LANES],
            chopped: [0.0; LANES],
            reduced: [0.0; LANES],
            m,
            inv_abar,
        }
    }

    /// Add one block of entries: signs `sg`, values `f`, gradients `g`.
    #[inline(always)]
    pub(super) fn add(&mut self, sg: &[f64; LANES], f: &[f64; LANES], g: &[f64; LANES]) {
        // Selects only, no branches: whether an entry is free or chopped follows the surface,
        // which the branch predictor cannot.
        for l in 0..LANES {
            let slack = sg[l] * f[l] - self.m;
            let gz = sg[l] * g[l];
            let free = slack > 0.0;
            let chopped = !free & (gz < 0.0);
            let ga = if free | chopped { g[l].abs() } else { 0.0 };
            self.projected[l] = if ga > self.projected[l] {
                ga
            } else {
                self.projected[l]
            };
            let reduced = slack * self.inv_abar;
            let gm = if gz < reduced { gz } else { reduced };
            self.chopped[l] += if chopped { g[l] * g[l] } else { 0.0 };
            self.reduced[l] += if free { gz * gm } else { 0.0 };
        }
    }

    /// Add the entries of a block's tail (fewer than [`LANES`]).
    pub(super) fn add_tail(&mut self, sg: &[f64], f: &[f64], g: &[f64]) {
        let mut b = ([1.0; LANES], [self.m + 1.0; LANES], [0.0; LANES]);
        b.0[..sg.len()].copy_from_slice(sg);
        b.1[..f.len()].copy_from_slice(f);
        b.2[..g.len()].copy_from_slice(g);
        // Padding: free entries with a zero gradient, which add nothing.
        self.add(&b.0, &b.1, &b.2);
    }

    pub(super) fn total(&self) -> Stats {
        Stats {
            projected_gradient: self.projected.iter().fold(0.0, |a: f64, &b| a.max(b)),
            chopped_sq: lane_sum(&self.chopped),
            reduced_free: lane_sum(&self.reduced),
        }
    }
}

/// The lanes' sum in a fixed order (pairwise).
pub(super) fn lane_sum(v: &[f64; LANES]) -> f64 {
    let mut w = *v;
    let mut n = LANES;
    while n > 1 {
        n /= 2;
        for l in 0..n {
            w[l] = w[2 * l] + w[2 * l + 1];
        }
    }
    w[0]
}

/// A step that ends this close to a bound lands on it.
pub(super) const SNAP: f64 = 1e-12;

/// The state of MPRGP on one band.
pub(super) struct Mprgp<'a> {
    pub(super) band: &'a Band,
    pub(super) fixed: &'a [f64],
    pub(super) m: f64,
    /// 1/ᾱ, ᾱ ≤ 2/‖A‖ the step of the projected gradient step (for the reduced gradient φ̃).
    pub(super) inv_abar: f64,
    pub(super) f: &'a mut [f64],
    pub(super) g: Vec<f64>,
    /// The direction and its image, in single precision: they only steer the steps (f and g
    /// stay double), and half the bytes make the iteration faster where it is bandwidth-bound.
    pub(super) p: Vec<f32>,
    pub(super) ap: Vec<f32>,
    /// The operator's scratch for the gradient and the energy, and for the directions (both
    /// zero off the unknowns between uses).
    pub(super) scratch: Scratch<f64>,
    pub(super) directions: Scratch<f32>,
    pub(super) matvecs: usize,
}

impl<'a> Mprgp<'a> {
    /// The solver's state at `f` (gradient and direction still to be computed).
    pub(super) fn new(band: &'a Band, fixed: &'a [f64], f: &'a mut [f64], m: f64) -> Mprgp<'a> {
        let n = band.n_unknown;
        Mprgp {
            band,
            fixed,
            m,
            inv_abar: band.norm_bound() / 1.9,
            f,
            g: vec![0.0; n],
            p: vec![0.0; n],
            ap: vec![0.0; n],
            scratch: band.stencil.scratch(),
            directions: band.stencil.scratch(),
            matvecs: 0,
        }
    }

    /// `g = Af − b` from scratch, and the stats.
    pub(super) fn refresh_gradient(&mut self) -> Stats {
        self.band
            .gradient(self.f, self.fixed, &mut self.g, &mut self.scratch);
        self.matvecs += 1;
        self.stats()
    }

    pub(super) fn stats(&self) -> Stats {
        let (band, m, inv_abar) = (self.band, self.m, self.inv_abar);
        let (f, g) = (&*self.f, &self.g);
        let parts: Vec<Stats> = f
            .par_chunks(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .zip(band.sign.par_chunks(CHUNK))
            .map(|((fc, gc), sc)| {
                let mut acc = Lanes::new(m, inv_abar);
                let ((fq, ft), (gq, gt), (sq, st)) = (
                    fc.as_chunks::<LANES>(),
                    gc.as_chunks::<LANES>(),
                    sc.as_chunks::<LANES>(),
                );
                for ((f8, g8), s8) in fq.iter().zip(gq).zip(sq) {
                    acc.add(s8, f8, g8);
                }
                acc.add_tail(st, ft, gt);
                acc.total()
            })
            .collect();
        parts.into_iter().fold(NO_STATS, merge)
    }

    /// `ap = A p`, with `(pᵀAp, gᵀp, (gᵀAp)_free, (‖Ap‖²)_free)`.
    pub(super) fn apply(&mut self) -> [f64; 4] {
        self.matvecs += 1;
        let dots = Dots {
            g: &self.g,
            f: self.f,
            sign: &self.band.sign,
            m: self.m,
        };
        self.band
            .apply(&self.p, &mut self.ap, &mut self.directions, &dots)
    }

    /// p = φ − β p on the free set, 0 on the active set (β = 0: restart).
    pub(super) fn conjugate(&mut self, beta: f64) {
        let m = self.m;
        let (f, g) = (&*self.f, &self.g);
        self.p
            .par_chunks_mut(CHUNK)
            .zip(f.par_chunks(CHUNK))
            .zip(g.par_chunks(CHUNK))
            .zip(self.band.sign.par_chunks(CHUNK))
            .for_each(|(((pc, fc), gc), sc)| {
                for (((pv, &fv), &gv), &sg) in pc.iter_mut().zip(fc).zip(gc).zip(sc) {
                    *pv = if sg * fv > m {
                        (gv - beta * *pv as f64) as f32
                    } else {
                        0.0
                    };
                }
            });
    }

    /// The projected step `f ← P(f − α p)`, `g ← g − α Ap + A r` with `r` the (sparse)
    /// projection correction, and with `beta` the next direction `p ← φ − β p` (0 on the active
    /// set). Returns the stats after (taken before the sparse correction of `g` when a bound was
    /// hit: then approximate) and whether a bound was hit.
    pub(super) fn step(&mut self, alpha: f64, beta: Option<f64>) -> (Stats, bool) {
        let (band, m, inv_abar) = (self.band, self.m, self.inv_abar);
        let parts: Vec<(Stats, Vec<(u32, f64)>)> = self
            .f
            .par_chunks_mut(CHUNK)
            .zip(self.g.par_chunks_mut(CHUNK))
            .zip(self.p.par_chunks_mut(CHUNK))
            .zip(self.ap.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (((fc, gc), pc), apc))| {
                let mut acc = Lanes::new(m, inv_abar);
                let base = c * CHUNK;
                let len = fc.len();
                let sc = &band.sign[base..base + len];
                let k = StepConsts {
                    alpha,
                    beta: beta.unwrap_or(0.0),
                    keep_direction: beta.is_none(),
                    m,
                };
                // Blocks of lanes (fixed-size arrays: no bounds checks, the accumulators stay
                // in registers); no branch in the loop. The tail goes through a padded block.
                let mut clamps = 0;
                let (fq, ft) = fc.as_chunks_mut::<LANES>();
                let (gq, gt) = gc.as_chunks_mut::<LANES>();
                let (pq, pt) = pc.as_chunks_mut::<LANES>();
                let (aq, at) = apc.as_chunks_mut::<LANES>();
                let (sq, st) = sc.as_chunks::<LANES>();
                for ((((f8, g8), p8), a8), s8) in fq.iter_mut().zip(gq).zip(pq).zip(aq).zip(sq) {
                    clamps += k.block(
                        Block {
                            f: f8,
                            g: g8,
                            p: p8,
                            ap: a8,
                        },
                        s8,
                        &mut acc,
                    );
                }
                if !ft.is_empty() {
                    let t = ft.len();
                    let mut pad = PaddedBlock::new(m);
                    pad.f[..t].copy_from_slice(ft);
                    pad.g[..t].copy_from_slice(gt);
                    pad.p[..t].copy_from_slice(pt);
                    pad.ap[..t].copy_from_slice(at);
                    pad.sg[..t].copy_from_slice(st);
                    let sg = pad.sg;
                    clamps += k.block(pad.block(), &sg, &mut acc);
                    ft.copy_from_slice(&pad.f[..t]);
                    gt.copy_from_slice(&pad.g[..t]);
                    pt.copy_from_slice(&pad.p[..t]);
                    at.copy_from_slice(&pad.ap[..t]);
                }
                // The few clamped entries left their correction in `ap`.
                let clamped: Vec<(u32, f64)> = if clamps == 0 {
                    Vec::new()
                } else {
                    apc.iter()
                        .enumerate()
                        .filter(|(_, &r)| r != 0.0)
                        .map(|(o, &r)| ((base + o) as u32, r as f64))
                        .collect()
                };
                (acc.total(), clamped)
            })
            .collect();
        // In chunk order: the same result whatever the thread count.
        let stats = parts.iter().fold(NO_STATS, |a, p| merge(a, p.0));
        let mut hit = false;
        for (_, clamped) in &parts {
            for &(u, r) in clamped {
                band.add_column(u as usize, r, &mut self.g);
                hit = true;
            }
        }
        (stats, hit)
    }
}

/// One block of [`Mprgp::step`]'s vectors.
pub(super) struct Block<'a> {
    pub(super) f: &'a mut [f64; LANES],
    pub(super) g: &'a mut [f64; LANES],
    pub(super) p: &'a mut [f32; LANES],
    /// `(A p)` on entry; the projection correction on return (0 where not clamped).
    pub(super) ap: &'a mut [f32; LANES],
}

/// A chunk's last, partial block padded to [`LANES`] with entries the step leaves unchanged
/// and the stats ignore (free, zero gradient and direction).
struct PaddedBlock {
    f: [f64; LANES],
    g: [f64; LANES],
    p: [f32; LANES],
    ap: [f32; LANES],
    sg: [f64; LANES],
}

impl PaddedBlock {
    fn new(m: f64) -> PaddedBlock {
        PaddedBlock {
            f: [m + 1.0; LANES],
            g: [0.0; LANES],
            p: [0.0; LANES],
            ap: [0.0; LANES],
            sg: [1.0; LANES],
        }
    }

    fn block(&mut self) -> Block<'_> {
        Block {
            f: &mut self.f,
            g: &mut self.g,
            p: &mut self.p,
            ap: &mut self.ap,
        }
    }
}

/// The step's scalars.
#[derive(Clone, Copy)]
pub(super) struct StepConsts {
    pub(super) alpha: f64,
    /// The next direction `p ← φ − β p`, unless `keep_direction`.
    pub(super) beta: f64,
    pub(super) keep_direction: bool,
    pub(super) m: f64,
}

impl StepConsts {
    /// Step one block of entries with signs `sg` (accumulated in `acc`); returns how many were
    /// clamped onto their bound, each with the projection correction `sg m − (f − α p)` left
    /// in `ap`.
    #[inline(always)]
    pub(super) fn block(&self, e: Block, sg: &[f64; LANES], acc: &mut Lanes) -> u32 {
        let (alpha, m) = (self.alpha, self.m);
        let mut nf = [0.0; LANES];
        let mut clamp = [false; LANES];
        for l in 0..LANES {
            nf[l] = e.f[l] - alpha * e.p[l] as f64;
            clamp[l] = (sg[l] * nf[l] - m < SNAP) & (e.p[l] != 0.0);
            e.f[l] = if clamp[l] { sg[l] * m } else { nf[l] };
            e.g[l] -= alpha * e.ap[l] as f64;
        }
        acc.add(sg, e.f, e.g);
        let mut clamps = 0;
        for l in 0..LANES {
            let next = if sg[l] * e.f[l] > m {
                (e.g[l] - self.beta * e.p[l] as f64) as f32
            } else {
                0.0
            };
            e.p[l] = if self.keep_direction { e.p[l] } else { next };
            e.ap[l] = if clamp[l] {
                (sg[l] * m - nf[l]) as f32
            } else {
                0.0
            };
            clamps += u32::from(clamp[l]);
        }
        clamps
    }
}

/// Solve the QP by MPRGP from `f` (projected onto the constraints first); `f` holds the
/// solution on return. The expansion step is the projected CG step (its projection is sparse,
/// so the gradient is updated column by column), after which the conjugate direction is kept
/// within the new face.
pub(super) fn solve(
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
    let mut st = Mprgp::new(band, fixed, f, m);
    let mut rr = RoundReport {
        initial_energy: band.energy(st.f, fixed, &mut st.scratch),
        ..RoundReport::default()
    };
    // Proportioning threshold Γ².
    let gamma2 = 1.0;
    let mut stats = st.refresh_gradient();
    st.conjugate(0.0);
    let mut since_refresh = 0;
    let mut exact = true;
    loop {
        if stats.projected_gradient <= tol && !exact {
            // The stats after a step that hit a bound are approximate: confirm.
            stats = st.stats();
        }
        rr.projected_gradient = stats.projected_gradient;
        if stats.projected_gradient <= tol || rr.iterations >= max_iter {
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
        if stats.chopped_sq <= gamma2 * stats.reduced_free {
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
                        gv[u] as f32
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
    rr.energy = band.energy(st.f, fixed, &mut st.scratch);
    let f = st.f;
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
