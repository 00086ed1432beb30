//! The bound-constrained QP of the smooth field on its band, solved by MPRGP, its loops on the
//! SIMD lanes of `lanes`.

use super::band::{sigma, Band, CHUNK};
use super::dots::Dots;
use super::lanes::{merge, padded, sigma_times, Lanes, Stats, LANES, NO_STATS};
use super::stencil::Scratch;
use super::vector::{self, Kernel, Vector};
use super::RoundReport;
use crate::progress::{check, Cancelled, Progress};
use rayon::prelude::*;

// ---------------------------------------------------------------------------------------------
// The bound-constrained QP: min ½ fᵀAf − bᵀf over the band with σf ≥ m, where A is the
// Hessian of ½E on the band (Δ² restricted to it, plus the edge term) and b comes from the
// fixed values.

/// A step that ends this close to a bound lands on it.
pub(super) const SNAP: f32 = 1e-12;

/// The state of MPRGP on one band, in single precision: the iteration is a few passes over
/// vectors of the unknowns, and in [`LANES`]-wide SIMD they run 3–4× faster than the same
/// loops in double precision, which the compiler leaves mostly scalar (BENCHMARKS.md, session
/// 25). The gradient is computed from scratch in double precision at the start and every
/// [`REFRESH`] iterations; the field is stored in single precision anyway.
pub(super) struct Mprgp<'a> {
    pub(super) band: &'a Band,
    pub(super) fixed: &'a [f64],
    /// The source per unknown (empty: none; [`Band::gradient`]).
    pub(super) source: &'a [f64],
    pub(super) m: f32,
    /// 1/ᾱ, ᾱ ≤ 2/‖A‖ the step of the projected gradient step (for the reduced gradient φ̃).
    pub(super) inv_abar: f32,
    pub(super) f: Vec<f32>,
    pub(super) g: Vec<f32>,
    /// The direction and its image.
    pub(super) p: Vec<f32>,
    pub(super) ap: Vec<f32>,
    /// The operator's scratch for the gradient and the energy, and for the directions (both
    /// zero off the unknowns between uses).
    pub(super) scratch: Scratch<f64>,
    pub(super) directions: Scratch<f32>,
    pub(super) matvecs: usize,
}

/// Iterations between two gradients computed from scratch (against drift of the recurrences).
pub(super) const REFRESH: usize = 100;

impl<'a> Mprgp<'a> {
    /// The solver's state at `f` (gradient and direction still to be computed).
    pub(super) fn new(
        band: &'a Band,
        fixed: &'a [f64],
        source: &'a [f64],
        f: &[f64],
        m: f64,
    ) -> Mprgp<'a> {
        let n = band.n_unknown;
        Mprgp {
            band,
            fixed,
            source,
            m: m as f32,
            inv_abar: (band.norm_bound() / 1.9) as f32,
            // σ is each entry's sign bit from here on (`lanes::sigma_times`): a feasible f
            // has it but where f = 0 (a zero margin), which takes σ's sign.
            f: f.par_iter()
                .zip(&band.inside[..n])
                .map(|(&v, &inside)| (v.abs() as f32).copysign(sigma(inside) as f32))
                .collect(),
            g: vec![0.0; n],
            p: vec![0.0; n],
            ap: vec![0.0; n],
            scratch: band.stencil.scratch(),
            directions: band.stencil.scratch(),
            matvecs: 0,
        }
    }

    /// The unknowns in double precision.
    fn wide_f(&self) -> Vec<f64> {
        self.f.par_iter().map(|&v| f64::from(v)).collect()
    }

    /// `g = Af − b` from scratch (in double precision), and the stats.
    pub(super) fn refresh_gradient(&mut self) -> Stats {
        let f = self.wide_f();
        let mut g = vec![0.0; f.len()];
        self.band
            .gradient(&f, self.fixed, self.source, &mut g, &mut self.scratch);
        self.g
            .par_iter_mut()
            .zip(&g)
            .for_each(|(out, &v)| *out = v as f32);
        self.matvecs += 1;
        self.stats()
    }

    pub(super) fn stats(&self) -> Stats {
        let (m, inv_abar) = (self.m, self.inv_abar);
        let parts: Vec<Stats> = self
            .f
            .par_chunks(CHUNK)
            .zip(self.g.par_chunks(CHUNK))
            .map(|(f, g)| vector::run(ChunkStats { f, g, m, inv_abar }))
            .collect();
        parts.into_iter().fold(NO_STATS, merge)
    }

    /// `ap = A p`, with `(pᵀAp, gᵀp, (gᵀAp)_free, (‖Ap‖²)_free)`.
    pub(super) fn apply(&mut self) -> [f64; 4] {
        self.matvecs += 1;
        let dots = Dots {
            g: &self.g,
            f: &self.f,
            m: self.m,
        };
        self.band
            .apply(&self.p, &mut self.ap, &mut self.directions, &dots)
    }

    /// p = φ − β p on the free set, 0 on the active set (β = 0: restart).
    pub(super) fn conjugate(&mut self, beta: f64) {
        self.set_direction(DirectionRule::Conjugate {
            m: self.m,
            beta: beta as f32,
        });
    }

    /// The proportioning direction: the chopped gradient β (`g` where an entry is at its
    /// bound and the gradient would take it off), 0 elsewhere.
    pub(super) fn chopped_direction(&mut self) {
        self.set_direction(DirectionRule::Chopped { m: self.m });
    }

    /// `p ← rule(p, f, g)` chunk by chunk.
    fn set_direction(&mut self, rule: DirectionRule) {
        self.p
            .par_chunks_mut(CHUNK)
            .zip(self.f.par_chunks(CHUNK))
            .zip(self.g.par_chunks(CHUNK))
            .for_each(|((p, f), g)| vector::run(ChunkDirection { rule, p, f, g }));
    }

    /// The projected step `f ← P(f − α p)`, `g ← g − α Ap + A r` with `r` the (sparse)
    /// projection correction, and with `beta` the next direction `p ← φ − β p` (0 on the active
    /// set). Returns the stats after (taken before the sparse correction of `g` when a bound was
    /// hit: then approximate) and whether a bound was hit.
    pub(super) fn step(&mut self, alpha: f64, beta: Option<f64>) -> (Stats, bool) {
        let (band, m, inv_abar) = (self.band, self.m, self.inv_abar);
        let scalars = StepScalars {
            alpha: alpha as f32,
            beta: beta.unwrap_or(0.0) as f32,
            keep_direction: beta.is_none(),
            m,
            inv_abar,
        };
        let parts: Vec<(Stats, Vec<(u32, f64)>)> = self
            .f
            .par_chunks_mut(CHUNK)
            .zip(self.g.par_chunks_mut(CHUNK))
            .zip(self.p.par_chunks_mut(CHUNK))
            .zip(self.ap.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (((f, g), p), ap))| {
                vector::run(ChunkStep {
                    scalars,
                    base: c * CHUNK,
                    f,
                    g,
                    p,
                    ap,
                })
            })
            .collect();
        // In chunk order: the same result whatever the thread count.
        let stats = parts.iter().fold(NO_STATS, |a, p| merge(a, p.0));
        // The columns' terms found in parallel (through the region index: most of their
        // cost), added in chunk and column order: the same sums whatever the thread count.
        let terms: Vec<Vec<(u32, f64)>> = parts
            .par_iter()
            .map(|(_, clamped)| {
                let mut out = Vec::new();
                for &(u, r) in clamped {
                    band.column_terms(u as usize, r, |j, v| out.push((j as u32, v)));
                }
                out
            })
            .collect();
        let hit = parts.iter().any(|(_, clamped)| !clamped.is_empty());
        for &(j, v) in terms.iter().flatten() {
            self.g[j as usize] += v as f32;
        }
        (stats, hit)
    }
}

/// The directions [`Mprgp::set_direction`] sets.
#[derive(Clone, Copy)]
pub(super) enum DirectionRule {
    /// p = φ − β p on the free set, 0 on the active set.
    Conjugate { m: f32, beta: f32 },
    /// The chopped gradient: `g` where an entry is at its bound and the gradient would take it
    /// off, 0 elsewhere.
    Chopped { m: f32 },
}

impl DirectionRule {
    #[inline(always)]
    fn direction<V: Vector>(self, p: V, f: V, g: V) -> V {
        let zero = V::zero();
        match self {
            DirectionRule::Conjugate { m, beta } => f
                .abs()
                .cmp_gt(V::splat(m))
                .blend(g - V::splat(beta) * p, zero),
            DirectionRule::Chopped { m } => {
                let active = !f.abs().cmp_gt(V::splat(m));
                (active & sigma_times(g, f).cmp_lt(zero)).blend(g, zero)
            }
        }
    }
}

/// [`Mprgp::set_direction`] on one chunk (the tail padded with zeros).
pub(super) struct ChunkDirection<'a> {
    pub(super) rule: DirectionRule,
    pub(super) p: &'a mut [f32],
    pub(super) f: &'a [f32],
    pub(super) g: &'a [f32],
}

impl Kernel for ChunkDirection<'_> {
    type Output = ();
    #[inline(always)]
    fn run<V: Vector>(self) {
        let (pq, pt) = self.p.as_chunks_mut::<LANES>();
        let ((fq, ft), (gq, gt)) = (self.f.as_chunks::<LANES>(), self.g.as_chunks::<LANES>());
        for ((p8, f8), g8) in pq.iter_mut().zip(fq).zip(gq) {
            *p8 = self
                .rule
                .direction(V::load(p8), V::load(f8), V::load(g8))
                .store();
        }
        if !pt.is_empty() {
            let t = pt.len();
            let next = self
                .rule
                .direction::<V>(padded(pt, 0.0), padded(ft, 0.0), padded(gt, 0.0))
                .store();
            pt.copy_from_slice(&next[..t]);
        }
    }
}

/// [`Mprgp::stats`] on one chunk.
pub(super) struct ChunkStats<'a> {
    pub(super) f: &'a [f32],
    pub(super) g: &'a [f32],
    pub(super) m: f32,
    pub(super) inv_abar: f32,
}

impl Kernel for ChunkStats<'_> {
    type Output = Stats;
    #[inline(always)]
    fn run<V: Vector>(self) -> Stats {
        let mut acc = Lanes::<V>::new(self.m, self.inv_abar);
        let ((fq, ft), (gq, gt)) = (self.f.as_chunks::<LANES>(), self.g.as_chunks::<LANES>());
        for (f8, g8) in fq.iter().zip(gq) {
            acc.add(V::load(f8), V::load(g8));
        }
        acc.add_tail(ft, gt);
        acc.total()
    }
}

/// The step's scalars.
#[derive(Clone, Copy)]
pub(super) struct StepScalars {
    pub(super) alpha: f32,
    /// The next direction `p ← φ − β p`, unless `keep_direction`.
    pub(super) beta: f32,
    pub(super) keep_direction: bool,
    pub(super) m: f32,
    pub(super) inv_abar: f32,
}

/// [`Mprgp::step`] on one chunk of the unknowns (from index `base`): its stats, and its
/// clamped entries with their projection corrections.
pub(super) struct ChunkStep<'a> {
    pub(super) scalars: StepScalars,
    pub(super) base: usize,
    pub(super) f: &'a mut [f32],
    pub(super) g: &'a mut [f32],
    pub(super) p: &'a mut [f32],
    pub(super) ap: &'a mut [f32],
}

impl Kernel for ChunkStep<'_> {
    type Output = (Stats, Vec<(u32, f64)>);
    #[inline(always)]
    fn run<V: Vector>(self) -> Self::Output {
        let sc = self.scalars;
        let k = StepConsts::<V> {
            alpha: V::splat(sc.alpha),
            beta: V::splat(sc.beta),
            keep_direction: sc.keep_direction,
            m: V::splat(sc.m),
        };
        let mut acc = Lanes::<V>::new(sc.m, sc.inv_abar);
        let (base, len) = (self.base, self.f.len());
        // Blocks of lanes in SIMD registers, no branch in the loop but where a block clamped
        // an entry; the tail goes through a padded block. The few clamped entries leave their
        // correction in `ap`: collected per block from the clamp mask, without a second pass
        // over the chunk.
        let mut clamped: Vec<(u32, f64)> = Vec::new();
        let mut collect = |mask: u32, first: usize, ap: &[f32]| {
            let mut bits = mask;
            while bits != 0 {
                let l = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if ap[l] != 0.0 {
                    clamped.push(((base + first + l) as u32, f64::from(ap[l])));
                }
            }
        };
        let (fq, ft) = self.f.as_chunks_mut::<LANES>();
        let (gq, gt) = self.g.as_chunks_mut::<LANES>();
        let (pq, pt) = self.p.as_chunks_mut::<LANES>();
        let (aq, at) = self.ap.as_chunks_mut::<LANES>();
        for (b, (((f8, g8), p8), a8)) in fq.iter_mut().zip(gq).zip(pq).zip(aq).enumerate() {
            let mask = k.block(
                Block {
                    f: f8,
                    g: g8,
                    p: p8,
                    ap: a8,
                },
                &mut acc,
            );
            if mask != 0 {
                collect(mask, b * LANES, a8);
            }
        }
        if !ft.is_empty() {
            let t = ft.len();
            let mut pad = PaddedBlock::new(sc.m);
            pad.f[..t].copy_from_slice(ft);
            pad.g[..t].copy_from_slice(gt);
            pad.p[..t].copy_from_slice(pt);
            pad.ap[..t].copy_from_slice(at);
            let mask = k.block(pad.block(), &mut acc);
            ft.copy_from_slice(&pad.f[..t]);
            gt.copy_from_slice(&pad.g[..t]);
            pt.copy_from_slice(&pad.p[..t]);
            at.copy_from_slice(&pad.ap[..t]);
            collect(mask, len - t, &pad.ap);
        }
        (acc.total(), clamped)
    }
}

/// One block of [`Mprgp::step`]'s vectors.
pub(super) struct Block<'a> {
    pub(super) f: &'a mut [f32; LANES],
    pub(super) g: &'a mut [f32; LANES],
    pub(super) p: &'a mut [f32; LANES],
    /// `(A p)` on entry; the projection correction on return (0 where not clamped).
    pub(super) ap: &'a mut [f32; LANES],
}

/// A chunk's last, partial block padded to [`LANES`] with entries the step leaves unchanged
/// and the stats ignore (free, zero gradient and direction).
struct PaddedBlock {
    f: [f32; LANES],
    g: [f32; LANES],
    p: [f32; LANES],
    ap: [f32; LANES],
}

impl PaddedBlock {
    fn new(m: f32) -> PaddedBlock {
        PaddedBlock {
            f: [m + 1.0; LANES],
            g: [0.0; LANES],
            p: [0.0; LANES],
            ap: [0.0; LANES],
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

/// The step's scalars, splat.
#[derive(Clone, Copy)]
pub(super) struct StepConsts<V> {
    pub(super) alpha: V,
    /// The next direction `p ← φ − β p`, unless `keep_direction`.
    pub(super) beta: V,
    pub(super) keep_direction: bool,
    pub(super) m: V,
}

impl<V: Vector> StepConsts<V> {
    /// Step one block of entries (accumulated in `acc`); returns the mask of those clamped
    /// onto their bound (bit `l` for lane `l`), each with the projection correction `σm − (f −
    /// α p)` left in `ap`. σ is the sign of `f` before and after ([`sigma_times`]).
    #[inline(always)]
    pub(super) fn block(&self, e: Block, acc: &mut Lanes<V>) -> u32 {
        let zero = V::zero();
        let (f0, p, ap) = (V::load(e.f), V::load(e.p), V::load(e.ap));
        let nf = f0 - self.alpha * p;
        let clamp = (sigma_times(nf, f0) - self.m).cmp_lt(V::splat(SNAP)) & p.cmp_ne(zero);
        let bound = self.m.copysign(f0);
        let f = clamp.blend(bound, nf);
        let g = V::load(e.g) - self.alpha * ap;
        acc.add(f, g);
        *e.f = f.store();
        *e.g = g.store();
        if !self.keep_direction {
            *e.p = f
                .abs()
                .cmp_gt(self.m)
                .blend(g - self.beta * p, zero)
                .store();
        }
        *e.ap = clamp.blend(bound - nf, zero).store();
        clamp.move_mask()
    }
}

/// When a solve stops: at a projected gradient of at most `tolerance`, or after `iterations`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Stop {
    pub(super) tolerance: f64,
    pub(super) iterations: usize,
}

/// Solve the QP by MPRGP from `f` (projected onto the constraints first); `f` holds the
/// solution on return. The expansion step is the projected CG step (its projection is sparse,
/// so the gradient is updated column by column), after which the conjugate direction is kept
/// within the new face.
pub(super) fn solve(
    band: &Band,
    fixed: &[f64],
    source: &[f64],
    f: &mut [f64],
    m: f64,
    stop: Stop,
    progress: &dyn Progress,
) -> Result<RoundReport, Cancelled> {
    let Stop {
        tolerance: tol,
        iterations: max_iter,
    } = stop;
    let n = band.n_unknown;
    f.par_iter_mut().enumerate().for_each(|(u, v)| {
        let sg = band.sigma(u);
        if sg * *v < m {
            *v = sg * m;
        }
    });
    let mut st = Mprgp::new(band, fixed, source, f, m);
    let mut rr = RoundReport {
        initial_energy: band.energy(f, fixed, source, &mut st.scratch),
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
        if since_refresh >= REFRESH {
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
            st.chopped_direction();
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
    // The margin as the solver kept it (in single precision).
    let m = f64::from(st.m);
    let Mprgp {
        f: solution,
        mut scratch,
        ..
    } = st;
    f.par_iter_mut()
        .zip(&solution)
        .for_each(|(out, &v)| *out = f64::from(v));
    rr.energy = band.energy(f, fixed, source, &mut scratch);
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
