//! The smooth solver's SIMD lanes: blocks of [`LANES`] unknowns as a [`Vector`] (`wide`'s
//! portable SIMD, or AVX where the CPU has it: `vector`), the sums over them (single precision
//! within a run of [`SUM_RUN`] blocks, double precision across, in a fixed order: the same
//! whatever the thread count), and the solver's stats accumulated that way. Written on SIMD
//! vectors because the compiler left the same loops on arrays mostly scalar (the selects, the
//! mixed precisions; BENCHMARKS.md, session 25).

use super::vector::Vector;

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

/// Entries the step and the stats handle together: one SIMD vector ([`Vector`]).
pub(super) const LANES: usize = 8;

/// Blocks of [`LANES`] entries summed in single precision before the sums are added into
/// double precision lanes: long enough to keep the loops in SIMD registers, short enough
/// that the single-precision sums lose nothing the solver steers by.
pub(super) const SUM_RUN: usize = 32;

/// Per-lane sums in double precision, fed by single-precision runs (see [`SUM_RUN`]); lanes
/// and runs in a fixed order, so the result does not depend on the thread count.
#[derive(Clone, Copy, Default)]
pub(super) struct WideSum {
    lanes: [f64; LANES],
}

impl WideSum {
    #[inline(always)]
    pub(super) fn add<V: Vector>(&mut self, run: V) {
        let r = run.store();
        for (lane, v) in self.lanes.iter_mut().zip(r) {
            *lane += f64::from(v);
        }
    }

    pub(super) fn total(&self) -> f64 {
        lane_sum(&self.lanes)
    }
}

/// [`Stats`] accumulated over blocks of [`LANES`] entries.
#[derive(Clone, Copy)]
pub(super) struct Lanes<V> {
    projected: V,
    chopped: V,
    reduced: V,
    chopped_sum: WideSum,
    reduced_sum: WideSum,
    blocks: usize,
    m: V,
    inv_abar: V,
}

impl<V: Vector> Lanes<V> {
    #[inline(always)]
    pub(super) fn new(m: f32, inv_abar: f32) -> Lanes<V> {
        Lanes {
            projected: V::zero(),
            chopped: V::zero(),
            reduced: V::zero(),
            chopped_sum: WideSum::default(),
            reduced_sum: WideSum::default(),
            blocks: 0,
            m: V::splat(m),
            inv_abar: V::splat(inv_abar),
        }
    }

    /// Add one block of entries: values `f` (their signs are σ: see [`sigma_times`]),
    /// gradients `g`.
    #[inline(always)]
    pub(super) fn add(&mut self, f: V, g: V) {
        // Masks and blends, no branches: whether an entry is free or chopped follows the
        // surface, which the branch predictor cannot.
        let zero = V::zero();
        let slack = f.abs() - self.m;
        let gz = sigma_times(g, f);
        let free = slack.cmp_gt(zero);
        let chopped = !free & gz.cmp_lt(zero);
        self.projected = self.projected.max((free | chopped).blend(g.abs(), zero));
        let gm = gz.min(slack * self.inv_abar);
        self.chopped = self.chopped + chopped.blend(g * g, zero);
        self.reduced = self.reduced + free.blend(gz * gm, zero);
        self.blocks += 1;
        if self.blocks == SUM_RUN {
            self.flush();
        }
    }

    #[inline(always)]
    fn flush(&mut self) {
        self.chopped_sum.add(self.chopped);
        self.reduced_sum.add(self.reduced);
        (self.chopped, self.reduced, self.blocks) = (V::zero(), V::zero(), 0);
    }

    /// Add the entries of a block's tail (fewer than [`LANES`]).
    #[inline(always)]
    pub(super) fn add_tail(&mut self, f: &[f32], g: &[f32]) {
        // Padding: free entries with a zero gradient, which add nothing.
        let m = self.m.store();
        self.add(padded(f, m[0] + 1.0), padded(g, 0.0));
    }

    #[inline(always)]
    pub(super) fn total(mut self) -> Stats {
        self.flush();
        let projected = self.projected.store();
        Stats {
            projected_gradient: projected.iter().fold(0.0, |a: f64, &b| a.max(f64::from(b))),
            chopped_sq: self.chopped_sum.total(),
            reduced_free: self.reduced_sum.total(),
        }
    }
}

/// `σ x` for entries whose values are `f`: the solver's iterates keep the mask's sign (`σf ≥
/// m ≥ 0`, a zero signed as σ), so σ is the sign bit of `f` and needs no vector of its own
/// (a fifth of the bytes the step reads).
#[inline(always)]
pub(super) fn sigma_times<V: Vector>(x: V, f: V) -> V {
    x.flip_signs(f)
}

/// `v` (at most [`LANES`] entries) padded with `fill`.
#[inline(always)]
pub(super) fn padded<V: Vector>(v: &[f32], fill: f32) -> V {
    let mut b = [fill; LANES];
    b[..v.len()].copy_from_slice(v);
    V::load(&b)
}

/// The lanes' sum in a fixed order (pairwise).
fn lane_sum(v: &[f64; LANES]) -> f64 {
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
