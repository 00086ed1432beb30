//! The mesh of what clipping planes keep of a field's inside, closed as the renderers draw it:
//! the surface on the kept side, and a flat cap wherever a plane cuts through the inside.
//!
//! Surface nets on `F = max(f, s₁, …, s_k)`, `f` the field and `s_i` plane i's signed distance
//! (field units: voxels of the smallest spacing; positive on the cut-away side), so the quads
//! close up as [`Mesh::from_field`]'s do. Each vertex lies on the zero sets of the functions
//! that own the crossings of its cell's edges (the one of largest value there): the field's
//! (projected as `from_field` projects), a plane's (exactly), or both, along the crease where a
//! cap meets the surface (Newton steps on `f` within the planes). A vertex on a crease takes the
//! mean of its owners' normals. A cell gets a vertex per sheet of `F`'s zero set in it (faces
//! whose corners are inside and outside by turns paired by their bilinear saddle, alike from
//! both sides), so the mesh is closed with every edge in exactly two triangles, also where a
//! cap's rim crosses a face diagonally. Refining keeps every midpoint on what its edge's two ends share. Units: index
//! coordinates inside, world coordinates in the mesh.

use super::{edge_quad, edges_of, newton, split_in_four, split_quad, CellCache, CellIndex};
use super::{inside, Mesh, MAX_MOVE, PROJECTION_STEPS, PROJECTION_TOLERANCE};
use crate::field::candidates::candidate_cells;
use crate::field::Field;
use crate::render::{ClipPlane, MAX_CLIP_PLANES};
use crate::volume::smallest_spacing;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Which functions a vertex lies on: bit 0 the field's zero set, bit 1 + i plane i's.
type Owners = u8;
const FIELD: Owners = 1;

/// A clipping plane in field index coordinates: `s(p) = normal·p + offset`, in voxels of the
/// smallest spacing, positive on the side cut away.
struct IndexPlane {
    normal: DVec3,
    offset: f64,
    world_normal: DVec3,
}

impl IndexPlane {
    fn new(plane: &ClipPlane, field: &Field) -> IndexPlane {
        // World x = M p + t, so n·x − d = (Mᵀ n)·p + n·t − d.
        let m = DMat3::from_mat4(field.affine);
        let t = field.affine.w_axis.truncate();
        let voxel = smallest_spacing(&field.affine);
        IndexPlane {
            normal: m.transpose() * plane.normal / voxel,
            offset: (plane.normal.dot(t) - plane.offset) / voxel,
            world_normal: plane.normal,
        }
    }

    fn value(&self, p: DVec3) -> f64 {
        self.normal.dot(p) + self.offset
    }
}

/// A cell edge with no sign change of `F`.
const NO_SHEET: u8 = u8::MAX;

/// The sheets of `F`'s zero set in one cell ([`Clipped::sheets`]).
struct CellSheets {
    sheet_of_edge: [u8; 12],
    count: u8,
}

/// The corners (bit 0: x, bit 1: y, bit 2: z) at the ends of cell edge `e` (`4 axis + k`, bit 0
/// of `k` the start's offset along the next axis, bit 1 along the one after).
fn edge_corners(e: usize) -> (usize, usize) {
    let (axis, k) = (e / 4, e % 4);
    let start = ((k & 1) << ((axis + 1) % 3)) | (((k >> 1) & 1) << ((axis + 2) % 3));
    (start, start | 1 << axis)
}

/// The cell edge from corner `q` along `axis`.
fn edge_from(q: usize, axis: usize) -> usize {
    let bit = |a: usize| (q >> a) & 1;
    4 * axis + (bit((axis + 1) % 3) | bit((axis + 2) % 3) << 1)
}

/// The field and its planes.
struct Clipped<'a> {
    field: &'a Field,
    planes: Vec<IndexPlane>,
}

fn point_of(v: [usize; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl Clipped<'_> {
    /// `F` at grid node `v`.
    fn node(&self, v: [usize; 3]) -> f64 {
        let p = point_of(v);
        self.planes
            .iter()
            .fold(self.field.get(v[0], v[1], v[2]), |m, s| m.max(s.value(p)))
    }

    /// Whether `F`'s eight corner values of cell `c` do not share one sign.
    fn is_candidate(&self, c: [usize; 3]) -> bool {
        let mut outside = 0;
        for n in 0..8 {
            let v = [c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + (n >> 2)];
            outside += usize::from(!inside(self.node(v)));
        }
        outside != 0 && outside != 8
    }

    /// The cells of `F`'s sign changes, in raster order: each is one of `f`'s or is crossed by
    /// a plane (where neither `f` nor any `s_i` changes sign, neither does their maximum).
    fn cells(&self) -> Vec<[usize; 3]> {
        let cd = self.field.cell_dims();
        let mut cells: Vec<[usize; 3]> = candidate_cells(self.field)
            .into_par_iter()
            .filter(|&c| self.is_candidate(c))
            .collect();
        for plane in &self.planes {
            // Along the axis the plane is most across, the cells of each column it passes.
            let n = plane.normal;
            let a = (0..3)
                .max_by(|&x, &y| n[x].abs().total_cmp(&n[y].abs()))
                .unwrap_or(0);
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            let crossed: Vec<[usize; 3]> = (0..cd[b] * cd[c])
                .into_par_iter()
                .flat_map_iter(|column| {
                    let (jb, jc) = (column % cd[b], column / cd[b]);
                    let at = |db: usize, dc: usize| {
                        -(plane.offset + n[b] * (jb + db) as f64 + n[c] * (jc + dc) as f64) / n[a]
                    };
                    let ends = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)];
                    let lo = ends.iter().copied().fold(f64::INFINITY, f64::min).floor() - 1.0;
                    let hi = ends
                        .iter()
                        .copied()
                        .fold(f64::NEG_INFINITY, f64::max)
                        .floor()
                        + 1.0;
                    let top = cd[a] as f64 - 1.0;
                    let (lo, hi) = (lo.clamp(0.0, top) as usize, hi.clamp(0.0, top) as usize);
                    let empty =
                        ends.iter().all(|e| *e < -1.0) || ends.iter().all(|e| *e > top + 2.0);
                    (lo..=hi).filter(move |_| !empty).map(move |ja| {
                        let mut cell = [0; 3];
                        cell[a] = ja;
                        cell[b] = jb;
                        cell[c] = jc;
                        cell
                    })
                })
                .filter(|&c| self.is_candidate(c))
                .collect();
            cells.extend(crossed);
        }
        cells.par_sort_unstable_by_key(|c| [c[2], c[1], c[0]]);
        cells.dedup();
        cells
    }

    /// The value of owner `bit` (0: the field, linear in the corner values here; else a plane)
    /// at a point `t` along the edge from node `a` to node `b`.
    fn owner_value(&self, bit: usize, a: [usize; 3], b: [usize; 3], t: f64) -> f64 {
        let at = |v: [usize; 3]| match bit {
            0 => self.field.get(v[0], v[1], v[2]),
            i => self.planes[i - 1].value(point_of(v)),
        };
        at(a) + t * (at(b) - at(a))
    }

    /// Cell `c`'s sheets: which of its twelve edges (edge `4 axis + k`, `k` the start's offsets
    /// along the next two axes) each sign change of `F` belongs to, and how many sheets there
    /// are. Two crossings on one face belong to one sheet; a face with four (its corners inside
    /// and outside by turns) pairs them as the face's bilinear saddle says, the same from both
    /// cells that share the face, so each sheet gets its own vertex and the mesh stays
    /// 2-manifold where a cap's rim crosses the face.
    fn sheets(&self, c: [usize; 3]) -> CellSheets {
        let node = |n: usize| [c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + (n >> 2)];
        let values: [f64; 8] = std::array::from_fn(|n| self.node(node(n)));
        let crosses = |e: usize| {
            let (a, b) = edge_corners(e);
            inside(values[a]) != inside(values[b])
        };
        let mut parent: [u8; 12] = std::array::from_fn(|e| e as u8);
        fn root(parent: &mut [u8; 12], e: usize) -> usize {
            let mut r = e;
            while parent[r] as usize != r {
                r = parent[r] as usize;
            }
            parent[e] = r as u8;
            r
        }
        let mut join = |x: usize, y: usize| {
            let (rx, ry) = (root(&mut parent, x), root(&mut parent, y));
            parent[rx.max(ry)] = rx.min(ry) as u8;
        };
        for ax in 0..3 {
            let (u, w) = ((ax + 1) % 3, (ax + 2) % 3);
            for side in 0..2 {
                let q00 = side << ax;
                let (q10, q01) = (q00 | 1 << u, q00 | 1 << w);
                let q11 = q10 | q01;
                let (eu0, eu1) = (edge_from(q00, u), edge_from(q01, u));
                let (ew0, ew1) = (edge_from(q00, w), edge_from(q10, w));
                let cut: Vec<usize> = [eu0, ew1, eu1, ew0]
                    .into_iter()
                    .filter(|&e| crosses(e))
                    .collect();
                match cut.len() {
                    2 => join(cut[0], cut[1]),
                    4 => {
                        let [f00, f10, f01, f11] = [q00, q10, q01, q11].map(|q| values[q]);
                        let den = f00 + f11 - f10 - f01;
                        let saddle = if den.abs() > 1e-30 {
                            (f00 * f11 - f10 * f01) / den
                        } else {
                            0.25 * (f00 + f10 + f01 + f11)
                        };
                        if inside(saddle) == inside(f00) {
                            // q00 and q11 meet across the face: the curves wrap q10 and q01.
                            join(eu0, ew1);
                            join(ew0, eu1);
                        } else {
                            join(eu0, ew0);
                            join(eu1, ew1);
                        }
                    }
                    _ => {}
                }
            }
        }
        let mut sheet_of_edge = [NO_SHEET; 12];
        let mut roots: Vec<usize> = Vec::new();
        for (e, sheet) in sheet_of_edge.iter_mut().enumerate() {
            if crosses(e) {
                let r = root(&mut parent, e);
                let i = roots.iter().position(|&x| x == r).unwrap_or_else(|| {
                    roots.push(r);
                    roots.len() - 1
                });
                *sheet = i as u8;
            }
        }
        CellSheets {
            sheet_of_edge,
            count: roots.len() as u8,
        }
    }

    /// Sheet `sheet`'s vertex of cell `c` before projection (the mean of its edges' crossings
    /// of `F`, linear in the corner values) and the owners of those crossings.
    fn start(&self, c: [usize; 3], sheets: &CellSheets, sheet: u8) -> (DVec3, Owners) {
        let node = |n: usize| [c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + (n >> 2)];
        let offset = |n: usize| DVec3::new((n & 1) as f64, ((n >> 1) & 1) as f64, (n >> 2) as f64);
        let (mut sum, mut count, mut owners) = (DVec3::ZERO, 0.0f64, 0);
        for e in (0..12).filter(|&e| sheets.sheet_of_edge[e] == sheet) {
            let (a, b) = edge_corners(e);
            let (fa, fb) = (self.node(node(a)), self.node(node(b)));
            let t = (fa / (fa - fb)).clamp(0.0, 1.0);
            sum += offset(a).lerp(offset(b), t);
            count += 1.0;
            let owner = (0..=self.planes.len())
                .max_by(|&x, &y| {
                    let vx = self.owner_value(x, node(a), node(b), t);
                    let vy = self.owner_value(y, node(a), node(b), t);
                    vx.total_cmp(&vy)
                })
                .unwrap_or(0);
            owners |= 1 << owner;
        }
        (point_of(c) + sum / count.max(1.0), owners)
    }

    /// `start` moved onto the zero sets of `owners` (at most [`MAX_MOVE`] along the field's
    /// part) with the world normal there.
    fn project(&self, cache: &mut CellCache, start: DVec3, owners: Owners) -> (DVec3, DVec3) {
        let field = self.field;
        let planes: Vec<&IndexPlane> = (0..self.planes.len())
            .filter(|i| owners >> (i + 1) & 1 != 0)
            .map(|i| &self.planes[i])
            .take(3)
            .collect();
        if planes.is_empty() {
            let (p, g) = newton(start, |p| cache.value_gradient(0, field, p));
            return (field.to_world(p), field.normal_to_world(g));
        }
        let flat = Flat::new(&planes);
        let on_planes = flat.project(start);
        let world_normals: DVec3 = planes.iter().map(|s| s.world_normal).sum();
        if owners & FIELD == 0 {
            return (field.to_world(on_planes), world_normals.normalize_or_zero());
        }
        // Newton on f within the planes: the gradient's part along them.
        let mut p = on_planes;
        let (mut v, mut g) = cache.value_gradient(0, field, p);
        for _ in 0..PROJECTION_STEPS {
            let along = flat.along(g);
            if v.abs() < PROJECTION_TOLERANCE || along.length_squared() < 1e-24 {
                break;
            }
            let mut next = p - along * (v / along.length_squared());
            let moved = next - on_planes;
            if moved.length() > MAX_MOVE {
                next = on_planes + moved * (MAX_MOVE / moved.length());
            }
            p = next;
            (v, g) = cache.value_gradient(0, field, p);
        }
        let normal = (field.normal_to_world(g) + world_normals).normalize_or_zero();
        (field.to_world(p), normal)
    }
}

/// Where up to three planes meet (a plane, a line or a point): the nearest point on it and
/// the part of a vector along it.
struct Flat {
    /// An orthonormal basis of the planes' normals (fewer where they are parallel).
    basis: Vec<DVec3>,
    planes: Vec<(DVec3, f64)>,
}

impl Flat {
    fn new(planes: &[&IndexPlane]) -> Flat {
        let mut basis: Vec<DVec3> = Vec::new();
        for s in planes {
            let rest = basis.iter().fold(s.normal, |v, u| v - *u * u.dot(v));
            if rest.length() > 1e-9 * s.normal.length() {
                basis.push(rest.normalize());
            }
        }
        Flat {
            basis,
            planes: planes.iter().map(|s| (s.normal, s.offset)).collect(),
        }
    }

    /// The nearest point to `p` on every plane (least squares: `p − Aᵀ (A Aᵀ)⁻¹ (A p + o)`);
    /// planes that meet nowhere near, or parallel ones, by turns.
    fn project(&self, p: DVec3) -> DVec3 {
        let k = self.planes.len();
        if k == self.basis.len() {
            let mut gram = DMat3::IDENTITY;
            let mut residual = DVec3::ZERO;
            for i in 0..k {
                residual[i] = self.planes[i].0.dot(p) + self.planes[i].1;
                for j in 0..k {
                    gram.col_mut(j)[i] = self.planes[i].0.dot(self.planes[j].0);
                }
            }
            if gram.determinant().abs() > 1e-12 {
                let y = gram.inverse() * residual;
                return (0..k).fold(p, |q, i| q - self.planes[i].0 * y[i]);
            }
        }
        let mut q = p;
        for _ in 0..32 {
            for &(n, o) in &self.planes {
                q -= n * ((n.dot(q) + o) / n.length_squared());
            }
        }
        q
    }

    /// `v` less its part across the planes.
    fn along(&self, v: DVec3) -> DVec3 {
        self.basis.iter().fold(v, |w, u| w - *u * u.dot(w))
    }
}

/// A clipped mesh with the owners of each vertex, which its refinement needs.
struct OwnedMesh {
    mesh: Mesh,
    owners: Vec<Owners>,
}

impl Mesh {
    /// The closed mesh of what `planes` keep of `field`'s inside (see the module doc), each
    /// triangle split `refine` times as [`Mesh::refined`] splits it; without planes, exactly
    /// [`Mesh::from_field_refined`]. At most [`MAX_CLIP_PLANES`] planes are used.
    pub fn from_field_clipped(field: &Field, planes: &[ClipPlane], refine: u32) -> Mesh {
        if planes.is_empty() {
            return Mesh::from_field_refined(field, refine);
        }
        let clipped = Clipped {
            field,
            planes: planes
                .iter()
                .take(MAX_CLIP_PLANES)
                .map(|p| IndexPlane::new(p, field))
                .collect(),
        };
        let first = clipped.mesh();
        (0..refine).fold(first, |m, _| clipped.refined(&m)).mesh
    }
}

impl Clipped<'_> {
    fn mesh(&self) -> OwnedMesh {
        let cells = self.cells();
        let sheets: Vec<CellSheets> = cells.par_iter().map(|&c| self.sheets(c)).collect();
        // Cell i's sheets are vertices first[i] ..
        let mut first = Vec::with_capacity(cells.len() + 1);
        first.push(0u32);
        for s in &sheets {
            first.push(first[first.len() - 1] + u32::from(s.count));
        }
        let vertices: Vec<(usize, u8)> = (0..cells.len())
            .flat_map(|i| (0..sheets[i].count).map(move |k| (i, k)))
            .collect();
        let placed: Vec<(DVec3, DVec3, Owners)> = vertices
            .par_iter()
            .map_init(CellCache::new, |cache, &(i, k)| {
                let (start, owners) = self.start(cells[i], &sheets[i], k);
                let (p, n) = self.project(cache, start, owners);
                (p, n, owners)
            })
            .collect();
        let index = CellIndex::new(&cells, self.field.cell_dims());
        // The vertex of the sheet of grid edge (v, axis a) in each of the four cells around it.
        let vertex_of = |q: [u32; 4], a: usize| -> [u32; 4] {
            std::array::from_fn(|n| {
                // edge_quad's order: cells (0,0), (1,0), (1,1), (0,1) below along b and c.
                let k = [0, 1, 3, 2][n];
                let cell = q[n] as usize;
                first[cell] + u32::from(sheets[cell].sheet_of_edge[4 * a + k])
            })
        };
        let triangles: Vec<[u32; 3]> = cells
            .par_iter()
            .flat_map_iter(|&v| {
                let mut out = Vec::new();
                let here = inside(self.node(v));
                for a in 0..3 {
                    let mut w = v;
                    w[a] += 1;
                    if inside(self.node(w)) == here {
                        continue;
                    }
                    let Some(q) = edge_quad(&index, v, a) else {
                        continue;
                    };
                    let mut q = vertex_of(q, a);
                    if !here {
                        q.reverse();
                    }
                    out.extend(split_quad(q, |t: u32| placed[t as usize].0));
                }
                out
            })
            .collect();
        let mut mesh = Mesh::default();
        let mut owners = Vec::with_capacity(placed.len());
        for (p, n, o) in placed {
            mesh.positions.push(p);
            mesh.normals.push(n);
            owners.push(o);
        }
        mesh.triangles = triangles;
        OwnedMesh { mesh, owners }
    }

    /// Each triangle split in four, each midpoint moved onto what its edge's ends both lie on
    /// (both ends' owners where they share none).
    fn refined(&self, m: &OwnedMesh) -> OwnedMesh {
        let first = m.mesh.positions.len() as u32;
        let (edges, edge_of_side) = edges_of(&m.mesh.triangles);
        let triangles = split_in_four(&m.mesh.triangles, &edge_of_side, first);
        let to_index = self.field.world_to_index();
        let added: Vec<(DVec3, DVec3, Owners)> = edges
            .par_iter()
            .map_init(CellCache::new, |cache, &k| {
                let [a, b] = super::edge_ends(k);
                let (oa, ob) = (m.owners[a], m.owners[b]);
                let owners = if oa & ob != 0 { oa & ob } else { oa | ob };
                let mid = (m.mesh.positions[a] + m.mesh.positions[b]) * 0.5;
                let (p, n) = self.project(cache, to_index.transform_point3(mid), owners);
                (p, n, owners)
            })
            .collect();
        let mut out = OwnedMesh {
            mesh: Mesh {
                positions: m.mesh.positions.clone(),
                normals: m.mesh.normals.clone(),
                triangles,
            },
            owners: m.owners.clone(),
        };
        for (p, n, o) in added {
            out.mesh.positions.push(p);
            out.mesh.normals.push(n);
            out.owners.push(o);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;
    use crate::volume::Mask;
    use glam::DMat4;
    use std::f64::consts::PI;

    /// A ball of radius `r` about `c` (world), voxels of `spacing`.
    fn ball(n: usize, r: f64, c: DVec3, spacing: DVec3) -> Field {
        let mask = Mask::from_fn([n; 3], DMat4::from_scale(spacing), |i, j, k| {
            (DVec3::new(i as f64, j as f64, k as f64) * spacing - c).length() <= r
        });
        Field::from_mask(&mask, FieldKind::default())
    }

    /// Edges in an odd number of triangles, and in more than two.
    fn edge_uses(m: &Mesh) -> (usize, usize) {
        let mut count: std::collections::HashMap<(u32, u32), u32> = Default::default();
        for t in &m.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        (
            count.values().filter(|&&n| n % 2 == 1).count(),
            count.values().filter(|&&n| n > 2).count(),
        )
    }

    fn plane(n: DVec3, d: f64) -> ClipPlane {
        ClipPlane::new(n, d).unwrap()
    }

    #[test]
    fn a_ball_cut_through_its_centre_is_a_closed_half_ball_with_a_flat_disc() {
        let (r, c) = (9.3, DVec3::new(14.2, 13.9, 14.4));
        let field = ball(30, r, c, DVec3::ONE);
        let whole = Mesh::from_field_refined(&field, 1);
        // Tilted, through the centre: the kept half encloses half the ball's mesh's volume.
        let n = DVec3::new(1.0, 0.4, -0.3).normalize();
        let half = Mesh::from_field_clipped(&field, &[plane(n, n.dot(c))], 1);
        // Closed and 2-manifold: every edge in two triangles, also where the rim crosses a cell
        // face along its diagonal (each of the face's two sheets its own vertex).
        assert_eq!(edge_uses(&half), (0, 0));
        let ratio = half.volume() / whole.volume();
        assert!((ratio - 0.5).abs() < 0.003, "{ratio}");
        // The cap: vertices on the plane with its normal, within the ball's radius; the rim's
        // vertices on the sphere too.
        let mut cap = 0;
        let mut rim = 0;
        for (p, m) in half.positions.iter().zip(&half.normals) {
            assert!(n.dot(*p) - n.dot(c) < 1e-9, "{p} on the cut side");
            if (n.dot(*p) - n.dot(c)).abs() < 1e-9 {
                let radius = (*p - c).length();
                assert!(radius < r + 0.1, "{radius}");
                if (radius - r).abs() < 0.1 {
                    rim += 1;
                } else if m.dot(n) > 1.0 - 1e-12 {
                    cap += 1;
                }
            }
        }
        assert!(cap > 300 && rim > 100, "{cap} cap, {rim} rim vertices");
        // Every vertex off the plane lies on the field's zero set, with its normal.
        let to_index = field.world_to_index();
        let mut off = 0;
        for (p, m) in half.positions.iter().zip(&half.normals) {
            if n.dot(*p) - n.dot(c) < -1e-6 {
                let q = to_index.transform_point3(*p);
                let (cell, local) = field.locate(q);
                let corners = crate::field::cell_coefficients(&field, cell[0], cell[1], cell[2]);
                let v = crate::interp::tricubic_value(&corners, local);
                assert!(v.abs() < 1e-6, "{v} at {q}");
                assert!(m.dot((*p - c).normalize()) > 0.8, "{m} at {p}"); // outward (gray field)
                off += 1;
            }
        }
        assert!(off > 1000, "{off}");
    }

    #[test]
    fn two_planes_keep_a_quarter_and_a_plane_past_the_mask_changes_nothing() {
        let (r, c2) = (8.6, DVec3::new(12.0, 12.3, 11.8));
        let field = ball(26, r, c2, DVec3::ONE);
        let whole = Mesh::from_field_refined(&field, 0);
        let quarter =
            Mesh::from_field_clipped(&field, &[plane(DVec3::X, c2.x), plane(DVec3::Y, c2.y)], 0);
        assert_eq!(edge_uses(&quarter), (0, 0));
        let ratio = quarter.volume() / whole.volume();
        assert!((ratio - 0.25).abs() < 0.006, "{ratio}");
        // Vertices on both planes: the crease line x = c.x, y = c.y.
        let on_line = quarter
            .positions
            .iter()
            .filter(|p| (p.x - c2.x).abs() < 1e-9 && (p.y - c2.y).abs() < 1e-9)
            .count();
        assert!(on_line > 10, "{on_line}");
        // A plane beyond the mask keeps it whole: the same triangles as the unclipped mesh.
        let far = Mesh::from_field_clipped(&field, &[plane(DVec3::Z, 1e3)], 0);
        assert_eq!(far.triangles.len(), whole.triangles.len());
        assert!((far.volume() / whole.volume() - 1.0).abs() < 1e-12);
        // A plane that keeps nothing of the inside: no triangles.
        let none = Mesh::from_field_clipped(&field, &[plane(DVec3::Z, -1e3)], 0);
        assert!(none.triangles.is_empty());
    }

    #[test]
    fn anisotropic_voxels_cap_where_the_plane_is_in_the_world() {
        let spacing = DVec3::new(0.8, 0.8, 2.0);
        let (r, c) = (9.0, DVec3::new(12.1, 11.8, 13.3));
        let field = ball(30, r, c, spacing);
        let whole = Mesh::from_field_refined(&field, 1);
        let cut = Mesh::from_field_clipped(&field, &[plane(-DVec3::Z, -(c.z + 3.0))], 1);
        assert_eq!(edge_uses(&cut), (0, 0));
        // Kept: the cap above z = c.z + 3, its volume that of the spherical cap (of the whole
        // mesh's effective radius).
        let re = (whole.volume() * 3.0 / (4.0 * PI)).cbrt();
        let h = re - 3.0;
        let expected = PI * h * h * (3.0 * re - h) / 3.0;
        let ratio = cut.volume() / expected;
        assert!((ratio - 1.0).abs() < 0.01, "{ratio}");
        assert!(cut.positions.iter().all(|p| p.z >= c.z + 3.0 - 1e-9));
    }
}
