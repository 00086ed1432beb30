//! The bound-constrained QP of the smooth field on its band, solved by MPRGP.

use super::band::{sigma, Band, CHUNK};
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

/// [`Stats`] accumulated in four interleaved lanes (independent dependency chains).
#[derive(Clone, Copy)]
pub(super) struct Lanes {
    pub(super) a: [[f64; 4]; 3],
    pub(super) m: f64,
    pub(super) inv_abar: f64,
}

impl Lanes {
    /// Add one entry (value, gradient) with sign `sg` to lane `l`.
    #[inline(always)]
    pub(super) fn add(&mut self, l: usize, sg: f64, f: f64, g: f64) {
        // Selects only, no branches: whether an entry is free or chopped follows the surface,
        // which the branch predictor cannot.
        let slack = sg * f - self.m;
        let gz = sg * g;
        let free = slack > 0.0;
        let chopped = !free & (gz < 0.0);
        let a = &mut self.a;
        let ga = if free | chopped { g.abs() } else { 0.0 };
        a[0][l] = if ga > a[0][l] { ga } else { a[0][l] };
        let reduced = slack * self.inv_abar;
        let gm = if gz < reduced { gz } else { reduced };
        a[1][l] += if chopped { g * g } else { 0.0 };
        a[2][l] += if free { gz * gm } else { 0.0 };
    }

    pub(super) fn new(m: f64, inv_abar: f64) -> Lanes {
        Lanes {
            a: [[0.0; 4]; 3],
            m,
            inv_abar,
        }
    }

    pub(super) fn total(&self) -> Stats {
        let a = &self.a;
        Stats {
            projected_gradient: a[0][0].max(a[0][1]).max(a[0][2].max(a[0][3])),
            chopped_sq: (a[1][0] + a[1][1]) + (a[1][2] + a[1][3]),
            reduced_free: (a[2][0] + a[2][1]) + (a[2][2] + a[2][3]),
        }
    }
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
    /// The direction.
    pub(super) p: Vec<f64>,
    pub(super) ap: Vec<f64>,
    /// The operator's scratch (zero off the unknowns between uses).
    pub(super) scratch: Scratch,
    pub(super) matvecs: usize,
}

impl Mprgp<'_> {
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
            .zip(band.inside.par_chunks(CHUNK))
            .map(|((fc, gc), ic)| {
                let mut acc = Lanes::new(m, inv_abar);
                let ((fq, ft), (gq, gt), (iq, it)) = (
                    fc.as_chunks::<4>(),
                    gc.as_chunks::<4>(),
                    ic.as_chunks::<4>(),
                );
                for ((f4, g4), i4) in fq.iter().zip(gq).zip(iq) {
                    for l in 0..4 {
                        acc.add(l, sigma(i4[l]), f4[l], g4[l]);
                    }
                }
                for ((&f, &g), &i) in ft.iter().zip(gt).zip(it) {
                    acc.add(0, sigma(i), f, g);
                }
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
            inside: &self.band.inside[..self.band.n_unknown],
            m: self.m,
        };
        self.band
            .apply(&self.p, &mut self.ap, &mut self.scratch, &dots)
    }

    /// p = φ − β p on the free set, 0 on the active set (β = 0: restart).
    pub(super) fn conjugate(&mut self, beta: f64) {
        let (band, m) = (self.band, self.m);
        let (f, g) = (&*self.f, &self.g);
        self.p.par_iter_mut().enumerate().for_each(|(u, pv)| {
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
                let ic = &band.inside[base..base + len];
                let k = StepConsts {
                    alpha,
                    beta: beta.unwrap_or(0.0),
                    keep_direction: beta.is_none(),
                    m,
                };
                // Four lanes (fixed-size arrays: no bounds checks, the accumulators stay in
                // registers); no branch in the loop.
                let mut clamps = 0;
                let (fq, ft) = fc.as_chunks_mut::<4>();
                let (gq, gt) = gc.as_chunks_mut::<4>();
                let (pq, pt) = pc.as_chunks_mut::<4>();
                let (aq, at) = apc.as_chunks_mut::<4>();
                let (iq, it) = ic.as_chunks::<4>();
                for ((((f4, g4), p4), a4), i4) in fq.iter_mut().zip(gq).zip(pq).zip(aq).zip(iq) {
                    for l in 0..4 {
                        clamps += k.entry(
                            Entry {
                                f: &mut f4[l],
                                g: &mut g4[l],
                                p: &mut p4[l],
                                ap: &mut a4[l],
                            },
                            i4[l],
                            l,
                            &mut acc,
                        );
                    }
                }
                for ((((f, g), p), ap), &i) in ft.iter_mut().zip(gt).zip(pt).zip(at).zip(it) {
                    clamps += k.entry(Entry { f, g, p, ap }, i, 0, &mut acc);
                }
                // The few clamped entries left their correction in `ap`.
                let clamped: Vec<(u32, f64)> = if clamps == 0 {
                    Vec::new()
                } else {
                    apc.iter()
                        .enumerate()
                        .filter(|(_, &r)| r != 0.0)
                        .map(|(o, &r)| ((base + o) as u32, r))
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

/// One entry of [`Mprgp::step`]'s vectors.
pub(super) struct Entry<'a> {
    pub(super) f: &'a mut f64,
    pub(super) g: &'a mut f64,
    pub(super) p: &'a mut f64,
    /// `(A p)` on entry; the projection correction on return (0 where not clamped).
    pub(super) ap: &'a mut f64,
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
    /// Step one entry (accumulated in lane `l`); 1 when the step was clamped onto the bound,
    /// with the projection correction `sg m − (f − α p)` left in `ap`.
    #[inline(always)]
    pub(super) fn entry(&self, e: Entry, inside: bool, l: usize, acc: &mut Lanes) -> u32 {
        let (alpha, m) = (self.alpha, self.m);
        let sg = sigma(inside);
        let pv = *e.p;
        let nf = *e.f - alpha * pv;
        let clamp = (sg * nf - m < SNAP) & (pv != 0.0);
        let fv = if clamp { sg * m } else { nf };
        *e.f = fv;
        let gv = *e.g - alpha * *e.ap;
        *e.g = gv;
        acc.add(l, sg, fv, gv);
        let next = if sg * fv > m {
            gv - self.beta * pv
        } else {
            0.0
        };
        *e.p = if self.keep_direction { pv } else { next };
        *e.ap = if clamp { sg * m - nf } else { 0.0 };
        u32::from(clamp)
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
    let mut st = Mprgp {
        band,
        fixed,
        m,
        inv_abar: band.norm_bound() / 1.9,
        f,
        g: vec![0.0; n],
        p: vec![0.0; n],
        ap: vec![0.0; n],
        scratch: band.stencil.scratch(),
        matvecs: 0,
    };
    let mut rr = RoundReport {
        initial_energy: band.energy(st.f, fixed),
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
    rr.energy = band.energy(f, fixed);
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
