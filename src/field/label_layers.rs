//! Labels drawn translucent: each gets a field of its own, of the mask `label == value` cropped
//! to the label's bounding box (plus [`LAYER_MARGIN`] voxels), so a layer costs its own surface,
//! not another whole grid. The opaque labels keep one union field (`field::Field` of the
//! remaining selection, [`LabelMap::without`]); the renderers composite the layers' crossings in
//! front of it (`cpu::composite`, the GPU's passes 3–4). [`LayerCache`] keeps the fields made
//! for the next selection. Units as in the parent module.

use super::{memory, Field, FieldKind};
use crate::progress::{check, Cancelled, Progress};
use crate::volume::{LabelMap, Mask};
use glam::{DMat4, DVec3};

/// Voxels kept around a label's bounding box, so the cropped field is the one the whole grid
/// would give. Measured on a ball of radius 3 with its low side 2 voxels from the grid's edge:
/// with 2, 3 or 4 voxels beyond its high side the smooth field's second round already differs
/// (1e-3 voxel at the surface, 0.03 at the band's far edge), with 5 or more it is the same bit
/// for bit; 7 leaves room, since why the high side needs more than the low one is not known.
pub const LAYER_MARGIN: usize = 7;

/// A label drawn translucent, before its field is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TranslucentLabel {
    /// Palette index in the label map.
    pub index: u16,
    /// The label's value in the file.
    pub value: i64,
    pub colour: [f64; 3],
    /// In (0, 1).
    pub opacity: f64,
}

/// A translucent label with its own field.
#[derive(Debug, Clone)]
pub struct LabelLayer {
    pub label: TranslucentLabel,
    pub field: Field,
}

/// The translucent labels' fields with the map of every visible label, which tells where one
/// label's surface is an interface with another's.
#[derive(Debug, Clone)]
pub struct LabelLayers {
    pub layers: Vec<LabelLayer>,
    /// Palette index per voxel of every visible label, opaque or translucent (0 elsewhere).
    pub map: LabelMap,
    /// The map's index → world.
    pub affine: DMat4,
}

/// Voxel bounds `[lo, hi]` (inclusive) of each palette index of `map`; `None` for an index with
/// no voxel.
pub fn index_bounds(map: &LabelMap) -> Vec<Option<([usize; 3], [usize; 3])>> {
    let mut bounds: Vec<Option<([usize; 3], [usize; 3])>> = vec![None; map.values.len()];
    let [nx, ny, nz] = map.dims;
    for k in 0..nz {
        for j in 0..ny {
            let row = &map.index[nx * (j + ny * k)..nx * (j + ny * k + 1)];
            for (i, &l) in row.iter().enumerate() {
                if l == 0 {
                    continue;
                }
                let b = &mut bounds[l as usize];
                let v = [i, j, k];
                *b = Some(match *b {
                    None => (v, v),
                    Some((lo, hi)) => (
                        [lo[0].min(i), lo[1].min(j), lo[2].min(k)],
                        [hi[0].max(i), hi[1].max(j), hi[2].max(k)],
                    ),
                });
            }
        }
    }
    bounds
}

/// The voxel range `[start, end)` of a label's crop: its `bounds` grown by [`LAYER_MARGIN`]
/// within a map of `dims`.
fn crop(dims: [usize; 3], bounds: ([usize; 3], [usize; 3])) -> ([usize; 3], [usize; 3]) {
    let (lo, hi) = bounds;
    let start = std::array::from_fn(|a| lo[a].saturating_sub(LAYER_MARGIN));
    let end = std::array::from_fn(|a| (hi[a] + LAYER_MARGIN + 1).min(dims[a]));
    (start, end)
}

/// Surface voxels of each palette index of `map` (a voxel with a 6-neighbour of another index,
/// or on the map's border), z-slabs in parallel.
fn index_surfaces(map: &LabelMap) -> Vec<usize> {
    use rayon::prelude::*;
    let [nx, ny, nz] = map.dims;
    let at = |i: usize, j: usize, k: usize| map.index[i + nx * (j + ny * k)];
    (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut n = vec![0usize; map.values.len()];
            for j in 0..ny {
                for i in 0..nx {
                    let l = at(i, j, k);
                    if l == 0 {
                        continue;
                    }
                    let border =
                        i == 0 || j == 0 || k == 0 || i + 1 == nx || j + 1 == ny || k + 1 == nz;
                    if border
                        || at(i - 1, j, k) != l
                        || at(i + 1, j, k) != l
                        || at(i, j - 1, k) != l
                        || at(i, j + 1, k) != l
                        || at(i, j, k - 1) != l
                        || at(i, j, k + 1) != l
                    {
                        if let Some(c) = n.get_mut(l as usize) {
                            *c += 1;
                        }
                    }
                }
            }
            n
        })
        .reduce(
            || vec![0; map.values.len()],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        )
}

/// Peak bytes of [`label_layers`] for `labels` of `map`: [`label_fields_peak`] of their
/// palette indices.
pub fn layers_peak(map: &LabelMap, labels: &[TranslucentLabel], kind: FieldKind) -> u64 {
    let indices: Vec<u16> = labels.iter().map(|l| l.index).collect();
    label_fields_peak(map, &indices, kind)
}

/// Peak bytes of a field of `kind` for each palette index of `indices` of `map`: the fields
/// made so far (each kept, at four bytes per active voxel) plus the largest crop's own
/// preprocessing ([`memory::preprocessing_peak`]), plus the map (two bytes per voxel).
pub fn label_fields_peak(map: &LabelMap, indices: &[u16], kind: FieldKind) -> u64 {
    let bounds = index_bounds(map);
    let surfaces = index_surfaces(map);
    let mut kept = 0u64;
    let mut largest = 0u64;
    for &index in indices {
        let i = index as usize;
        let Some(b) = bounds.get(i).copied().flatten() else {
            continue;
        };
        let (start, end) = crop(map.dims, b);
        let dims: [usize; 3] = std::array::from_fn(|a| end[a] - start[a]);
        let surface = surfaces.get(i).copied().unwrap_or(0);
        let padded: u64 = dims.iter().map(|&d| (d + 2 * super::PAD) as u64).product();
        kept += 4 * (surface as u64 * memory::ACTIVE_VOXELS_PER_SURFACE_VOXEL).min(padded);
        largest = largest.max(memory::preprocessing_peak(
            dims,
            1,
            kind,
            false,
            Some(surface),
        ));
    }
    kept + largest + 2 * map.index.len() as u64
}

/// Refuse translucent labels whose fields cannot fit in the memory available.
pub fn check_layers(
    map: &LabelMap,
    labels: &[TranslucentLabel],
    kind: FieldKind,
) -> Result<(), String> {
    let need = layers_peak(map, labels, kind);
    let what = format!(
        "{} translucent label{} with the {} field (a field each)",
        labels.len(),
        if labels.len() == 1 { "" } else { "s" },
        kind.name()
    );
    memory::check_fits(need, memory::available_memory()?, &what)
}

/// The mask of palette index `index` of `map` (whose voxels lie in `bounds`), cropped to the
/// bounds grown by [`LAYER_MARGIN`] within the map; `affine` is the map's index → world.
pub fn label_mask(
    map: &LabelMap,
    affine: DMat4,
    index: u16,
    bounds: ([usize; 3], [usize; 3]),
) -> Mask {
    let (start, end) = crop(map.dims, bounds);
    let dims: [usize; 3] = std::array::from_fn(|a| end[a] - start[a]);
    let mut inside = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for k in start[2]..end[2] {
        for j in start[1]..end[1] {
            let row = map.dims[0] * (j + map.dims[1] * k);
            inside.extend(
                map.index[row + start[0]..row + end[0]]
                    .iter()
                    .map(|&l| l == index),
            );
        }
    }
    let offset = DVec3::new(start[0] as f64, start[1] as f64, start[2] as f64);
    Mask {
        dims,
        inside,
        affine: affine * DMat4::from_translation(offset),
    }
}

/// The field of each translucent label (in the order given), each of its own cropped mask of
/// `map` (every visible label; `affine` its index → world).
pub fn label_layers(
    map: LabelMap,
    affine: DMat4,
    labels: &[TranslucentLabel],
    kind: FieldKind,
    progress: &dyn Progress,
) -> Result<LabelLayers, Cancelled> {
    let bounds = index_bounds(&map);
    let mut layers = Vec::with_capacity(labels.len());
    for &label in labels {
        check(progress)?;
        let Some(b) = bounds.get(label.index as usize).copied().flatten() else {
            continue;
        };
        let mask = label_mask(&map, affine, label.index, b);
        let field = Field::from_owned_mask_with(mask, kind, progress)?;
        layers.push(LabelLayer { label, field });
    }
    Ok(LabelLayers {
        layers,
        map,
        affine,
    })
}

/// The fields of translucent labels made before, kept for the next selection of the same
/// labels (the viewer's restyles: a label moved between translucent and opaque makes only the
/// fields not made yet). A field is found by what it was made from: its kind and its own cropped
/// mask (dims, affine and voxels), so another file or another label map never matches. Holds at
/// most [`LayerCache::MAX_BYTES`] of fields, the oldest dropped first.
#[derive(Debug, Default)]
pub struct LayerCache {
    entries: std::collections::VecDeque<CachedLayer>,
    bytes: usize,
}

#[derive(Debug)]
struct CachedLayer {
    key: u64,
    kind: FieldKind,
    mask: Mask,
    field: Field,
}

impl LayerCache {
    /// The most bytes of fields kept.
    pub const MAX_BYTES: usize = 512 << 20;

    /// [`label_layers`], taking from `cache` the fields it already holds and keeping the new
    /// ones there; the lock is held only to look up and to insert. Also returns how many fields
    /// were made (not found).
    pub fn label_layers(
        cache: &std::sync::Mutex<LayerCache>,
        map: LabelMap,
        affine: DMat4,
        labels: &[TranslucentLabel],
        kind: FieldKind,
        progress: &dyn Progress,
    ) -> Result<(LabelLayers, usize), Cancelled> {
        let bounds = index_bounds(&map);
        let mut layers = Vec::with_capacity(labels.len());
        let mut made = 0;
        for &label in labels {
            check(progress)?;
            let Some(b) = bounds.get(label.index as usize).copied().flatten() else {
                continue;
            };
            let mask = label_mask(&map, affine, label.index, b);
            let key = mask_key(&mask);
            let found = cache.lock().ok().and_then(|c| c.find(key, kind, &mask));
            let field = match found {
                Some(f) => f,
                None => {
                    let f = Field::from_mask_with(&mask, kind, progress)?;
                    made += 1;
                    if let Ok(mut c) = cache.lock() {
                        c.insert(key, kind, mask, f.clone());
                    }
                    f
                }
            };
            layers.push(LabelLayer { label, field });
        }
        Ok((
            LabelLayers {
                layers,
                map,
                affine,
            },
            made,
        ))
    }

    /// Whether the cache holds the field of every label of `labels` (of `map`) for `kind`.
    pub fn holds(
        &self,
        map: &LabelMap,
        affine: DMat4,
        labels: &[TranslucentLabel],
        kind: FieldKind,
    ) -> bool {
        let bounds = index_bounds(map);
        labels.iter().all(|l| {
            bounds
                .get(l.index as usize)
                .copied()
                .flatten()
                .is_none_or(|b| {
                    let mask = label_mask(map, affine, l.index, b);
                    self.find(mask_key(&mask), kind, &mask).is_some()
                })
        })
    }

    fn find(&self, key: u64, kind: FieldKind, mask: &Mask) -> Option<Field> {
        self.entries
            .iter()
            .find(|e| {
                e.key == key
                    && e.kind == kind
                    && e.mask.dims == mask.dims
                    && e.mask.affine == mask.affine
                    && e.mask.inside == mask.inside
            })
            .map(|e| e.field.clone())
    }

    fn insert(&mut self, key: u64, kind: FieldKind, mask: Mask, field: Field) {
        let bytes = field.values.bytes() + mask.inside.len();
        if bytes > Self::MAX_BYTES {
            return;
        }
        while self.bytes + bytes > Self::MAX_BYTES {
            let Some(old) = self.entries.pop_front() else {
                break;
            };
            self.bytes -= old.field.values.bytes() + old.mask.inside.len();
        }
        self.bytes += bytes;
        self.entries.push_back(CachedLayer {
            key,
            kind,
            mask,
            field,
        });
    }
}

/// A hash of a mask's dims, affine and voxels (an index; [`LayerCache`] compares the masks too).
fn mask_key(mask: &Mask) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    mask.dims.hash(&mut h);
    for v in mask.affine.to_cols_array() {
        v.to_bits().hash(&mut h);
    }
    mask.inside.hash(&mut h);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::PAD;
    use crate::progress::NoProgress;

    const N: usize = 20;

    /// A 20³ map: label index 1 a ball of radius 3 at (5, 6, 7), index 2 a slab x ≥ 16.
    fn map() -> LabelMap {
        let mut index = vec![0u16; N * N * N];
        for k in 0..N {
            for j in 0..N {
                for i in 0..N {
                    let d = DVec3::new(i as f64 - 5.0, j as f64 - 6.0, k as f64 - 7.0).length();
                    index[i + N * (j + N * k)] = if d <= 3.0 {
                        1
                    } else if i >= 16 {
                        2
                    } else {
                        0
                    };
                }
            }
        }
        LabelMap {
            dims: [N; 3],
            index,
            values: vec![0, 5, 8],
            counts: vec![0, 0, 0],
        }
    }

    #[test]
    fn bounds_and_crops() {
        let m = map();
        let b = index_bounds(&m);
        assert_eq!(b[0], None);
        assert_eq!(b[1], Some(([2, 3, 4], [8, 9, 10])));
        assert_eq!(b[2], Some(([16, 0, 0], [19, 19, 19])));
        let affine = DMat4::from_scale(DVec3::new(1.0, 2.0, 3.0));
        let ball = label_mask(&m, affine, 1, b[1].unwrap());
        // Grown by 7, clamped to the map: x 0..16 (2 − 7 → 0), y 0..17, z 0..18.
        assert_eq!(ball.dims, [16, 17, 18]);
        let slab = label_mask(&m, affine, 2, b[2].unwrap());
        assert_eq!(slab.dims, [11, 20, 20]);
        // Slab voxel (0, 0, 0) is map voxel (9, 0, 0), at world x = 9.
        let w = slab.affine.transform_point3(DVec3::ZERO);
        assert_eq!(w, DVec3::new(9.0, 0.0, 0.0));
        assert!(!slab.inside[6] && slab.inside[7]);
        assert_eq!(slab.inside.iter().filter(|&&v| v).count(), 4 * N * N);
        assert_eq!(
            ball.inside.iter().filter(|&&v| v).count(),
            m.index.iter().filter(|&&l| l == 1).count()
        );
    }

    #[test]
    fn a_cropped_layer_has_the_whole_grids_field() {
        let m = map();
        let label = TranslucentLabel {
            index: 1,
            value: 5,
            colour: [1.0, 0.0, 0.0],
            opacity: 0.5,
        };
        for kind in [FieldKind::default(), FieldKind::Smooth { margin: 0.3 }] {
            let layers = label_layers(m.clone(), DMat4::IDENTITY, &[label], kind, &NoProgress)
                .unwrap()
                .layers;
            assert_eq!(layers.len(), 1);
            let whole = Field::from_mask(
                &Mask {
                    dims: m.dims,
                    inside: m.index.iter().map(|&l| l == 1).collect(),
                    affine: DMat4::IDENTITY,
                },
                kind,
            );
            let layer = &layers[0].field;
            assert!(layer.dims[0] < whole.dims[0]);
            assert_eq!(layer.inside_bounds_world(), whole.inside_bounds_world());
            // The values on the voxels within 3 of the ball's surface, worst by distance.
            let mut compared = 0;
            let mut worst = [0.0f64; 4];
            for k in 0..13 {
                for j in 0..14 {
                    for i in 0..13 {
                        let d = DVec3::new(i as f64 - 5.0, j as f64 - 6.0, k as f64 - 7.0);
                        if (d.length() - 3.0).abs() > 3.0 {
                            continue;
                        }
                        let a = whole.get(i + PAD, j + PAD, k + PAD);
                        let b = layer.get(i + PAD, j + PAD, k + PAD);
                        let shell = ((d.length() - 3.0).abs()) as usize;
                        worst[shell] = worst[shell].max((a - b).abs());
                        compared += 1;
                    }
                }
            }
            assert!(compared > 500, "{compared}");
            // The same field (see LAYER_MARGIN).
            for (shell, w) in worst.iter().enumerate() {
                assert!(
                    *w <= 1e-6,
                    "{kind:?}: {w} at {shell} voxels from the surface"
                );
            }
        }
    }

    /// A cached field is the one made afresh; a label made before is not made again, another
    /// kind or a changed mask is.
    #[test]
    fn the_cache_gives_the_fields_made_before() {
        let m = map();
        let label = |index: u16| TranslucentLabel {
            index,
            value: index as i64,
            colour: [1.0, 0.0, 0.0],
            opacity: 0.5,
        };
        let cache = std::sync::Mutex::new(LayerCache::default());
        let kind = FieldKind::default();
        let made = |m: &LabelMap, labels: &[TranslucentLabel], kind| {
            let (layers, made) = LayerCache::label_layers(
                &cache,
                m.clone(),
                DMat4::IDENTITY,
                labels,
                kind,
                &NoProgress,
            )
            .unwrap();
            (layers.layers, made)
        };
        let (first, n) = made(&m, &[label(1)], kind);
        assert_eq!(n, 1);
        let (both, n) = made(&m, &[label(1), label(2)], kind);
        assert_eq!(n, 1, "label 1 was made before");
        assert_eq!(both[0].field.values.bytes(), first[0].field.values.bytes());
        let fresh = label_layers(
            m.clone(),
            DMat4::IDENTITY,
            &[label(1), label(2)],
            kind,
            &NoProgress,
        )
        .unwrap()
        .layers;
        for (a, b) in both.iter().zip(&fresh) {
            assert_eq!(a.field.dims, b.field.dims);
            for k in 0..a.field.dims[2] {
                for j in 0..a.field.dims[1] {
                    for i in 0..a.field.dims[0] {
                        assert_eq!(a.field.get(i, j, k), b.field.get(i, j, k));
                    }
                }
            }
        }
        assert!(cache
            .lock()
            .unwrap()
            .holds(&m, DMat4::IDENTITY, &[label(1), label(2)], kind));
        let (_, n) = made(&m, &[label(1)], FieldKind::Smooth { margin: 0.3 });
        assert_eq!(n, 1, "another kind");
        // One voxel more of label 1: its mask changed, label 2's did not.
        let mut edited = m.clone();
        let v = 5 + N * (6 + N * 10);
        assert_eq!(edited.index[v], 1);
        edited.index[v + N * N] = 1;
        assert!(!cache
            .lock()
            .unwrap()
            .holds(&edited, DMat4::IDENTITY, &[label(1)], kind));
        let (_, n) = made(&edited, &[label(1), label(2)], kind);
        assert_eq!(n, 1);
    }

    /// The layers' memory: the ball's crop (its bounds grown by the margin within the map),
    /// its surface voxels counted as the brute force does, and the map the compositor keeps.
    #[test]
    fn the_layers_peak_counts_the_crops_and_their_surfaces() {
        let m = map();
        let label = |index: u16| TranslucentLabel {
            index,
            value: m.values[index as usize],
            colour: [1.0; 3],
            opacity: 0.5,
        };
        let at = |i: i64, j: i64, k: i64| -> u16 {
            let n = N as i64;
            if (0..n).contains(&i) && (0..n).contains(&j) && (0..n).contains(&k) {
                m.index[(i + n * (j + n * k)) as usize]
            } else {
                0
            }
        };
        let mut surface = 0u64;
        for k in 0..N as i64 {
            for j in 0..N as i64 {
                for i in 0..N as i64 {
                    let face = [
                        (1, 0, 0),
                        (-1, 0, 0),
                        (0, 1, 0),
                        (0, -1, 0),
                        (0, 0, 1),
                        (0, 0, -1),
                    ]
                    .iter()
                    .any(|&(a, b, c)| at(i + a, j + b, k + c) != 1);
                    surface += u64::from(at(i, j, k) == 1 && face);
                }
            }
        }
        assert!(surface > 20, "{surface}");
        // Bounds [2, 3, 4]–[8, 9, 10] grown by 7 within 20³: [0, 0, 0]–[16, 17, 18).
        let crop = [16, 17, 18];
        let padded: u64 = crop.iter().map(|&d| (d + 2 * PAD) as u64).product();
        let kind = FieldKind::default();
        let kept = 4 * (surface * memory::ACTIVE_VOXELS_PER_SURFACE_VOXEL).min(padded);
        let own = memory::preprocessing_peak(crop, 1, kind, false, Some(surface as usize));
        let map_bytes = 2 * (N * N * N) as u64;
        assert_eq!(layers_peak(&m, &[label(1)], kind), kept + own + map_bytes);
        // Two layers keep both fields and need the larger crop's own peak.
        let both = layers_peak(&m, &[label(1), label(2)], kind);
        assert!(both >= layers_peak(&m, &[label(2)], kind) + kept, "{both}");
    }
}
