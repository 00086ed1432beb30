//! The smooth solver's SIMD vector of [`LANES`] single-precision lanes, as a trait its kernels
//! are written once against, and the dispatch that runs them on the widest one this CPU has.
//!
//! Why two: `wide::f32x8` picks its instructions when the crate is compiled, so a portable build
//! (the default x86-64 target: SSE2) runs every 8-lane operation as two 4-lane ones. On a CPU
//! with AVX the same kernels on 256-bit registers take 0.49 against 0.83 ms for the step and
//! about half the time for the products and the stats (bunny_256; BENCHMARKS.md, session 27). [`Avx`]
//! is that vector, entered only through [`run`] after the CPU was checked, so a build stays
//! portable. Both give the same bits: the operations are the same IEEE lane-wise ones (no
//! fused multiply-adds), with the portable vector's semantics for NaN in comparisons and min /
//! max (tested on special values).

use super::lanes::LANES;
use std::ops::{Add, BitAnd, BitOr, Mul, Not, Sub};

/// [`LANES`] lanes of `f32` (masks: all bits set or clear per lane).
pub(super) trait Vector:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + BitAnd<Output = Self>
    + BitOr<Output = Self>
    + Not<Output = Self>
{
    fn splat(v: f32) -> Self;
    fn load(a: &[f32; LANES]) -> Self;
    fn store(self) -> [f32; LANES];
    fn abs(self) -> Self;
    fn cmp_gt(self, rhs: Self) -> Self;
    fn cmp_lt(self, rhs: Self) -> Self;
    fn cmp_ne(self, rhs: Self) -> Self;
    /// Per lane: `t` where the mask `self` is set, else `f`.
    fn blend(self, t: Self, f: Self) -> Self;
    fn max(self, rhs: Self) -> Self;
    fn min(self, rhs: Self) -> Self;
    /// `self` with its sign flipped where `signs` is negative.
    fn flip_signs(self, signs: Self) -> Self;
    /// The magnitude of `self` with the sign of `sign`.
    fn copysign(self, sign: Self) -> Self;
    /// Bit `l` set where lane `l`'s sign bit is.
    fn move_mask(self) -> u32;

    #[inline(always)]
    fn zero() -> Self {
        Self::splat(0.0)
    }
}

/// A kernel written against [`Vector`]; [`run`] calls it with the widest vector available.
pub(super) trait Kernel {
    type Output;
    fn run<V: Vector>(self) -> Self::Output;
}

/// Run `k` on [`Avx`] where this CPU has it, else on the portable `wide::f32x8`.
#[inline]
pub(super) fn run<K: Kernel>(k: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    if avx_available() && !tests::portable_forced() {
        // SAFETY: the CPU has AVX (checked at run time).
        return unsafe { run_avx(k) };
    }
    k.run::<wide::f32x8>()
}

/// Whether [`run`] takes the AVX kernels: the CPU has AVX, unless `TRICAST_NO_AVX` is set
/// (read once; the tests compare both paths).
#[cfg(target_arch = "x86_64")]
pub(super) fn avx_available() -> bool {
    use std::sync::OnceLock;
    static AVX: OnceLock<bool> = OnceLock::new();
    *AVX.get_or_init(|| {
        std::env::var_os("TRICAST_NO_AVX").is_none() && std::arch::is_x86_feature_detected!("avx")
    })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn run_avx<K: Kernel>(k: K) -> K::Output {
    k.run::<Avx>()
}

impl Vector for wide::f32x8 {
    #[inline(always)]
    fn splat(v: f32) -> Self {
        wide::f32x8::splat(v)
    }
    #[inline(always)]
    fn load(a: &[f32; LANES]) -> Self {
        wide::f32x8::from(*a)
    }
    #[inline(always)]
    fn store(self) -> [f32; LANES] {
        self.into()
    }
    #[inline(always)]
    fn abs(self) -> Self {
        wide::f32x8::abs(self)
    }
    #[inline(always)]
    fn cmp_gt(self, rhs: Self) -> Self {
        wide::CmpGt::cmp_gt(self, rhs)
    }
    #[inline(always)]
    fn cmp_lt(self, rhs: Self) -> Self {
        wide::CmpLt::cmp_lt(self, rhs)
    }
    #[inline(always)]
    fn cmp_ne(self, rhs: Self) -> Self {
        wide::CmpNe::cmp_ne(self, rhs)
    }
    #[inline(always)]
    fn blend(self, t: Self, f: Self) -> Self {
        wide::f32x8::blend(self, t, f)
    }
    #[inline(always)]
    fn max(self, rhs: Self) -> Self {
        wide::f32x8::max(self, rhs)
    }
    #[inline(always)]
    fn min(self, rhs: Self) -> Self {
        wide::f32x8::min(self, rhs)
    }
    #[inline(always)]
    fn flip_signs(self, signs: Self) -> Self {
        wide::f32x8::flip_signs(self, signs)
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        wide::f32x8::copysign(self, sign)
    }
    #[inline(always)]
    fn move_mask(self) -> u32 {
        wide::f32x8::move_mask(self) as u32
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx::Avx;

#[cfg(target_arch = "x86_64")]
mod avx {
    //! Every intrinsic here needs AVX: an [`Avx`] exists only inside [`super::run_avx`],
    //! which [`super::run`] enters after checking the CPU, so each `unsafe` block below relies
    //! on that check (SAFETY for all of them).
    use super::{Vector, LANES};
    use std::arch::x86_64::*;
    use std::ops::{Add, BitAnd, BitOr, Mul, Not, Sub};

    #[derive(Clone, Copy)]
    pub(in crate::field::smooth) struct Avx(__m256);

    macro_rules! binary {
        ($trait:ident, $method:ident, $intrinsic:ident) => {
            impl $trait for Avx {
                type Output = Avx;
                #[inline(always)]
                fn $method(self, rhs: Avx) -> Avx {
                    Avx(unsafe { $intrinsic(self.0, rhs.0) })
                }
            }
        };
    }
    binary!(Add, add, _mm256_add_ps);
    binary!(Sub, sub, _mm256_sub_ps);
    binary!(Mul, mul, _mm256_mul_ps);
    binary!(BitAnd, bitand, _mm256_and_ps);
    binary!(BitOr, bitor, _mm256_or_ps);

    impl Not for Avx {
        type Output = Avx;
        #[inline(always)]
        fn not(self) -> Avx {
            unsafe {
                let ones = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
                Avx(_mm256_xor_ps(self.0, ones))
            }
        }
    }

    impl Avx {
        #[inline(always)]
        fn bits(b: u32) -> Avx {
            Avx::splat(f32::from_bits(b))
        }
        #[inline(always)]
        fn is_nan(self) -> Avx {
            Avx(unsafe { _mm256_cmp_ps::<_CMP_UNORD_Q>(self.0, self.0) })
        }
    }

    impl Vector for Avx {
        #[inline(always)]
        fn splat(v: f32) -> Avx {
            Avx(unsafe { _mm256_set1_ps(v) })
        }
        #[inline(always)]
        fn load(a: &[f32; LANES]) -> Avx {
            Avx(unsafe { _mm256_loadu_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn store(self) -> [f32; LANES] {
            let mut out = [0.0; LANES];
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), self.0) };
            out
        }
        #[inline(always)]
        fn abs(self) -> Avx {
            self & Avx::bits(i32::MAX as u32)
        }
        #[inline(always)]
        fn cmp_gt(self, rhs: Avx) -> Avx {
            Avx(unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(self.0, rhs.0) })
        }
        #[inline(always)]
        fn cmp_lt(self, rhs: Avx) -> Avx {
            Avx(unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(self.0, rhs.0) })
        }
        #[inline(always)]
        fn cmp_ne(self, rhs: Avx) -> Avx {
            // Unordered, as SSE's `cmpneq` that the portable vector uses: true where a lane
            // is NaN.
            Avx(unsafe { _mm256_cmp_ps::<_CMP_NEQ_UQ>(self.0, rhs.0) })
        }
        #[inline(always)]
        fn blend(self, t: Avx, f: Avx) -> Avx {
            Avx(unsafe { _mm256_blendv_ps(f.0, t.0, self.0) })
        }
        #[inline(always)]
        fn max(self, rhs: Avx) -> Avx {
            // As `wide`: where `rhs` is NaN, `self`.
            rhs.is_nan()
                .blend(self, Avx(unsafe { _mm256_max_ps(self.0, rhs.0) }))
        }
        #[inline(always)]
        fn min(self, rhs: Avx) -> Avx {
            rhs.is_nan()
                .blend(self, Avx(unsafe { _mm256_min_ps(self.0, rhs.0) }))
        }
        #[inline(always)]
        fn flip_signs(self, signs: Avx) -> Avx {
            Avx(unsafe { _mm256_xor_ps(self.0, (signs & Avx::splat(-0.0)).0) })
        }
        #[inline(always)]
        fn copysign(self, sign: Avx) -> Avx {
            (self & Avx::bits(u32::MAX >> 1)) | (sign & Avx::splat(-0.0))
        }
        #[inline(always)]
        fn move_mask(self) -> u32 {
            unsafe { _mm256_movemask_ps(self.0) as u32 }
        }
    }
}

#[cfg(not(test))]
mod tests {
    #[inline(always)]
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(super) fn portable_forced() -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    //! The AVX kernels against the portable ones, bit for bit (where this CPU has AVX; where
    //! it has not, both runs take the portable path and the comparison says so).
    use super::super::dots::ChunkDots;
    use super::super::mprgp::{ChunkDirection, ChunkStats, ChunkStep, DirectionRule, StepScalars};
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// While set, [`run`] takes the portable kernels on every thread. Tests running meanwhile
    /// cannot tell: both paths give the same bits.
    static PORTABLE_ONLY: AtomicBool = AtomicBool::new(false);

    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(super) fn portable_forced() -> bool {
        PORTABLE_ONLY.load(Ordering::Relaxed)
    }

    #[test]
    fn the_smooth_field_is_the_same_on_both_paths() {
        use crate::field::{Field, FieldKind};
        use crate::volume::Mask;
        use glam::{DMat4, DVec3};
        note_the_path();
        let mask = Mask::from_fn([34, 30, 28], DMat4::IDENTITY, |i, j, k| {
            let p = DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(16.3, 14.6, 13.2);
            (p / DVec3::new(11.0, 8.5, 7.0)).length() < 1.0
        });
        let kind = FieldKind::Smooth {
            margin: super::super::DEFAULT_MARGIN,
        };
        let widest = Field::from_mask(&mask, kind).values.to_dense();
        PORTABLE_ONLY.store(true, Ordering::Relaxed);
        let portable = Field::from_mask(&mask, kind).values.to_dense();
        PORTABLE_ONLY.store(false, Ordering::Relaxed);
        assert!(widest.iter().any(|v| v.abs() < 0.5), "a surface");
        assert_eq!(bits(&widest), bits(&portable));
    }

    fn portable<K: Kernel>(k: K) -> K::Output {
        k.run::<wide::f32x8>()
    }

    fn note_the_path() {
        #[cfg(target_arch = "x86_64")]
        if avx_available() {
            return;
        }
        eprintln!("no AVX here: both runs took the portable kernels");
    }

    /// Values in the solver's range, with the cases its selects tell apart: entries at their
    /// bound ±m, zero directions, signed zeros, and a tail past the last full block.
    fn values(seed: u32, n: usize, m: f32) -> Vec<f32> {
        let mut x = seed;
        (0..n)
            .map(|i| {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let r = (x >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0;
                match i % 11 {
                    0 => m.copysign(r),
                    1 => 0.0,
                    2 => -0.0,
                    _ => r * 3.0,
                }
            })
            .collect()
    }

    const N: usize = 4 * LANES * 40 + 5;
    const M: f32 = 0.05;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn the_widest_vector_gives_the_portable_bits() {
        note_the_path();
        let specials = [
            0.0,
            -0.0,
            1.5,
            -2.25,
            f32::MIN_POSITIVE / 4.0,
            f32::INFINITY,
            f32::NAN,
        ];
        let lanes = |a: usize| -> [f32; LANES] { std::array::from_fn(|l| specials[(a + l) % 7]) };
        struct Ops([f32; LANES], [f32; LANES]);
        impl Kernel for Ops {
            type Output = Vec<u32>;
            fn run<V: Vector>(self) -> Vec<u32> {
                let (a, b) = (V::load(&self.0), V::load(&self.1));
                let mask = a.cmp_gt(b);
                let results = [
                    a + b,
                    a - b,
                    a * b,
                    a & b,
                    a | b,
                    !a,
                    a.abs(),
                    mask,
                    a.cmp_lt(b),
                    a.cmp_ne(b),
                    mask.blend(a, b),
                    a.max(b),
                    a.min(b),
                    a.flip_signs(b),
                    a.copysign(b),
                    V::splat(3.5),
                    V::zero(),
                ];
                let mut out: Vec<u32> = results
                    .iter()
                    .flat_map(|v| v.store().map(f32::to_bits))
                    .collect();
                out.push(mask.move_mask());
                out
            }
        }
        for shift in 0..7 {
            let (a, b) = (lanes(shift), lanes(shift + 3));
            assert_eq!(run(Ops(a, b)), portable(Ops(a, b)), "lanes from {shift}");
        }
    }

    #[test]
    fn the_solver_kernels_give_the_portable_bits() {
        note_the_path();
        let (f0, g0, p0, ap0) = (
            values(1, N, M),
            values(2, N, M),
            values(3, N, M),
            values(4, N, M),
        );
        // The step, with and without the next direction.
        for beta in [Some(0.3f32), None] {
            let scalars = StepScalars {
                alpha: 0.7,
                beta: beta.unwrap_or(0.0),
                keep_direction: beta.is_none(),
                m: M,
                inv_abar: 1.3,
            };
            let mut a = [f0.clone(), g0.clone(), p0.clone(), ap0.clone()];
            let mut b = a.clone();
            let step = |v: &mut [Vec<f32>; 4], widest: bool| {
                let [f, g, p, ap] = v;
                let k = ChunkStep {
                    scalars,
                    base: 100,
                    f,
                    g,
                    p,
                    ap,
                };
                if widest {
                    run(k)
                } else {
                    portable(k)
                }
            };
            let (sa, sb) = (step(&mut a, true), step(&mut b, false));
            assert_eq!(sa.0, sb.0);
            assert_eq!(sa.1, sb.1);
            assert!(!sa.1.is_empty(), "some entries clamp");
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(bits(x), bits(y));
            }
        }
        let stats = |widest: bool| {
            let k = ChunkStats {
                f: &f0,
                g: &g0,
                m: M,
                inv_abar: 1.3,
            };
            if widest {
                run(k)
            } else {
                portable(k)
            }
        };
        assert_eq!(stats(true), stats(false));
        for rule in [
            DirectionRule::Conjugate { m: M, beta: 0.4 },
            DirectionRule::Chopped { m: M },
        ] {
            let (mut pa, mut pb) = (p0.clone(), p0.clone());
            run(ChunkDirection {
                rule,
                p: &mut pa,
                f: &f0,
                g: &g0,
            });
            portable(ChunkDirection {
                rule,
                p: &mut pb,
                f: &f0,
                g: &g0,
            });
            assert_eq!(bits(&pa), bits(&pb));
        }
        let dots = |widest: bool| {
            let k = ChunkDots {
                y: &ap0,
                p: &p0,
                g: &g0,
                f: &f0,
                m: M,
            };
            if widest {
                run(k)
            } else {
                portable(k)
            }
        };
        assert_eq!(dots(true).map(f64::to_bits), dots(false).map(f64::to_bits));
    }
}
