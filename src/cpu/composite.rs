//! Translucent labels composited front to back over a frame of the opaque ones: each ray
//! collects every crossing of every translucent label's own surface (`field::label_layers`) in
//! front of the opaque hit, shades each with its label's colour, and blends them over the
//! frame's pixel (`C = Σ Tᵢ αᵢ cᵢ + T c_behind`, `Tᵢ = Π_{j<i} (1 − αⱼ)`).
//!
//! Where two labels touch, the ray leaves one surface and enters the other near the same point
//! (each label's own smooth field may put it up to a few tenths of a voxel off the other's):
//! that interface is drawn once, as the surface of the label entered. An exit is dropped when
//! the voxel half a voxel outside it, along the surface's outward normal, belongs to another
//! visible label (opaque or translucent): the label map decides, not the distance between the
//! two fields' surfaces. Every pixel is cast, whatever the frame's mode; the frame's hits,
//! normals and labels stay those of the opaque surface. Colours in [0, 1], `t` in world units
//! along unit world rays.

use super::pass1::{interp_gradient, Crossing, RayCaster};
use super::pass2::world_normal;
use super::traverse::CellGrid;
use crate::field::label_layers::{LabelLayer, LabelLayers};
use crate::field::{cell_coefficients, Field};
use crate::interp::CellCoefficients;
use crate::render::{shade, Filter, Frame, IndexPlane, RenderSettings, RenderStats};
use glam::{DMat4, DVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// The most crossings a ray composites: its nearest ones (the GPU's crossing lists hold this
/// many; shaders/common.wgsl's LAYER_CROSSINGS). What lies behind them is dimmed by every
/// one of them: by 0.7³² ≈ 1e-5 at opacity 0.3.
pub const LAYER_CROSSINGS: usize = 32;

/// A translucent label's field with its candidate cells, ready to cast.
#[derive(Debug, Clone)]
pub struct TranslucentLayer {
    pub layer: LabelLayer,
    pub grid: CellGrid,
}

impl TranslucentLayer {
    pub fn new(layer: LabelLayer) -> TranslucentLayer {
        let grid = CellGrid::new(&layer.field);
        TranslucentLayer { layer, grid }
    }

    pub fn field(&self) -> &Field {
        &self.layer.field
    }
}

/// The translucent labels of a scene, ready to composite.
#[derive(Debug, Clone)]
pub struct Translucency {
    pub layers: Vec<TranslucentLayer>,
    /// Every visible label's voxels, for the interfaces.
    pub map: crate::volume::LabelMap,
    /// World → map index.
    to_map: DMat4,
}

impl Translucency {
    pub fn new(layers: LabelLayers) -> Translucency {
        Translucency {
            to_map: layers.affine.inverse(),
            layers: layers
                .layers
                .into_iter()
                .map(TranslucentLayer::new)
                .collect(),
            map: layers.map,
        }
    }

    /// World bounds of the layers' surfaces (`None` when no layer has one).
    pub fn bounds_world(&self) -> Option<(DVec3, DVec3)> {
        self.layers
            .iter()
            .filter_map(|l| l.field().inside_bounds_world())
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
    }

    /// The label map's index space from world.
    pub fn to_map(&self) -> &DMat4 {
        &self.to_map
    }

    /// Palette index of the map voxel nearest to world point `p` (0 outside the map).
    fn index_at(&self, p: DVec3) -> u16 {
        let q = (self.to_map.transform_point3(p) + DVec3::splat(0.5)).floor();
        let d = self.map.dims;
        if q.x < 0.0 || q.y < 0.0 || q.z < 0.0 {
            return 0;
        }
        let (i, j, k) = (q.x as usize, q.y as usize, q.z as usize);
        if i >= d[0] || j >= d[1] || k >= d[2] {
            return 0;
        }
        self.map.get(i, j, k)
    }

    /// Whether the exit of layer `k` at world point `p` leads into another visible label: the
    /// map voxel half a voxel outside along the field's outward normal (index space).
    fn exit_is_interface(
        &self,
        k: usize,
        view: &LayerView,
        p: DVec3,
        filter: Filter,
        cache: &mut CoefficientCache,
    ) -> bool {
        let layer = &self.layers[k];
        let field = layer.field();
        let pi = view.to_index.transform_point3(p);
        let (_, g) = cache.gradient(k, field, filter, pi);
        let outside = field
            .affine
            .transform_point3(pi + 0.5 * g.normalize_or_zero());
        let beyond = self.index_at(outside);
        beyond != 0 && beyond != layer.layer.label.index
    }
}

/// A pixel's ray: its unit world direction from the eye and where the opaque surface stops it.
#[derive(Debug, Clone, Copy)]
struct Ray {
    dir: DVec3,
    t_max: f64,
}

/// One crossing of one layer along a pixel's ray.
#[derive(Debug, Clone, Copy)]
struct LayerCrossing {
    crossing: Crossing,
    layer: usize,
}

/// The coefficients of the cells the rays of one task visit, kept in a small direct-mapped
/// table: neighbouring rays cross the same cells of the same layers, and computing a cell's
/// derivatives is most of a crossing's cost.
struct CoefficientCache {
    keys: Vec<u64>,
    values: Vec<CellCoefficients>,
}

/// Entries of a [`CoefficientCache`] (512 bytes each).
const CACHED_CELLS: usize = 2048;

impl CoefficientCache {
    fn new() -> CoefficientCache {
        CoefficientCache {
            keys: vec![u64::MAX; CACHED_CELLS],
            values: vec![[[0.0; 8]; 8]; CACHED_CELLS],
        }
    }

    /// The coefficients of `cell` of layer `layer`'s field.
    fn get(&mut self, layer: usize, field: &Field, cell: [usize; 3]) -> CellCoefficients {
        let [nx, ny, _] = field.dims;
        let key = ((layer as u64) << 44) | (cell[0] + nx * (cell[1] + ny * cell[2])) as u64;
        let slot = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 53) as usize % CACHED_CELLS;
        if self.keys[slot] != key {
            self.keys[slot] = key;
            self.values[slot] = cell_coefficients(field, cell[0], cell[1], cell[2]);
        }
        self.values[slot]
    }

    /// Value and index-space gradient of layer `layer` at its field index point `p`.
    fn gradient(&mut self, layer: usize, field: &Field, filter: Filter, p: DVec3) -> (f64, DVec3) {
        let (cell, local) = field.locate(p);
        interp_gradient(filter, &self.get(layer, field, cell), local)
    }
}

/// The per-frame view of one layer: world → its index space, the eye and the clipping planes
/// there.
struct LayerView {
    to_index: DMat4,
    eye: DVec3,
    clip: Vec<IndexPlane>,
}

impl LayerView {
    fn new(layer: &TranslucentLayer, s: &RenderSettings) -> LayerView {
        let to_index = layer.field().world_to_index();
        LayerView {
            clip: s.clip.iter().map(|p| p.to_index(&to_index)).collect(),
            eye: to_index.transform_point3(s.camera.eye),
            to_index,
        }
    }
}

/// Blend the crossings of the translucent layers in front of each pixel's opaque hit over
/// `frame`'s colours.
pub fn composite(frame: &mut Frame, translucency: &Translucency, s: &RenderSettings) {
    composite_while(frame, translucency, s, &|| true);
}

/// [`composite`], stopping early once `going()` is false (checked before each row; the rows
/// left keep the frame's colours). Returns whether every row was composited.
pub fn composite_while(
    frame: &mut Frame,
    translucency: &Translucency,
    s: &RenderSettings,
    going: &(dyn Fn() -> bool + Sync),
) -> bool {
    let layers = &translucency.layers;
    if layers.is_empty() {
        return true;
    }
    let views: Vec<LayerView> = layers.iter().map(|l| LayerView::new(l, s)).collect();
    let stopped = AtomicBool::new(false);
    let basis = s.camera.basis();
    let (w, h) = (frame.width, frame.height);
    // Rows in parallel, each row's pixels in order: coherent rays share a cache.
    let rows: Vec<(Vec<[u8; 4]>, RenderStats)> = (0..h)
        .into_par_iter()
        .map_init(CoefficientCache::new, |cache, y| {
            let mut stats = RenderStats::default();
            if !going() {
                stopped.store(true, Ordering::Relaxed);
                return (frame.rgba[y * w..(y + 1) * w].to_vec(), stats);
            }
            let row = (0..w)
                .map(|x| {
                    let i = y * w + x;
                    let dir = s.camera.ray_dir(&basis, x as f64, y as f64, w, h);
                    let t_max = frame.hits[i].map_or(f64::INFINITY, |hit| hit.t);
                    let ray = Ray { dir, t_max };
                    let crossings =
                        pixel_crossings(translucency, &views, s, ray, cache, &mut stats);
                    blend(
                        translucency,
                        &views,
                        s,
                        dir,
                        &crossings,
                        frame.rgba[i],
                        cache,
                    )
                })
                .collect();
            (row, stats)
        })
        .collect();
    for (y, (row, st)) in rows.into_iter().enumerate() {
        frame.rgba[y * w..(y + 1) * w].copy_from_slice(&row);
        frame.stats += st;
    }
    !stopped.load(Ordering::Relaxed)
}

/// The crossings of every layer on one ray, in order, with each interface kept once: the
/// nearest [`LAYER_CROSSINGS`].
fn pixel_crossings(
    translucency: &Translucency,
    views: &[LayerView],
    s: &RenderSettings,
    ray: Ray,
    cache: &mut CoefficientCache,
    stats: &mut RenderStats,
) -> Vec<LayerCrossing> {
    let Ray { dir, t_max } = ray;
    let mut all = Vec::new();
    for (k, (l, v)) in translucency.layers.iter().zip(views).enumerate() {
        let d = v.to_index.transform_vector3(dir);
        let caster = RayCaster {
            field: l.field(),
            grid: &l.grid,
            filter: s.filter,
            step: None,
            clip: &v.clip,
        };
        let found = caster.crossings(
            v.eye,
            d,
            t_max,
            &mut |cell| cache.get(k, l.field(), cell),
            stats,
        );
        for crossing in found {
            let p = s.camera.eye + dir * crossing.t;
            if crossing.entering
                || crossing.cap
                || !translucency.exit_is_interface(k, v, p, s.filter, cache)
            {
                all.push(LayerCrossing { crossing, layer: k });
            }
        }
    }
    all.sort_by(|a, b| a.crossing.t.total_cmp(&b.crossing.t));
    all.truncate(LAYER_CROSSINGS);
    all
}

/// Front-to-back blending of the shaded crossings over the colour behind them.
fn blend(
    translucency: &Translucency,
    views: &[LayerView],
    s: &RenderSettings,
    dir: DVec3,
    crossings: &[LayerCrossing],
    behind: [u8; 4],
    cache: &mut CoefficientCache,
) -> [u8; 4] {
    let mut colour = DVec3::ZERO;
    let mut transmitted = 1.0;
    for c in crossings {
        let layer = &translucency.layers[c.layer];
        let p = s.camera.eye + dir * c.crossing.t;
        let n = if c.crossing.cap {
            nearest_plane_normal(s, p)
        } else {
            // `pass2::gradient_normal` from the cached cell.
            let pi = views[c.layer].to_index.transform_point3(p);
            let (_, g) = cache.gradient(c.layer, layer.field(), s.filter, pi);
            world_normal(layer.field(), g, dir)
        };
        let mut shading = s.shading;
        shading.colour = layer.layer.label.colour;
        let rgb = shade(&shading, n, dir);
        let alpha = layer.layer.label.opacity;
        colour += transmitted * alpha * unit_rgb(rgb);
        transmitted *= 1.0 - alpha;
    }
    colour += transmitted * unit_rgb(behind);
    let b = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    [b(colour.x), b(colour.y), b(colour.z), 255]
}

fn unit_rgb(c: [u8; 4]) -> DVec3 {
    DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) / 255.0
}

/// The normal of the clipping plane nearest to world point `p` (a cap's plane).
fn nearest_plane_normal(s: &RenderSettings, p: DVec3) -> DVec3 {
    s.clip
        .iter()
        .min_by(|a, b| {
            (a.normal.dot(p) - a.offset)
                .abs()
                .total_cmp(&(b.normal.dot(p) - b.offset).abs())
        })
        .map_or(DVec3::Z, |plane| plane.normal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::label_layers::{label_layers, TranslucentLabel};
    use crate::field::FieldKind;
    use crate::progress::NoProgress;
    use crate::render::Camera;
    use crate::volume::LabelMap;

    const N: usize = 24;

    /// A ball of radius 8 at the grid's centre, cut at x = 11.5: palette index 1 left of the
    /// cut, 2 right of it.
    fn halves() -> LabelMap {
        let c = (N as f64 - 1.0) / 2.0;
        let mut index = vec![0u16; N * N * N];
        for k in 0..N {
            for j in 0..N {
                for i in 0..N {
                    let d = DVec3::new(i as f64 - c, j as f64 - c, k as f64 - c).length();
                    if d <= 8.0 {
                        index[i + N * (j + N * k)] = if (i as f64) < c { 1 } else { 2 };
                    }
                }
            }
        }
        LabelMap {
            dims: [N; 3],
            index,
            values: vec![0, 1, 2],
            counts: vec![0; 3],
        }
    }

    fn layers_of(map: &LabelMap, kind: FieldKind) -> Translucency {
        let labels: Vec<TranslucentLabel> = (1..=2)
            .map(|i| TranslucentLabel {
                index: i,
                value: i as i64,
                colour: [1.0, 0.5, 0.0],
                opacity: 0.5,
            })
            .collect();
        Translucency::new(
            label_layers(map.clone(), DMat4::IDENTITY, &labels, kind, &NoProgress).unwrap(),
        )
    }

    /// The crossings of the ray from `eye` towards `target`.
    fn ray(layers: &Translucency, eye: DVec3, target: DVec3) -> Vec<LayerCrossing> {
        let s = RenderSettings::new(
            1,
            1,
            Camera {
                eye,
                target,
                up: DVec3::Z,
                fov_y_deg: 10.0,
            },
        );
        let views: Vec<LayerView> = layers
            .layers
            .iter()
            .map(|l| LayerView::new(l, &s))
            .collect();
        let dir = (target - eye).normalize();
        let mut stats = RenderStats::default();
        let ray = Ray {
            dir,
            t_max: f64::INFINITY,
        };
        pixel_crossings(
            layers,
            &views,
            &s,
            ray,
            &mut CoefficientCache::new(),
            &mut stats,
        )
    }

    #[test]
    fn touching_labels_show_their_interface_once() {
        for kind in [FieldKind::default(), FieldKind::Smooth { margin: 0.3 }] {
            let layers = layers_of(&halves(), kind);
            let c = (N as f64 - 1.0) / 2.0;
            // Along x: into label 1, across the cut into label 2, out of it: three surfaces.
            let centre = DVec3::splat(c);
            let along = ray(&layers, DVec3::new(-30.0, c, c), centre);
            let seen: Vec<(usize, bool)> = along
                .iter()
                .map(|x| (x.layer, x.crossing.entering))
                .collect();
            assert_eq!(
                seen,
                vec![(0, true), (1, true), (1, false)],
                "{kind:?} {along:?}"
            );
            // Where they meet is the cut (world x = 11.5 less the eye's −30), as label 2's
            // field has it: its smooth field moves the flat face of a half ball a quarter of a
            // voxel out (and label 1's the other way: the two overlap there).
            assert!((along[1].crossing.t - 41.5).abs() < 0.3, "{:?}", along[1]);
            // The other way round: into 2, into 1 across the cut, out of 1.
            let back = ray(&layers, DVec3::new(60.0, c, c), centre);
            let seen: Vec<(usize, bool)> = back
                .iter()
                .map(|x| (x.layer, x.crossing.entering))
                .collect();
            assert_eq!(seen, vec![(1, true), (0, true), (0, false)], "{kind:?}");
            // Along the cut (y), each label alone: in and out of one of them.
            let across = ray(
                &layers,
                DVec3::new(c - 3.0, -30.0, c),
                DVec3::new(c - 3.0, c, c),
            );
            let seen: Vec<(usize, bool)> = across
                .iter()
                .map(|x| (x.layer, x.crossing.entering))
                .collect();
            assert_eq!(seen, vec![(0, true), (0, false)], "{kind:?}");
            // From inside label 1: its exit across the cut is the interface, drawn as label
            // 2's entry; then out of 2.
            let inside = ray(&layers, DVec3::new(c - 4.0, c, c), DVec3::new(40.0, c, c));
            let seen: Vec<(usize, bool)> = inside
                .iter()
                .map(|x| (x.layer, x.crossing.entering))
                .collect();
            assert_eq!(seen, vec![(1, true), (1, false)], "{kind:?}");
        }
    }

    /// A composite stopped part way leaves the rows it did not reach as they were, says so, and
    /// the rows it did reach are those of the whole composite.
    #[test]
    fn a_stopped_composite_leaves_the_rest_of_the_frame() {
        let layers = layers_of(&halves(), FieldKind::default());
        let c = (N as f64 - 1.0) / 2.0;
        let s = RenderSettings::new(
            24,
            24,
            Camera {
                eye: DVec3::new(c, -40.0, c),
                target: DVec3::splat(c),
                up: DVec3::Z,
                fov_y_deg: 30.0,
            },
        );
        let blank = crate::render::Frame::background(&s, false);
        let mut whole = blank.clone();
        assert!(composite_while(&mut whole, &layers, &s, &|| true));
        assert_ne!(whole.rgba, blank.rgba, "the layers drew nothing");
        let mut none = blank.clone();
        assert!(!composite_while(&mut none, &layers, &s, &|| false));
        assert_eq!(none.rgba, blank.rgba);
        // Stopped after a few rows (taken in parallel, in no set order).
        let rows = std::sync::atomic::AtomicUsize::new(0);
        let mut part = blank.clone();
        let done = composite_while(&mut part, &layers, &s, &|| {
            rows.fetch_add(1, Ordering::Relaxed) < 6
        });
        assert!(!done);
        for y in 0..24 {
            let row = |f: &crate::render::Frame| f.rgba[y * 24..(y + 1) * 24].to_vec();
            assert!(
                row(&part) == row(&whole) || row(&part) == row(&blank),
                "row {y}"
            );
        }
    }
}
