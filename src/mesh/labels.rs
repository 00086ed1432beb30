//! A mesh per label of a label map, the meshes sharing their vertices where labels touch
//! (`tricast mesh --each-label`): surface nets on the map itself — one vertex per cell whose
//! eight corner voxels hold more than one palette index (0: no selected label), one quad per
//! grid edge between two indices — each label taking the quads of its own edges, so the
//! interface between two labels is the same triangles in both meshes, turned the other way.
//!
//! Each label has a field of its own (`field::label_layers::label_mask`: its voxels against
//! all others, cropped to its box), and so has the union of the labels; a vertex moves onto the
//! zero set of the field of the pair of indices that meet in its cell: against the outside
//! (index 0) the union's field, whose surface has no crease where labels meet (each label's own
//! field rounds the rim of an interface off: on the test's ball cut in two, its vertices lie
//! 0.088 voxel from the sphere on average with the labels' own fields, 0.046 with the union's);
//! between two labels half the difference of their fields (negative in the first, positive in
//! the second; zero where both fields agree that the interface is). Where three or more
//! indices meet, the vertex moves onto the union's surface if the outside is one of them, else
//! stays at the mean of its edges' crossings: no single field tells where interfaces meet
//! inside. A label's normals are its own field's gradient. Hand-written for the reasons the
//! parent module gives.
//!
//! Units: map voxel indices (the map's grid, x fastest) inside; world coordinates of the
//! map's affine out, as [`Mesh`].

use super::{
    edge_ends, edge_quad, edges_of, newton, split_in_four, split_quad, CellCache, CellIndex, Mesh,
};
use crate::field::label_layers::{index_bounds, label_fields_peak, label_mask};
use crate::field::memory;
use crate::field::{Field, FieldKind};
use crate::progress::{check, Cancelled, Progress};
use crate::volume::{LabelMap, Mask};
use glam::{DMat4, DVec3};
use rayon::prelude::*;

/// One label's mesh.
#[derive(Debug, Clone)]
pub struct LabelMesh {
    /// The label's value in the file.
    pub value: i64,
    pub mesh: Mesh,
}

/// A label's own field and where the map's grid lies in it.
struct LabelField {
    field: Field,
    /// The field index of map voxel (0, 0, 0): the crop is a translation of the map's grid.
    offset: DVec3,
}

impl LabelField {
    /// `field` of a crop of the map whose index → world is `affine`.
    fn of(field: Field, affine: DMat4) -> LabelField {
        let at = field
            .world_to_index()
            .transform_point3(affine.transform_point3(DVec3::ZERO));
        LabelField {
            field,
            offset: at.round(),
        }
    }
}

/// The meshes being built, on the map's grid: every vertex once, every interface triangle once.
struct Shared {
    /// Map index coordinates.
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    /// Per triangle, the palette index it faces away from (its turn is counter-clockwise seen
    /// from the other side) and the one it faces.
    sides: Vec<[u16; 2]>,
}

/// The fields of the selected labels and their evaluation at map points.
struct Fields {
    /// By palette index; `None` for index 0 and for indices without voxels.
    by_index: Vec<Option<LabelField>>,
    /// The field of the union of the labels (the selection against the outside).
    union: LabelField,
}

impl Fields {
    /// Field `index`'s value and gradient at map point `x` (`index` ≠ 0 with voxels).
    fn label(&self, cache: &mut CellCache, index: u16, x: DVec3) -> (f64, DVec3) {
        match &self.by_index[index as usize] {
            Some(l) => cache.value_gradient(index, &l.field, x + l.offset),
            None => unreachable!("a palette index in the map has voxels and a field"),
        }
    }

    /// The union's field at map point `x` (cached as id 0, which no label's field takes).
    fn union(&self, cache: &mut CellCache, x: DVec3) -> (f64, DVec3) {
        cache.value_gradient(0, &self.union.field, x + self.union.offset)
    }

    /// The pair field of indices `a` → `b`: negative on `a`'s side, positive on `b`'s, zero on
    /// their interface (see the module doc): against the outside (index 0), the union's field.
    fn pair(&self, cache: &mut CellCache, [a, b]: [u16; 2], x: DVec3) -> (f64, DVec3) {
        match (a, b) {
            (0, 0) => (0.0, DVec3::ZERO),
            (_, 0) => self.union(cache, x),
            (0, _) => {
                let (v, g) = self.union(cache, x);
                (-v, -g)
            }
            (a, b) => {
                let ((va, ga), (vb, gb)) = (self.label(cache, a, x), self.label(cache, b, x));
                (0.5 * (va - vb), 0.5 * (ga - gb))
            }
        }
    }
}

/// The map padded by one voxel of index 0 on every side: `at(p)` for padded voxel `p` is map
/// voxel `p − 1`.
struct Padded<'a> {
    map: &'a LabelMap,
}

impl Padded<'_> {
    fn dims(&self) -> [usize; 3] {
        self.map.dims.map(|d| d + 2)
    }

    #[inline]
    fn at(&self, p: [usize; 3]) -> u16 {
        let d = self.map.dims;
        if (0..3).any(|a| p[a] == 0 || p[a] > d[a]) {
            0
        } else {
            self.map.get(p[0] - 1, p[1] - 1, p[2] - 1)
        }
    }

    /// The palette indices at the 8 corners of cell `c` (padded voxels `c ..= c + 1`), corner
    /// `n` at offset (n & 1, (n >> 1) & 1, n >> 2).
    fn corners(&self, c: [usize; 3]) -> [u16; 8] {
        std::array::from_fn(|n| self.at([c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + (n >> 2)]))
    }
}

/// Whether [`label_meshes`]' fields (one per selected label of `map`, of `kind`) fit in the
/// memory available: the one-line error when they do not.
pub fn check_label_meshes_fit(map: &LabelMap, kind: FieldKind) -> Result<(), String> {
    let indices: Vec<u16> = (1..map.values.len() as u16).collect();
    memory::check_fits(
        label_fields_peak(map, &indices, kind),
        memory::available_memory()?,
        &format!(
            "a {} field for each of {} labels",
            kind.name(),
            indices.len()
        ),
    )
}

/// The mesh of each selected label of `map` (`affine`: its index → world) with at least one
/// voxel, in palette order, from fields of `kind`, each triangle split `refine` times (as
/// [`Mesh::refined`]; a midpoint on an edge between two pairs of indices stays unprojected).
pub fn label_meshes(
    map: &LabelMap,
    affine: DMat4,
    kind: FieldKind,
    refine: u32,
    progress: &dyn Progress,
) -> Result<Vec<LabelMesh>, Cancelled> {
    let bounds = index_bounds(map);
    let mut by_index = Vec::with_capacity(bounds.len());
    for (index, b) in bounds.iter().enumerate() {
        check(progress)?;
        let made = match b {
            Some(b) if index != 0 => {
                let mask = label_mask(map, affine, index as u16, *b);
                let field = Field::from_owned_mask_with(mask, kind, progress)?;
                Some(LabelField::of(field, affine))
            }
            _ => None,
        };
        by_index.push(made);
    }
    let union = Mask {
        dims: map.dims,
        inside: map.index.iter().map(|&l| l != 0).collect(),
        affine,
    };
    let fields = Fields {
        by_index,
        union: LabelField::of(Field::from_owned_mask_with(union, kind, progress)?, affine),
    };
    check(progress)?;
    let mut shared = surface_nets(&Padded { map }, &fields);
    for _ in 0..refine {
        check(progress)?;
        shared = refined(&shared, &fields);
    }
    Ok(split_by_label(&shared, &fields, map, affine))
}

/// The cells with more than one index among their corners (padded cell coordinates, raster
/// order) and each one's vertex, then the quads of the edges between two indices.
fn surface_nets(padded: &Padded, fields: &Fields) -> Shared {
    let pd = padded.dims();
    let cd = pd.map(|d| d - 1);
    let cells: Vec<[usize; 3]> = (0..cd[2])
        .into_par_iter()
        .flat_map_iter(|k| {
            (0..cd[1]).flat_map(move |j| {
                (0..cd[0]).filter_map(move |i| {
                    let c = padded.corners([i, j, k]);
                    c.iter().any(|&l| l != c[0]).then_some([i, j, k])
                })
            })
        })
        .collect();
    let positions: Vec<DVec3> = cells
        .par_iter()
        .map_init(CellCache::new, |cache, &c| vertex(padded, fields, cache, c))
        .collect();
    let index = CellIndex::new(&cells, cd);
    // Each grid edge from voxel v along an axis between two indices is an edge of cell v.
    let (triangles, sides): (Vec<[u32; 3]>, Vec<[u16; 2]>) = cells
        .par_iter()
        .flat_map_iter(|&v| {
            let mut out = Vec::new();
            let here = padded.at(v);
            for a in 0..3 {
                let mut w = v;
                w[a] += 1;
                let there = padded.at(w);
                if there == here {
                    continue;
                }
                // Counter-clockwise about +a: facing away from the lower end.
                let Some(q) = edge_quad(&index, v, a) else {
                    continue;
                };
                let pos = |t: u32| positions[t as usize];
                for tri in split_quad(q, pos) {
                    out.push((tri, [here, there]));
                }
            }
            out.into_iter()
        })
        .unzip();
    Shared {
        positions,
        triangles,
        sides,
    }
}

/// The vertex of cell `c` (padded coordinates) in map coordinates: the mean of the crossings of
/// its edges between two indices (each where the edge's pair field, linear along it, is zero),
/// moved onto the pair field's zero set where only two indices meet.
fn vertex(padded: &Padded, fields: &Fields, cache: &mut CellCache, c: [usize; 3]) -> DVec3 {
    let labels = padded.corners(c);
    // Map coordinates of corner n.
    let corner = |n: usize| {
        DVec3::new(
            (c[0] + (n & 1)) as f64 - 1.0,
            (c[1] + ((n >> 1) & 1)) as f64 - 1.0,
            (c[2] + (n >> 2)) as f64 - 1.0,
        )
    };
    let mut sum = DVec3::ZERO;
    let mut count = 0.0f64;
    let mut pairs: Vec<[u16; 2]> = Vec::new();
    for a in 0..8 {
        for axis in 0..3 {
            let b = a | (1 << axis);
            if b == a || labels[a] == labels[b] {
                continue;
            }
            let pair = [labels[a], labels[b]];
            let (pa, pb) = (corner(a), corner(b));
            let (fa, _) = fields.pair(cache, pair, pa);
            let (fb, _) = fields.pair(cache, pair, pb);
            let t = if fa != fb {
                (fa / (fa - fb)).clamp(0.0, 1.0)
            } else {
                0.5
            };
            sum += pa.lerp(pb, t);
            count += 1.0;
            let unordered = [pair[0].min(pair[1]), pair[0].max(pair[1])];
            if !pairs.contains(&unordered) {
                pairs.push(unordered);
            }
        }
    }
    let start = sum / count.max(1.0);
    match pairs[..] {
        [pair] => newton(start, |x| fields.pair(cache, pair, x)).0,
        // Where interfaces meet the outside: on the union's surface.
        _ if labels.contains(&0) => newton(start, |x| fields.union(cache, x)).0,
        _ => start,
    }
}

/// [`Mesh::refined`] for the shared triangles: an edge whose triangles all lie between the
/// same two indices has its midpoint moved onto their pair field's zero set; one between
/// several pairs (where interfaces meet) keeps its midpoint.
fn refined(shared: &Shared, fields: &Fields) -> Shared {
    let first = shared.positions.len() as u32;
    let (edges, edge_of_side) = edges_of(&shared.triangles);
    // Per edge: the unordered pair of its first side's triangle, and whether another side's
    // differs.
    let unordered = |s: [u16; 2]| [s[0].min(s[1]), s[0].max(s[1])];
    let mut pair_of_edge: Vec<Option<[u16; 2]>> = vec![None; edges.len()];
    let mut mixed = vec![false; edges.len()];
    for (side, &e) in edge_of_side.iter().enumerate() {
        let p = unordered(shared.sides[side / 3]);
        match pair_of_edge[e as usize] {
            None => pair_of_edge[e as usize] = Some(p),
            Some(q) if q != p => mixed[e as usize] = true,
            Some(_) => {}
        }
    }
    let added: Vec<DVec3> = edges
        .par_iter()
        .enumerate()
        .map_init(CellCache::new, |cache, (e, &k)| {
            let [a, b] = edge_ends(k);
            let m = (shared.positions[a] + shared.positions[b]) * 0.5;
            match pair_of_edge[e] {
                Some(pair) if !mixed[e] => newton(m, |x| fields.pair(cache, pair, x)).0,
                _ => m,
            }
        })
        .collect();
    let triangles = split_in_four(&shared.triangles, &edge_of_side, first);
    let sides = shared.sides.iter().flat_map(|&s| [s; 4]).collect();
    let mut positions = shared.positions.clone();
    positions.extend(added);
    Shared {
        positions,
        triangles,
        sides,
    }
}

/// Each label's mesh from the shared triangles: those facing away from it as they are, those
/// facing it turned; its vertices in the order of first use, in world coordinates, with its
/// own field's normals.
fn split_by_label(
    shared: &Shared,
    fields: &Fields,
    map: &LabelMap,
    affine: DMat4,
) -> Vec<LabelMesh> {
    let normal_to_world = glam::DMat3::from_mat4(affine).inverse().transpose();
    (1..map.values.len())
        .into_par_iter()
        .filter(|&index| fields.by_index[index].is_some())
        .map(|index| {
            let index = index as u16;
            let mut local = vec![u32::MAX; shared.positions.len()];
            let mut used: Vec<u32> = Vec::new();
            let mut triangles = Vec::new();
            for (t, s) in shared.triangles.iter().zip(&shared.sides) {
                let tri = if s[0] == index {
                    *t
                } else if s[1] == index {
                    [t[0], t[2], t[1]]
                } else {
                    continue;
                };
                triangles.push(tri.map(|v| {
                    if local[v as usize] == u32::MAX {
                        local[v as usize] = used.len() as u32;
                        used.push(v);
                    }
                    local[v as usize]
                }));
            }
            let mut cache = CellCache::new();
            let (positions, normals) = used
                .iter()
                .map(|&v| {
                    let x = shared.positions[v as usize];
                    let (_, g) = fields.label(&mut cache, index, x);
                    (
                        affine.transform_point3(x),
                        (normal_to_world * g).normalize_or_zero(),
                    )
                })
                .unzip();
            LabelMesh {
                value: map.value_of(index),
                mesh: Mesh {
                    positions,
                    normals,
                    triangles,
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::NoProgress;
    use std::collections::HashSet;

    const R: f64 = 8.7;
    /// The ball's centre (off the grid) and the plane cutting it (unit normal, offset).
    const C: DVec3 = DVec3::new(12.3, 11.8, 12.1);
    fn plane() -> (DVec3, f64) {
        (DVec3::new(0.3, -0.2, 1.0).normalize(), 0.9)
    }

    /// A small ball of label 3 apart.
    const SMALL: DVec3 = DVec3::new(6.6, 6.2, 27.4);
    const SMALL_R: f64 = 5.2;

    /// A ball in two labels (1 below the plane, 2 above) and a small ball of label 3 apart.
    fn two_halves_and_a_box() -> LabelMap {
        let dims = [26, 25, 34];
        let (n, d) = plane();
        let mut index = vec![0u16; dims[0] * dims[1] * dims[2]];
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let p = DVec3::new(i as f64, j as f64, k as f64);
                    let v = &mut index[i + dims[0] * (j + dims[1] * k)];
                    if (p - C).length() <= R {
                        *v = if (p - C).dot(n) <= d { 1 } else { 2 };
                    } else if (p - SMALL).length() <= SMALL_R {
                        *v = 3;
                    }
                }
            }
        }
        let mut counts = vec![0usize; 4];
        for &v in &index {
            counts[v as usize] += 1;
        }
        LabelMap {
            dims,
            index,
            values: vec![0, 10, 20, 30],
            counts,
        }
    }

    #[test]
    fn touching_labels_share_their_interface_and_each_mesh_is_closed() {
        let map = two_halves_and_a_box();
        let kind = FieldKind::Smooth {
            margin: crate::field::smooth::DEFAULT_MARGIN,
        };
        let meshes = label_meshes(&map, DMat4::IDENTITY, kind, 1, &NoProgress).expect("meshes");
        assert_eq!(
            meshes.iter().map(|m| m.value).collect::<Vec<_>>(),
            [10, 20, 30]
        );
        for m in &meshes {
            assert_eq!(m.mesh.open_or_shared_edges(), 0, "label {}", m.value);
            assert!(m
                .mesh
                .normals
                .iter()
                .all(|n| (n.length() - 1.0).abs() < 1e-9));
        }
        let key = |p: &DVec3| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
        let points = |m: &Mesh| m.positions.iter().map(key).collect::<HashSet<_>>();
        let (low, high) = (points(&meshes[0].mesh), points(&meshes[1].mesh));
        let shared: Vec<_> = low.intersection(&high).collect();
        // The interface disc (radius ≈ 8.6) at about one vertex per voxel of it, ×4 refined.
        assert!(shared.len() > 500, "{} shared vertices", shared.len());
        assert!(points(&meshes[2].mesh).is_disjoint(&low));
        // The shared vertices lie on the plane, the others on the sphere.
        let (n, d) = plane();
        let mut on_plane = 0.0;
        let mut on_sphere = (0.0, 0usize);
        for m in &meshes[..2] {
            for p in &m.mesh.positions {
                if high.contains(&key(p)) && low.contains(&key(p)) {
                    on_plane += ((*p - C).dot(n) - d).abs();
                } else {
                    on_sphere.0 += ((*p - C).length() - R).abs();
                    on_sphere.1 += 1;
                }
            }
        }
        let plane_error = on_plane / shared.len() as f64 / 2.0;
        let sphere_error = on_sphere.0 / on_sphere.1 as f64;
        // (0.070: both labels' fields put the interface ≈ 0.03 voxel towards label 1.)
        assert!(plane_error < 0.1, "{plane_error} voxel off the plane");
        assert!(sphere_error < 0.06, "{sphere_error} voxel off the sphere");
        // The halves' volumes: the ball's between them, each its cap's.
        let ball = 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
        let h = R - d;
        let cap = std::f64::consts::PI * h * h * (3.0 * R - h) / 3.0;
        let (v1, v2) = (meshes[0].mesh.volume(), meshes[1].mesh.volume());
        assert!(
            ((v1 + v2) / ball - 1.0).abs() < 0.01,
            "{v1} + {v2} vs {ball}"
        );
        assert!((v2 / cap - 1.0).abs() < 0.02, "{v2} vs {cap}");
        let small = 4.0 / 3.0 * std::f64::consts::PI * SMALL_R.powi(3);
        assert!((meshes[2].mesh.volume() / small - 1.0).abs() < 0.03);
    }
}
