//! A scene that draws one share of its field's cells (`field::share`, for the depth composite
//! of `render::nearest_of`): the frame settings under which its frame is exactly its part of
//! the whole frame, checked before every frame.
//!
//! The share's renderer finds the roots of its own candidate cells as the whole renderer does,
//! pixel by pixel. What it cannot do is what reads beyond a pixel's own ray or beyond its own
//! bricks: the interpolating and constant-step modes (neighbouring pixels, samples carried
//! across cells), image-space normals (neighbouring pixels' hits), clipping caps and rays that
//! start inside the volume's box (the side a ray starts on, which the GPU knows only near the
//! bricks it holds), and translucent labels (every crossing of every share).

use crate::field::Field;
use crate::render::{Mode, NormalMethod, RenderSettings};
use glam::{DMat4, DVec3};

/// What the checks of a share-drawing scene need of its field.
#[derive(Debug, Clone)]
pub(super) struct DrawnShare {
    /// World → field index, and the field's last voxel index (its box is `0 ..= hi`).
    to_index: DMat4,
    hi: DVec3,
}

impl DrawnShare {
    pub(super) fn new(field: &Field) -> DrawnShare {
        let d = field.dims.map(|n| (n - 1) as f64);
        DrawnShare {
            to_index: field.world_to_index(),
            hi: DVec3::from_array(d),
        }
    }

    /// Why a frame of `s` drawn from this share would not be its part of the whole frame, if
    /// it would not.
    pub(super) fn refusal(&self, s: &RenderSettings, translucent: bool) -> Option<String> {
        let why = if s.mode != Mode::Full {
            format!(
                "mode {}: a frame drawn in shares of the bricks is drawn in mode full (the other modes read neighbouring pixels)",
                s.mode.name()
            )
        } else if s.normals == NormalMethod::Image {
            "image-space normals read the neighbouring pixels' hits, which other shares may hold: use gradient normals".to_string()
        } else if !s.clip.is_empty() {
            "clipping planes: a share's renderer cannot tell a cap in another share's bricks"
                .to_string()
        } else if translucent {
            "translucent labels: every share would have to composite every crossing".to_string()
        } else {
            let eye = self.to_index.transform_point3(s.camera.eye);
            if eye.cmpge(DVec3::ZERO).all() && eye.cmple(self.hi).all() {
                "the eye is inside the volume's box: a share's renderer knows which side a ray starts on only near its own bricks".to_string()
            } else {
                return None;
            }
        };
        Some(format!("not drawn in shares of the bricks: {why}"))
    }
}
