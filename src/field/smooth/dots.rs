//! The products the solver takes with the operator's image `y = A p` while each chunk of `y`
//! is still in the cache (`Stencil::laplacian_t`'s `per_chunk`): `pᵀy`, `gᵀp` and, over the free
//! entries, `gᵀy` and `yᵀy`, in SIMD lanes with `lanes`' fixed-order sums.

use super::lanes::{padded, WideSum, LANES, SUM_RUN};
use super::vector::{self, Kernel, Vector};

/// What the operator's products need of the solver's state (see [`Band::apply`]).
pub(super) struct Dots<'a> {
    pub(super) g: &'a [f32],
    /// The unknowns, with the mask's sign (`lanes::sigma_times`).
    pub(super) f: &'a [f32],
    pub(super) m: f32,
}

/// `(pᵀy, gᵀp, (gᵀy)_free, (yᵀy)_free)` over one chunk of the unknowns (`y`, from index
/// `base`), the last two over the free entries (slack `σf − m > 0`) only: in SIMD lanes, summed
/// in single precision over runs of [`SUM_RUN`] blocks and in double precision across them.
pub(super) fn chunk_dots(y: &[f32], base: usize, p: &[f32], d: &Dots) -> [f64; 4] {
    let len = y.len();
    vector::run(ChunkDots {
        y,
        p: &p[base..base + len],
        g: &d.g[base..base + len],
        f: &d.f[base..base + len],
        m: d.m,
    })
}

/// [`chunk_dots`]' vectors, from the chunk's first entry.
pub(super) struct ChunkDots<'a> {
    pub(super) y: &'a [f32],
    pub(super) p: &'a [f32],
    pub(super) g: &'a [f32],
    pub(super) f: &'a [f32],
    pub(super) m: f32,
}

impl Kernel for ChunkDots<'_> {
    type Output = [f64; 4];
    #[inline(always)]
    fn run<V: Vector>(self) -> [f64; 4] {
        let mut r = DotLanes::<V>::new(self.m);
        let (yq, yt) = self.y.as_chunks::<LANES>();
        let (pq, pt) = self.p.as_chunks::<LANES>();
        let (gq, gt) = self.g.as_chunks::<LANES>();
        let (fq, ft) = self.f.as_chunks::<LANES>();
        for (((y8, p8), g8), f8) in yq.iter().zip(pq).zip(gq).zip(fq) {
            r.add(V::load(y8), V::load(p8), V::load(g8), V::load(f8));
        }
        // The tail padded with zeros, which add nothing.
        r.add(
            padded(yt, 0.0),
            padded(pt, 0.0),
            padded(gt, 0.0),
            padded(ft, 0.0),
        );
        r.flush();
        [r.py, r.gp, r.gy, r.yy].map(|s| s.total())
    }
}

/// The sums of [`chunk_dots`].
struct DotLanes<V> {
    run: [V; 4],
    blocks: usize,
    py: WideSum,
    gp: WideSum,
    gy: WideSum,
    yy: WideSum,
    m: V,
}

impl<V: Vector> DotLanes<V> {
    #[inline(always)]
    fn new(m: f32) -> DotLanes<V> {
        DotLanes {
            run: [V::zero(); 4],
            blocks: 0,
            py: WideSum::default(),
            gp: WideSum::default(),
            gy: WideSum::default(),
            yy: WideSum::default(),
            m: V::splat(m),
        }
    }

    #[inline(always)]
    fn add(&mut self, y: V, p: V, g: V, f: V) {
        let free = f.abs().cmp_gt(self.m);
        let zero = V::zero();
        let [py, gp, gy, yy] = self.run;
        self.run = [
            py + p * y,
            gp + g * p,
            gy + free.blend(g * y, zero),
            yy + free.blend(y * y, zero),
        ];
        self.blocks += 1;
        if self.blocks == SUM_RUN {
            self.flush();
        }
    }

    #[inline(always)]
    fn flush(&mut self) {
        self.py.add(self.run[0]);
        self.gp.add(self.run[1]);
        self.gy.add(self.run[2]);
        self.yy.add(self.run[3]);
        (self.run, self.blocks) = ([V::zero(); 4], 0);
    }
}
