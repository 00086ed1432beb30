//! GPU-vs-CPU agreement (SPEC §7): how far two frames of the same settings are apart, and the
//! documented thresholds `tricast compare` and the GPU tests hold the GPU to.

use crate::render::Frame;

/// Share of pixels whose hit/miss must agree.
pub const MIN_HIT_AGREEMENT: f64 = 0.99;
/// Mean distance between the two hit points where both hit, in voxels.
pub const MAX_MEAN_HIT_DIFF: f64 = 0.01;
/// Share of pixels whose colours must agree within 2/255.
pub const MIN_COLOUR_AGREEMENT: f64 = 0.98;

/// How far two frames of the same settings are apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameDiff {
    pub hit_agreement: f64,
    pub mean_hit_diff: f64,
    pub max_hit_diff: f64,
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
    let (mut sum, mut max, mut both) = (0.0f64, 0.0f64, 0usize);
    for (ha, hb) in a.hits.iter().zip(&b.hits) {
        match (ha, hb) {
            (Some(x), Some(y)) => {
                agree += 1;
                both += 1;
                let d = to_index.transform_vector3(x.point - y.point).length();
                sum += d;
                max = max.max(d);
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
        colour_agreement: close as f64 / n,
        max_colour_diff: max_c,
    }
}

impl FrameDiff {
    pub fn passes(&self) -> bool {
        self.hit_agreement >= MIN_HIT_AGREEMENT
            && self.mean_hit_diff <= MAX_MEAN_HIT_DIFF
            && self.colour_agreement >= MIN_COLOUR_AGREEMENT
    }
}
