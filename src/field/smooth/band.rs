//! The smooth field's band: its voxels (unknowns, term voxels, rim), the thin structures' edge
//! terms, the operator's columns found through the region index (the sparse gradient update and
//! the reference of `stencil`, which applies the operator) and the energy. Units as in the
//! parent module.

use super::dots::{chunk_dots, Dots};
use super::region_index::{BlockMap, RegionIndex};
use super::samples::{boundary_edges, BoundaryEdge, EdgeNeighbours};
use super::stencil::{EdgeTerm, Scratch, Stencil};
use crate::field::block_grid::BlockGrid;
use crate::field::blocks::ActiveBlocks;
use crate::field::edit::VoxelBox;
use crate::field::relative_spacing;
use crate::volume::Mask;
use glam::DVec3;
use rayon::prelude::*;

// ---------------------------------------------------------------------------------------------
// The band.

pub(super) const NONE: u32 = u32::MAX;
pub(super) const CHUNK: usize = 4096;

/// The region `U = B ⊕ 2` (6-neighbour dilations of the band). Region indices run over the
/// unknowns `B` first, then the rest of the term voxels `T = B ⊕ 1` (whose Laplacian enters the
/// energy), then the rim `U \ T`, each group in raster order; so `u < n_unknown` is an unknown and
/// `u < n_term` a term voxel.
pub(super) struct Band {
    pub(super) dims: [usize; 3],
    /// Relative spacing (smallest = 1).
    pub(super) s: [f64; 3],
    /// `1/s_a²`.
    pub(super) w: [f64; 3],
    /// `2 Σ w_a`: the centre weight of the Laplacian.
    pub(super) c0: f64,
    /// Voxel index of each region voxel.
    pub(super) voxel: Vec<u32>,
    /// The mask's value at each region voxel.
    pub(super) inside: Vec<bool>,
    /// Voxel index -> region index (NONE outside).
    pub(super) index: RegionIndex,
    pub(super) n_unknown: usize,
    pub(super) n_term: usize,
    /// λ of the edge terms `λ max(thin_a, thin_b) (f_a + f_b)²` of the boundary edges of thin
    /// structures (thinness: see [`thinness`]; the terms are in [`Stencil::edges`]).
    pub(super) lambda: f64,
    /// The operator's layout.
    pub(super) stencil: Stencil,
    /// How thin the structure on each unknown's side of the surface is ([`thinness`]; 0 off
    /// the surface).
    pub(super) thin: Vec<f32>,
    /// Region indices of the fixed ridge voxels (see [`is_ridge`]), ascending.
    pub(super) ridge: Vec<u32>,
    /// The grid edges between inside and outside voxels of the region, where every round
    /// takes its surface samples.
    pub(super) boundary: Vec<BoundaryEdge>,
    /// The boundary edges near each boundary edge (where its sample's neighbours lie).
    pub(super) boundary_neighbours: EdgeNeighbours,
}

impl Band {
    /// The band of `mask` with distance `g`, its unknowns within `free` when given (a local
    /// re-solve: the region voxels beyond it are fixed).
    pub(super) fn new(
        mask: &Mask,
        g: &BlockGrid<f32>,
        half_width: f64,
        lambda: f64,
        blocks: &ActiveBlocks,
        free: Option<&VoxelBox>,
    ) -> Band {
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
        let r = BORDER_CLEARANCE;
        // The region lies within `half_width + 2` voxels of the surface's seeds: only the
        // active blocks are visited.
        assert!(
            blocks.reach >= half_width.ceil() as usize + 2,
            "the band needs active blocks within its half-width + 2 of the surface"
        );
        let runs: Vec<Vec<(usize, usize)>> = (0..ny * nz)
            .into_par_iter()
            .map(|r| blocks.row_runs(r % ny, r / ny))
            .collect();
        // level: 0 unknown, 1 term, 2 rim, 3 not in the region; stored for the active blocks
        // only (every region voxel lies in them).
        let mut level = BlockMap::new(blocks, 3u8);
        // The unknowns, and the ridge voxels the band would hold but keeps fixed.
        let (unknowns, ridge_voxels): (Vec<Vec<u32>>, Vec<Vec<u32>>) = (0..nz)
            .into_par_iter()
            .map(|k| {
                let (mut out, mut ridges) = (Vec::new(), Vec::new());
                for j in 0..ny {
                    for &(start, end) in &runs[j + ny * k] {
                        for i in start..end {
                            let v = i + nx * (j + ny * k);
                            if g.at(i, j, k).abs() as f64 <= half_width
                                && interior(i, j, k, r)
                                && free.is_none_or(|b| b.contains([i, j, k]))
                            {
                                if is_ridge(mask, g, i, j, k) {
                                    ridges.push(v as u32);
                                } else {
                                    out.push(v as u32);
                                }
                            }
                        }
                    }
                }
                (out, ridges)
            })
            .unzip();
        level.set_sorted(&unknowns.concat(), |_| 0);
        for l in 1..=2u8 {
            let level_ref = &level;
            let grow: Vec<Vec<u32>> = (0..nz)
                .into_par_iter()
                .map(|k| {
                    let mut out = Vec::new();
                    for j in 0..ny {
                        for &(start, end) in &runs[j + ny * k] {
                            for i in start..end {
                                if level_ref.at(i, j, k) != 3 {
                                    continue;
                                }
                                let prev =
                                    |a: usize, b: usize, c: usize| level_ref.at(a, b, c) == l - 1;
                                let hit = (i > 0 && prev(i - 1, j, k))
                                    || (i + 1 < nx && prev(i + 1, j, k))
                                    || (j > 0 && prev(i, j - 1, k))
                                    || (j + 1 < ny && prev(i, j + 1, k))
                                    || (k > 0 && prev(i, j, k - 1))
                                    || (k + 1 < nz && prev(i, j, k + 1));
                                if hit {
                                    out.push((i + nx * (j + ny * k)) as u32);
                                }
                            }
                        }
                    }
                    out
                })
                .collect();
            level.set_sorted(&grow.concat(), |_| l);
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
                                (start..end)
                                    .filter(|&i| level.at(i, j, k) == l)
                                    .map(|i| (row + i) as u32),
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
        let mut index = RegionIndex::new(blocks, NONE);
        // Each group is in raster order.
        for group in [0..n_unknown, n_unknown..n_term, n_term..voxel.len()] {
            let start = group.start;
            index.set_sorted(&voxel[group], |p| (start + p) as u32);
        }
        // A ridge voxel with no unknown beside it is not in the region.
        let mut ridge: Vec<u32> = ridge_voxels
            .into_iter()
            .flatten()
            .map(|v| {
                let v = v as usize;
                index.at(v % nx, (v / nx) % ny, v / (nx * ny))
            })
            .filter(|&u| u != NONE)
            .collect();
        ridge.sort_unstable();
        let inside: Vec<bool> = voxel.par_iter().map(|&v| mask.inside[v as usize]).collect();
        let neighbours = |v: usize| neighbours6(&index, dims, v);
        let edges: Vec<u8> = (0..n_unknown)
            .into_par_iter()
            .map(|u| {
                let mut b = 0u8;
                for (k, &w) in neighbours(voxel[u] as usize).iter().enumerate() {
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
            thin[a].max(tb) as f64
        };
        let edge_terms: Vec<EdgeTerm> = (0..n_unknown)
            .into_par_iter()
            .filter(|&u| lambda != 0.0 && edges[u] != 0)
            .filter_map(|u| {
                let nbs = neighbours(voxel[u] as usize);
                let weights: [f64; 6] = std::array::from_fn(|k| {
                    if edges[u] & (1 << k) != 0 {
                        lambda * weight(u, nbs[k] as usize)
                    } else {
                        0.0
                    }
                });
                weights.iter().any(|&w| w != 0.0).then_some(EdgeTerm {
                    compact: u as u32,
                    neighbours: nbs,
                    weights,
                    inside: inside[u],
                })
            })
            .collect();
        let stencil = Stencil::new(dims, &voxel, n_unknown, n_term, w, edge_terms);
        let boundary = boundary_edges(mask, &voxel, &index, dims);
        let boundary_neighbours = EdgeNeighbours::new(&boundary, &index, voxel.len(), dims);
        Band {
            dims,
            s,
            w,
            c0: 2.0 * (w[0] + w[1] + w[2]),
            voxel,
            inside,
            index,
            n_unknown,
            n_term,
            lambda,
            stencil,
            thin,
            ridge,
            boundary,
            boundary_neighbours,
        }
    }

    pub(super) fn len(&self) -> usize {
        self.voxel.len()
    }

    /// Whether voxel `c` lies within [`BORDER_CLEARANCE`] voxels of the grid's border (for a
    /// padded mask: the padding, outside the volume), where no unknown is.
    pub(super) fn near_the_grid_border(&self, c: [usize; 3]) -> bool {
        (0..3).any(|a| c[a] < BORDER_CLEARANCE || c[a] + BORDER_CLEARANCE >= self.dims[a])
    }

    #[inline]
    pub(super) fn sigma(&self, u: usize) -> f64 {
        sigma(self.inside[u])
    }

    #[inline]
    pub(super) fn coords(&self, u: usize) -> [usize; 3] {
        let v = self.voxel[u] as usize;
        let [nx, ny, _] = self.dims;
        [v % nx, (v / nx) % ny, v / (nx * ny)]
    }

    /// Physical position (smallest spacing = 1) of region voxel `u`.
    #[inline]
    pub(super) fn position(&self, u: usize) -> DVec3 {
        let c = self.coords(u);
        DVec3::new(
            c[0] as f64 * self.s[0],
            c[1] as f64 * self.s[1],
            c[2] as f64 * self.s[2],
        )
    }

    /// Write the region's values (`f` on the band, `fixed` elsewhere) into the field, block
    /// by block in parallel (every region voxel lies in one of `out`'s stored blocks).
    pub(super) fn write(&self, f: &[f64], fixed: &[f64], out: &mut BlockGrid<f32>) {
        let nu = self.n_unknown;
        out.map_stored(|v, i, j, k| match self.index.at(i, j, k) {
            NONE => v,
            u if (u as usize) < nu => f[u as usize] as f32,
            u => fixed[u as usize] as f32,
        });
    }

    /// `g += c A e_i` restricted to the band: column `i` of the Hessian, by the two Laplacian
    /// stencils and the edge term (found through the region index): the reference the fast
    /// operator of [`Stencil`] is tested against.
    #[cfg(test)]
    pub(super) fn add_column<T: super::stencil::Real>(&self, i: usize, c: f64, g: &mut [T]) {
        self.column_terms(i, c, |j, v| g[j] = g[j] + T::of(v));
    }

    /// The terms `(j, v)` of `c A e_i` on the band, in a fixed order (the solver's sparse
    /// gradient update adds them later, in the same order: the same sums whatever the thread
    /// count).
    pub(super) fn column_terms(&self, i: usize, c: f64, mut add: impl FnMut(usize, f64)) {
        let (w, c0, nu) = (self.w, self.c0, self.n_unknown);
        // The region voxels around i by their offsets (−2 ..= 2 per axis): the 25 the two
        // stencils reach, each looked up once (an unknown lies 2 voxels clear of the border).
        let q = self.coords(i).map(|c| c as isize);
        let mut near = [UNSEEN; 125];
        let mut region_at = |d: [isize; 3]| -> usize {
            let key = (d[0] + 2 + 5 * (d[1] + 2) + 25 * (d[2] + 2)) as usize;
            if near[key] == UNSEEN {
                near[key] = self.index.at(
                    (q[0] + d[0]) as usize,
                    (q[1] + d[1]) as usize,
                    (q[2] + d[2]) as usize,
                ) as usize;
            }
            near[key]
        };
        // Δ e_i at the term voxels t = i and its neighbours, then Δᵀ of that on the band.
        let mut terms = [(i, [0isize; 3], -c0); 7];
        for (k, step) in STEPS.into_iter().enumerate() {
            terms[k + 1] = (region_at(step), step, w[k / 2]);
        }
        for &(t, at, lt) in &terms {
            if t < nu {
                add(t, c * lt * -c0);
            }
            if t >= self.n_term {
                continue;
            }
            for (k, step) in STEPS.into_iter().enumerate() {
                let j = region_at([at[0] + step[0], at[1] + step[1], at[2] + step[2]]);
                if j < nu {
                    add(j, c * lt * w[k / 2]);
                }
            }
        }
        let edges = &self.stencil.edges;
        if let Ok(e) = edges.binary_search_by_key(&(i as u32), |e| e.compact) {
            let e = &edges[e];
            for k in 0..6 {
                let lw = e.weights[k];
                if lw != 0.0 {
                    let j = e.neighbours[k] as usize;
                    add(i, c * lw);
                    if j < nu {
                        add(j, c * lw);
                    }
                }
            }
        }
    }

    /// A bound on ‖A‖: (2 c0)² for Δ² (Gershgorin on Δ, squared) plus 12 λ for the edge term.
    pub(super) fn norm_bound(&self) -> f64 {
        (2.0 * self.c0).powi(2) + 12.0 * self.lambda
    }

    /// `g = A f − b − c`: the gradient of ½E at the unknowns `f` with the fixed values
    /// `fixed` and the source `c` (one entry per unknown, or empty: none; see
    /// [`super::target`]). `sc.x` is left zero off the unknowns again, so the same scratch
    /// serves [`Band::apply`].
    pub(super) fn gradient(
        &self,
        f: &[f64],
        fixed: &[f64],
        source: &[f64],
        g: &mut [f64],
        sc: &mut Scratch<f64>,
    ) {
        self.stencil
            .gather_full(f, fixed, self.n_unknown, &mut sc.x);
        self.stencil.laplacian(&sc.x, &mut sc.q);
        self.stencil.laplacian_t(&sc.q, &sc.x, g, |_, _| ());
        self.stencil.clear_fixed(self.n_unknown, &mut sc.x);
        if !source.is_empty() {
            g.par_iter_mut()
                .zip(source)
                .with_min_len(CHUNK)
                .for_each(|(g, c)| *g -= c);
        }
    }

    /// `y = A p` for a direction `p` on the unknowns, with `(pᵀy, gᵀp, (gᵀy)_free,
    /// (yᵀy)_free)`. `sc` holds directions only (zero off the unknowns).
    pub(super) fn apply(
        &self,
        p: &[f32],
        y: &mut [f32],
        sc: &mut Scratch<f32>,
        dots: &Dots,
    ) -> [f64; 4] {
        self.stencil.scatter(p, &mut sc.x);
        self.stencil.laplacian(&sc.x, &mut sc.q);
        let parts = self
            .stencil
            .laplacian_t(&sc.q, &sc.x, y, |y, base| chunk_dots(y, base, p, dots));
        // In chunk order: the same sums whatever the thread count.
        parts
            .iter()
            .fold([0.0; 4], |a, b| std::array::from_fn(|k| a[k] + b[k]))
    }

    /// Energy `Σ_T (Δf)² + λ Σ_edges (f_a + f_b)² − 2 cᵀf` (`c`: the source, as in
    /// [`Band::gradient`]), in `sc` (left zero off the unknowns, as [`Band::gradient`] leaves
    /// it).
    pub(super) fn energy(
        &self,
        f: &[f64],
        fixed: &[f64],
        source: &[f64],
        sc: &mut Scratch<f64>,
    ) -> f64 {
        self.stencil
            .gather_full(f, fixed, self.n_unknown, &mut sc.x);
        self.stencil.laplacian(&sc.x, &mut sc.q);
        let e = self.stencil.energy(&sc.x, &sc.q);
        self.stencil.clear_fixed(self.n_unknown, &mut sc.x);
        // In chunk order: the same sum whatever the thread count.
        let work: Vec<f64> = source
            .par_chunks(CHUNK)
            .zip(f.par_chunks(CHUNK))
            .map(|(c, f)| c.iter().zip(f).map(|(c, f)| c * f).sum())
            .collect();
        e - 2.0 * work.iter().sum::<f64>()
    }
}

/// Unknowns stay this many voxels clear of the grid border (the operator's stencil reaches two
/// voxels beyond them).
pub(super) const BORDER_CLEARANCE: usize = 2;

/// ±1: the sign σ of the constraint `σf ≥ m` of a voxel (−1 inside).
#[inline(always)]
pub(super) fn sigma(inside: bool) -> f64 {
    if inside {
        -1.0
    } else {
        1.0
    }
}

/// The offsets of the six neighbours (−x, +x, −y, +y, −z, +z), in the order of [`neighbours6`].
const STEPS: [[isize; 3]; 6] = [
    [-1, 0, 0],
    [1, 0, 0],
    [0, -1, 0],
    [0, 1, 0],
    [0, 0, -1],
    [0, 0, 1],
];

/// Not looked up yet (no region index is this large).
const UNSEEN: usize = usize::MAX;

/// Region indices of the 6 neighbours (−x, +x, −y, +y, −z, +z) of voxel `v`, a term voxel (all in
/// the region; term voxels are at least one voxel from the grid border).
fn neighbours6(index: &RegionIndex, dims: [usize; 3], v: usize) -> [u32; 6] {
    let [nx, ny, _] = dims;
    let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
    // By coordinates: two divisions for the six, not two for each.
    [
        index.at(i - 1, j, k),
        index.at(i + 1, j, k),
        index.at(i, j - 1, k),
        index.at(i, j + 1, k),
        index.at(i, j, k - 1),
        index.at(i, j, k + 1),
    ]
}

/// How thin the structure on voxel `v`'s side of the surface is, in [0, 1]: from the deepest
/// same-side voxel (|g|) in its 5×5×5 neighbourhood: 1 up to [`THIN_DEPTH`], 0 from
/// [`THICK_DEPTH`] on, linear between. A boundary voxel of anything thicker than about two
/// voxels has a neighbour of depth ≥ 1.5 on its side; one of a one-voxel plate, of a rod of
/// radius ≈ 1 or of a one-voxel gap has none.
pub(super) fn thinness(mask: &Mask, g: &BlockGrid<f32>, v: usize) -> f64 {
    let [nx, ny, nz] = mask.dims;
    let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
    let me = mask.inside[v];
    let mut deepest: f64 = 0.0;
    for c in k.saturating_sub(2)..(k + 3).min(nz) {
        for b in j.saturating_sub(2)..(j + 3).min(ny) {
            for a in i.saturating_sub(2)..(i + 3).min(nx) {
                let w = a + nx * (b + ny * c);
                if mask.inside[w] == me {
                    deepest = deepest.max(g.at(a, b, c).abs() as f64);
                    if deepest >= THICK_DEPTH {
                        // Thick: the answer is 0 whatever the rest holds.
                        return 0.0;
                    }
                }
            }
        }
    }
    ((THICK_DEPTH - deepest) / (THICK_DEPTH - THIN_DEPTH)).clamp(0.0, 1.0)
}

/// Depth (voxels) from which a local maximum of the depth is kept fixed (see [`is_ridge`]).
const RIDGE_DEPTH: f64 = 1.5;

/// Is interior voxel (i, j, k) on the ridge of its side: at least [`RIDGE_DEPTH`] deep and no
/// 26-neighbour on its side deeper? In a structure thinner than the band (a tube of radius
/// 2–3) the band would otherwise hold the whole inside, with nothing fixed there but the
/// signs, and the least-curvature field would hug the inside voxel centres; fixed like the rim,
/// at the distance to the surface samples, the ridge anchors the inside as the rim does in
/// thicker shapes.
fn is_ridge(mask: &Mask, g: &BlockGrid<f32>, i: usize, j: usize, k: usize) -> bool {
    let [nx, ny, _] = mask.dims;
    let v = i + nx * (j + ny * k);
    let depth = g.at(i, j, k).abs();
    if (depth as f64) < RIDGE_DEPTH {
        return false;
    }
    let me = mask.inside[v];
    for c in k - 1..=k + 1 {
        for b in j - 1..=j + 1 {
            for a in i - 1..=i + 1 {
                let w = a + nx * (b + ny * c);
                if w != v && mask.inside[w] == me && g.at(a, b, c).abs() > depth {
                    return false;
                }
            }
        }
    }
    true
}

/// Depth (voxels) up to which a structure counts as thin.
pub(super) const THIN_DEPTH: f64 = 1.0;
/// Depth from which it counts as thick.
pub(super) const THICK_DEPTH: f64 = 1.5;
