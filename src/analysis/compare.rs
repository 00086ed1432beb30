//! GPU-vs-CPU agreement (SPEC §7): how far two frames of the same settings are apart, and the
//! documented thresholds `tricast compare` and the GPU tests hold the GPU to.

use crate::render::Frame;

/// Share of pixels whose hit/miss must agree.
pub const MIN_HIT_AGREEMENT: f64 = 0.99;
/// Distance in voxels within which two hit points agree.
pub const HIT_TOLERANCE: f64 = 0.01;
/// Share of the pixels both frames hit whose hit points must agree within [`HIT_TOLERANCE`]. A
/// share, not a mean, as for the colours: the interpolating modes make threshold decisions per
/// pixel (is a neighbour's hit point continuous with this one?), and hit points 1e-4 voxel apart
/// can fall on either side of one, so an isolated pixel may take the other path and land on the
/// other side of a depth step, voxels away. A systematic error moves every pixel.
pub const MIN_HIT_POINT_AGREEMENT: f64 = 0.99;
/// Share of pixels whose colours must agree within 2/255.
pub const MIN_COLOUR_AGREEMENT: f64 = 0.98;

/// How far two frames of the same settings are apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameDiff {
    pub hit_agreement: f64,
    pub mean_hit_diff: f64,
    pub max_hit_diff: f64,
    /// Share of the pixels both hit whose hit points lie within [`HIT_TOLERANCE`].
    pub hit_point_agreement: f64,
    pub colour_agreement: f64,
    pub max_colour_diff: u8,
    /// Share of the pixels both frames hit where their labels agree (frames with labels only;
    /// reported, not thresholded: the label colours are part of the colour check).
    pub label_agreement: Option<f64>,
}

/// Compare frames; `to_index` measures hit-point distances in voxels.
pub fn frame_diff(a: &Frame, b: &Frame, to_index: &glam::DMat4) -> FrameDiff {
    let n = a.hits.len().max(1) as f64;
    let mut agree = 0usize;
    let (mut sum, mut max, mut both, mut within) = (0.0f64, 0.0f64, 0usize, 0usize);
    for (ha, hb) in a.hits.iter().zip(&b.hits) {
        match (ha, hb) {
            (Some(x), Some(y)) => {
                agree += 1;
                both += 1;
                let d = to_index.transform_vector3(x.point - y.point).length();
                sum += d;
                max = max.max(d);
                within += usize::from(d <= HIT_TOLERANCE);
            }
            (None, None) => agree += 1,
            _ => {}
        }
    }
    let mut close = 0usize;
    let mut max_c = 0u8;
    for (ca, cb) in a.rgba.iter().zip(&b.rgba) {
        let d = (0..3).map(|c| ca[c].abs_diff(cb[c])).max().unwrap_or(0);
        max_c = max_c.max(d);
        if d <= 2 {
            close += 1;
        }
    }
    let label_agreement = (!a.labels.is_empty() && !b.labels.is_empty()).then(|| {
        let (mut same, mut both) = (0usize, 0usize);
        for i in 0..a.hits.len().min(b.hits.len()) {
            if a.hits[i].is_some() && b.hits[i].is_some() {
                both += 1;
                if a.labels.get(i) == b.labels.get(i) {
                    same += 1;
                }
            }
        }
        same as f64 / both.max(1) as f64
    });
    FrameDiff {
        label_agreement,
        hit_agreement: agree as f64 / n,
        mean_hit_diff: if both > 0 { sum / both as f64 } else { 0.0 },
        max_hit_diff: max,
        hit_point_agreement: if both > 0 {
            within as f64 / both as f64
        } else {
            1.0
        },
        colour_agreement: close as f64 / n,
        max_colour_diff: max_c,
    }
}

impl FrameDiff {
    pub fn passes(&self) -> bool {
        self.hit_agreement >= MIN_HIT_AGREEMENT
            && self.hit_point_agreement >= MIN_HIT_POINT_AGREEMENT
            && self.colour_agreement >= MIN_COLOUR_AGREEMENT
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Hit, RenderStats};
    use glam::{DMat4, DVec3};

    /// A 20×10 frame whose pixel i hits at x = i + offset(i) (pixels 0..150) or misses.
    fn frame(offset: impl Fn(usize) -> f64) -> Frame {
        let n = 200;
        let hits: Vec<Option<Hit>> = (0..n)
            .map(|i| {
                (i < 150).then(|| Hit {
                    t: 1.0,
                    point: DVec3::new(i as f64 + offset(i), 0.0, 0.0),
                })
            })
            .collect();
        Frame {
            width: 20,
            height: 10,
            hits,
            normals: vec![DVec3::Z; n],
            rgba: vec![[10, 20, 30, 255]; n],
            labels: Vec::new(),
            stats: RenderStats::default(),
            timings: Vec::new(),
        }
    }

    #[test]
    fn an_isolated_path_flip_passes_a_systematic_shift_fails() {
        let reference = frame(|_| 0.0);
        let id = DMat4::IDENTITY;
        // One pixel of 150 lands 6 voxels away (another side of a depth step).
        let d = frame_diff(
            &frame(|i| if i == 70 { 6.0 } else { 1e-4 }),
            &reference,
            &id,
        );
        assert!(d.passes(), "{d:?}");
        assert!((d.max_hit_diff - 6.0).abs() < 1e-9);
        assert!(d.mean_hit_diff > HIT_TOLERANCE);
        assert!((d.hit_point_agreement - 149.0 / 150.0).abs() < 1e-12);
        // Every pixel 0.02 voxel off: fails, though hits and colours agree.
        let d = frame_diff(&frame(|_| 0.02), &reference, &id);
        assert_eq!((d.hit_agreement, d.colour_agreement), (1.0, 1.0));
        assert_eq!(d.hit_point_agreement, 0.0);
        assert!(!d.passes());
        // Two pixels of 150 (1.3 %) far off: fails.
        let d = frame_diff(
            &frame(|i| if i % 75 == 3 { 2.0 } else { 0.0 }),
            &reference,
            &id,
        );
        assert!(!d.passes(), "{d:?}");
    }
}
