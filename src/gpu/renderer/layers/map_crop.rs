//! The part of the label map the translucent layers' rays reach, as the shaders read it
//! (`layer_map`: palette indices, two per word), and the world corners of a layer's grid.

use crate::field::label_layers::LabelLayer;
use crate::field::Field;
use crate::volume::LabelMap;
use glam::{DMat4, DVec3};

/// The voxels `start .. end` of a label map (its index space) that the layers' grids reach.
pub(super) struct MapCrop {
    start: [usize; 3],
    end: [usize; 3],
}

impl MapCrop {
    /// The map voxels nearest to any point of the layers' grids (`to_map`: world → map index).
    pub(super) fn around(layers: &[&LabelLayer], map: &LabelMap, to_map: &DMat4) -> MapCrop {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for l in layers {
            for c in grid_corners(&l.field) {
                let p = to_map.transform_point3(c);
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
        let start = std::array::from_fn(|a| {
            let v = (lo[a] - 1.0).floor();
            if v.is_finite() {
                v.clamp(0.0, map.dims[a] as f64) as usize
            } else {
                0
            }
        });
        let end: [usize; 3] = std::array::from_fn(|a| {
            let v = (hi[a] + 2.0).ceil();
            if v.is_finite() {
                v.clamp(0.0, map.dims[a] as f64) as usize
            } else {
                0
            }
        });
        MapCrop {
            start,
            end: std::array::from_fn(|a| end[a].max(start[a])),
        }
    }

    pub(super) fn dims(&self) -> [usize; 3] {
        std::array::from_fn(|a| self.end[a] - self.start[a])
    }

    pub(super) fn start_f64(&self) -> DVec3 {
        DVec3::new(
            self.start[0] as f64,
            self.start[1] as f64,
            self.start[2] as f64,
        )
    }

    /// The crop's palette indices, two 16-bit indices per word (the shaders' `layer_map`).
    pub(super) fn packed(&self, map: &LabelMap) -> Vec<u32> {
        let [s, e] = [self.start, self.end];
        let mut index = Vec::with_capacity(self.dims().iter().product());
        for k in s[2]..e[2] {
            for j in s[1]..e[1] {
                let row = map.dims[0] * (j + map.dims[1] * k);
                index.extend_from_slice(&map.index[row + s[0]..row + e[0]]);
            }
        }
        index
            .chunks(2)
            .map(|p| p[0] as u32 | (p.get(1).copied().unwrap_or(0) as u32) << 16)
            .collect()
    }
}

/// The world corners of `field`'s grid.
pub(super) fn grid_corners(field: &Field) -> [DVec3; 8] {
    let hi = DVec3::new(
        (field.dims[0] - 1) as f64,
        (field.dims[1] - 1) as f64,
        (field.dims[2] - 1) as f64,
    );
    std::array::from_fn(|c| {
        let pick = |bit: usize, v: f64| if c & bit != 0 { v } else { 0.0 };
        field
            .affine
            .transform_point3(DVec3::new(pick(1, hi.x), pick(2, hi.y), pick(4, hi.z)))
    })
}
