//! Triangle meshes of a field's zero set, for export (`tricast mesh`): surface nets on the
//! field's grid — one vertex per cell whose eight corners do not share one sign (the renderers'
//! candidate cells), one quad per grid edge whose ends differ in sign, split along its shorter
//! diagonal — with every vertex then moved onto the zero set of the tricubic interpolant the
//! renderers draw (Newton steps along its gradient), and its normal the unit gradient there.
//!
//! The quads close up because every sign change of an edge gets one: the mesh is watertight.
//! Positions are world coordinates of the field's affine; normals point outwards (outside is
//! `f > 0`); triangles turn counter-clockwise seen from outside. Hand-written: surface nets are a
//! few dozen lines, and the projection onto this interpolant is what no mesh crate does.

mod clipped;
mod decimate;
mod labels;
mod source;
mod write;

pub use decimate::{DecimateTo, Decimation, DEFAULT_MAX_ERROR_VOXELS};
pub use labels::{check_label_meshes_fit, label_meshes, LabelMesh};
pub use source::{
    MeshError, MeshOptions, MeshSource, SourceMesh, EACH_LABEL_NOT_CLIPPED,
    EACH_LABEL_NOT_DECIMATED,
};
pub use write::{label_mesh_path, write_mesh, MeshFormat};

use crate::field::candidates::candidate_cells;
use crate::field::{cell_tensor, Field};
use crate::interp::HermiteTensor;
use glam::DVec3;
use rayon::prelude::*;
use std::collections::HashMap;

/// Newton steps of the projection onto the zero set, and how close is close enough (field
/// units: voxels of the smallest spacing).
const PROJECTION_STEPS: usize = 12;
const PROJECTION_TOLERANCE: f64 = 1e-9;
/// A vertex moves at most this far (voxels) from where surface nets put it.
const MAX_MOVE: f64 = 1.0;
/// Times each triangle is split in four by default ([`Mesh::refined`]): the CLI's, the viewer's.
pub const DEFAULT_REFINE: u32 = 1;

/// A triangle mesh in world coordinates with a unit normal per vertex.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<DVec3>,
    pub normals: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
}

/// Where the field is inside (the sign rule of `Field::is_candidate_cell`).
#[inline]
fn inside(f: f64) -> bool {
    f <= 0.0
}

/// Mean of the crossings of the cell's twelve edges (linear in the corner values), in field
/// index coordinates.
fn surface_nets_point(field: &Field, c: [usize; 3]) -> DVec3 {
    let corner = |n: usize| field.get(c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + (n >> 2));
    let values: [f64; 8] = std::array::from_fn(corner);
    let offset = |n: usize| DVec3::new((n & 1) as f64, ((n >> 1) & 1) as f64, (n >> 2) as f64);
    let mut sum = DVec3::ZERO;
    let mut count = 0.0f64;
    for a in 0..8 {
        for axis in 0..3 {
            let b = a | (1 << axis);
            if b == a {
                continue;
            }
            let (fa, fb) = (values[a], values[b]);
            if inside(fa) != inside(fb) {
                let t = (fa / (fa - fb)).clamp(0.0, 1.0);
                sum += offset(a).lerp(offset(b), t);
                count += 1.0;
            }
        }
    }
    let base = DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64);
    base + sum / count.max(1.0)
}

/// How many cells' tensors a projecting thread keeps: a 4×4×4 neighbourhood of cells, each in
/// the slot of the low two bits of its coordinates (consecutive points of a mesh lie in the
/// same few cells, so most projections find theirs made).
const CACHE_SIDE: usize = 4;

/// The [`HermiteTensor`]s of the cells a thread projected in last, by field (an id the caller
/// gives: two fields' cells are in use at once between two labels, `labels`) and cell.
struct CellCache {
    cells: Vec<(u16, [usize; 3])>,
    tensors: Vec<HermiteTensor>,
}

impl CellCache {
    fn new() -> CellCache {
        // A neighbourhood of cells for each of two fields (by the id's parity).
        let n = 2 * CACHE_SIDE * CACHE_SIDE * CACHE_SIDE;
        CellCache {
            cells: vec![(u16::MAX, [usize::MAX; 3]); n],
            tensors: vec![HermiteTensor::new(&[[0.0; 8]; 8]); n],
        }
    }

    /// The value and gradient (field index space) of `field`, of id `id`, at index point `p`.
    fn value_gradient(&mut self, id: u16, field: &Field, p: DVec3) -> (f64, DVec3) {
        let (cell, local) = field.locate(p);
        let m = CACHE_SIDE - 1;
        let parity = usize::from(id & 1);
        let slot = (cell[0] & m)
            + CACHE_SIDE * ((cell[1] & m) + CACHE_SIDE * ((cell[2] & m) + CACHE_SIDE * parity));
        if self.cells[slot] != (id, cell) {
            self.cells[slot] = (id, cell);
            self.tensors[slot] = cell_tensor(field, cell[0], cell[1], cell[2]);
        }
        self.tensors[slot].value_gradient(local)
    }
}

/// Newton steps from `start` onto the zero set of the function `eval` gives the value and
/// gradient of (each point at most [`MAX_MOVE`] from the start); the point and the gradient
/// there.
fn newton(start: DVec3, mut eval: impl FnMut(DVec3) -> (f64, DVec3)) -> (DVec3, DVec3) {
    let mut p = start;
    let (mut v, mut g) = eval(p);
    for _ in 0..PROJECTION_STEPS {
        if v.abs() < PROJECTION_TOLERANCE || g.length_squared() < 1e-24 {
            break;
        }
        let mut next = p - g * (v / g.length_squared());
        let moved = next - start;
        if moved.length() > MAX_MOVE {
            next = start + moved * (MAX_MOVE / moved.length());
        }
        p = next;
        (v, g) = eval(p);
    }
    (p, g)
}

/// [`newton`] onto `field`'s zero set from `start` (field index coordinates).
fn project(field: &Field, cache: &mut CellCache, start: DVec3) -> (DVec3, DVec3) {
    newton(start, |p| cache.value_gradient(0, field, p))
}

/// The quad of the cells around the grid edge from voxel `v` along axis `a` (cells `v`, `v −
/// e_b`, `v − e_b − e_c`, `v − e_c`, b and c the next axes), counter-clockwise about +a; `None`
/// at the grid's low border or where a cell is not in `index`.
fn edge_quad(index: &CellIndex, v: [usize; 3], a: usize) -> Option<[u32; 4]> {
    let (b, c) = ((a + 1) % 3, (a + 2) % 3);
    if v[b] == 0 || v[c] == 0 {
        return None;
    }
    let cell = |sb: usize, sc: usize| {
        let mut q = v;
        q[b] -= sb;
        q[c] -= sc;
        index.id(q)
    };
    Some([cell(0, 0)?, cell(1, 0)?, cell(1, 1)?, cell(0, 1)?])
}

/// The two triangles of the quad `q` (corners in turn), split along its shorter diagonal.
fn split_quad(q: [u32; 4], pos: impl Fn(u32) -> DVec3) -> [[u32; 3]; 2] {
    if (pos(q[0]) - pos(q[2])).length_squared() <= (pos(q[1]) - pos(q[3])).length_squared() {
        [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    } else {
        [[q[0], q[1], q[3]], [q[1], q[2], q[3]]]
    }
}

/// Every edge of `triangles` once, by its ends (`min << 32 | max`), in sorted order, and per
/// side (`3 t + e`: triangle t's edge from its corner e to corner e + 1) the index of its
/// edge. Sorted, not hashed: the result does not depend on the thread count.
fn edges_of(triangles: &[[u32; 3]]) -> (Vec<u64>, Vec<u32>) {
    let key = |a: u32, b: u32| (u64::from(a.min(b)) << 32) | u64::from(a.max(b));
    let mut sides: Vec<(u64, usize)> = triangles
        .par_iter()
        .enumerate()
        .flat_map_iter(|(t, tri)| (0..3).map(move |e| (key(tri[e], tri[(e + 1) % 3]), 3 * t + e)))
        .collect();
    sides.par_sort_unstable();
    let mut edges: Vec<u64> = Vec::new();
    let mut edge_of_side = vec![0u32; sides.len()];
    for &(k, side) in &sides {
        if edges.last() != Some(&k) {
            edges.push(k);
        }
        edge_of_side[side] = edges.len() as u32 - 1;
    }
    (edges, edge_of_side)
}

/// The two vertices of an edge of [`edges_of`].
fn edge_ends(k: u64) -> [usize; 2] {
    [(k >> 32) as usize, (k & 0xffff_ffff) as usize]
}

/// Each triangle split in four at its edges' midpoints, edge `e`'s midpoint being vertex
/// `first + e` (`edge_of_side` from [`edges_of`]): triangle t's children are 4t .. 4t + 4,
/// turning as it does.
fn split_in_four(triangles: &[[u32; 3]], edge_of_side: &[u32], first: u32) -> Vec<[u32; 3]> {
    triangles
        .par_iter()
        .enumerate()
        .flat_map_iter(|(t, &[a, b, c])| {
            let [ab, bc, ca] = [0, 1, 2].map(|e| first + edge_of_side[3 * t + e]);
            [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
        })
        .collect()
}

/// Cells in raster order (the candidates, or a label map's mixed cells) by row of cells: a
/// cell's index in the list.
struct CellIndex<'a> {
    cells: &'a [[usize; 3]],
    /// The cells of row `j + rows_y · k` are `cells[start[r] .. start[r + 1]]`.
    start: Vec<usize>,
    rows_y: usize,
}

impl CellIndex<'_> {
    /// `cells` in raster order on a grid of `cd` cells.
    fn new(cells: &[[usize; 3]], cd: [usize; 3]) -> CellIndex<'_> {
        let mut start = vec![0usize; cd[1] * cd[2] + 1];
        for c in cells {
            start[c[1] + cd[1] * c[2] + 1] += 1;
        }
        for r in 1..start.len() {
            start[r] += start[r - 1];
        }
        CellIndex {
            cells,
            start,
            rows_y: cd[1],
        }
    }

    fn id(&self, c: [usize; 3]) -> Option<u32> {
        let r = c[1] + self.rows_y * c[2];
        let (s, e) = (self.start[r], self.start[r + 1]);
        let i = self.cells[s..e]
            .binary_search_by_key(&c[0], |q| q[0])
            .ok()?;
        Some((s + i) as u32)
    }
}

impl Mesh {
    /// The mesh of `field`'s zero set (see the module doc).
    pub fn from_field(field: &Field) -> Mesh {
        // Candidate cells in raster order: vertex i belongs to cells[i].
        let cells = candidate_cells(field);
        let placed: Vec<(DVec3, DVec3)> = cells
            .par_iter()
            .map_init(CellCache::new, |cache, &c| {
                let (p, g) = project(field, cache, surface_nets_point(field, c));
                (field.to_world(p), field.normal_to_world(g))
            })
            .collect();
        let index = CellIndex::new(&cells, field.cell_dims());
        // Each grid edge from voxel v along an axis whose ends differ in sign is an edge of cell
        // v, a candidate: the quads are found from the candidates, in their raster order.
        let triangles: Vec<[u32; 3]> = cells
            .par_iter()
            .flat_map_iter(|&v| {
                let mut out = Vec::new();
                let here = inside(field.get(v[0], v[1], v[2]));
                for a in 0..3 {
                    let mut w = v;
                    w[a] += 1;
                    if inside(field.get(w[0], w[1], w[2])) == here {
                        continue;
                    }
                    let Some(mut q) = edge_quad(&index, v, a) else {
                        continue;
                    };
                    // Outward is +a when the inside is at the lower end.
                    if !here {
                        q.reverse();
                    }
                    let pos = |t: u32| placed[t as usize].0;
                    out.extend(split_quad(q, pos));
                }
                out
            })
            .collect();
        let (positions, normals) = placed.into_iter().unzip();
        Mesh {
            positions,
            normals,
            triangles,
        }
    }

    /// [`Mesh::from_field`] [`Mesh::refined`] `refine` times.
    pub fn from_field_refined(field: &Field, refine: u32) -> Mesh {
        (0..refine).fold(Mesh::from_field(field), |m, _| m.refined(field))
    }

    /// Each triangle split in four at its edges' midpoints, each midpoint moved onto the zero
    /// set like the vertices: the flat triangles' distance to the curved surface (what makes a
    /// convex shape's mesh enclose too little) falls fourfold.
    pub fn refined(&self, field: &Field) -> Mesh {
        let first = self.positions.len() as u32;
        let (edges, edge_of_side) = edges_of(&self.triangles);
        let triangles = split_in_four(&self.triangles, &edge_of_side, first);
        let to_index = field.world_to_index();
        let added: Vec<(DVec3, DVec3)> = edges
            .par_iter()
            .map_init(CellCache::new, |cache, &k| {
                let [a, b] = edge_ends(k);
                let m = (self.positions[a] + self.positions[b]) * 0.5;
                let (p, g) = project(field, cache, to_index.transform_point3(m));
                (field.to_world(p), field.normal_to_world(g))
            })
            .collect();
        let mut positions = self.positions.clone();
        let mut normals = self.normals.clone();
        for (p, n) in added {
            positions.push(p);
            normals.push(n);
        }
        Mesh {
            positions,
            normals,
            triangles,
        }
    }

    /// Enclosed volume (world units³): the divergence theorem over the triangles, summed per
    /// chunk and the chunks in order (the same whatever the thread count).
    pub fn volume(&self) -> f64 {
        let parts: Vec<f64> = self
            .triangles
            .par_chunks(4096)
            .map(|chunk| {
                chunk
                    .iter()
                    .map(|t| {
                        let [a, b, c] = t.map(|i| self.positions[i as usize]);
                        a.dot(b.cross(c)) / 6.0
                    })
                    .sum::<f64>()
            })
            .collect();
        parts.iter().sum()
    }

    /// Edges not shared by exactly two triangles (0 for a closed 2-manifold surface).
    pub fn open_or_shared_edges(&self) -> usize {
        let mut count: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        count.values().filter(|&&n| n != 2).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;
    use crate::volume::Mask;
    use glam::DMat4;

    fn ball(n: usize, r: f64) -> Mask {
        let c = (n as f64 - 1.0) / 2.0 + 0.23;
        let mut inside = vec![false; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d = DVec3::new(i as f64 - c, j as f64 - c, k as f64 - c + 0.11).length();
                    inside[i + n * (j + n * k)] = d <= r;
                }
            }
        }
        Mask {
            dims: [n; 3],
            inside,
            affine: DMat4::IDENTITY,
        }
    }

    #[test]
    fn a_ball_meshes_closed_on_its_zero_set() {
        let field = Field::from_mask(&ball(24, 7.3), FieldKind::default());
        let mesh = Mesh::from_field(&field);
        assert!(mesh.triangles.len() > 1000, "{}", mesh.triangles.len());
        assert_eq!(mesh.open_or_shared_edges(), 0);
        let to_index = field.world_to_index();
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            let q = to_index.transform_point3(*p);
            let (cell, local) = field.locate(q);
            let v = crate::interp::tricubic_value(
                &crate::field::cell_coefficients(&field, cell[0], cell[1], cell[2]),
                local,
            );
            assert!(v.abs() < 1e-6, "{v} at {q}");
            assert!((n.length() - 1.0).abs() < 1e-9);
        }
        // Outward and counter-clockwise: a positive volume near the ball's.
        let v = mesh.volume();
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 7.3f64.powi(3);
        assert!((v / exact - 1.0).abs() < 0.05, "{v} vs {exact}");
        // Refined: four times the triangles, still closed, a little more volume (convex).
        let fine = mesh.refined(&field);
        assert_eq!(fine.triangles.len(), 4 * mesh.triangles.len());
        assert_eq!(fine.open_or_shared_edges(), 0);
        assert!(fine.volume() > v);
    }
}
