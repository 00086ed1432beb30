//! Progressive refinement (the paper's interactive use): while the camera moves, a cheap mode at
//! a resolution that keeps frames within a time budget; once it rests, one full-quality frame.

use crate::render::Mode;

/// How good the frame on screen is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quality {
    pub mode: Mode,
    /// Render resolution as a fraction of the view's size (1 = one ray budget per pixel).
    pub scale: f64,
}

/// Decides the next frame's mode and resolution from motion and measured frame times.
#[derive(Debug, Clone)]
pub struct Refinement {
    /// Mode while moving (coarse3 or hit-interp-edges in the paper's spirit).
    pub moving_mode: Mode,
    /// Mode once the camera rests.
    pub resting_mode: Mode,
    /// Target milliseconds per frame while moving.
    pub budget_ms: f64,
    /// Seconds without camera change before the view counts as resting.
    pub rest_after: f64,
    /// Smallest resolution scale while moving.
    pub min_scale: f64,
    /// Measured milliseconds per megapixel of the moving mode (exponential average).
    moving_ms_per_mpix: Option<f64>,
}

impl Default for Refinement {
    fn default() -> Self {
        Refinement {
            moving_mode: Mode::Coarse3,
            resting_mode: Mode::Full,
            budget_ms: 40.0,
            rest_after: 0.15,
            min_scale: 0.25,
            moving_ms_per_mpix: None,
        }
    }
}

impl Refinement {
    /// The quality to render next: `idle_seconds` since the camera or settings last changed,
    /// `pixels` the view's size at scale 1.
    pub fn next(&self, idle_seconds: f64, pixels: usize) -> Quality {
        if idle_seconds >= self.rest_after {
            return Quality {
                mode: self.resting_mode,
                scale: 1.0,
            };
        }
        let scale = match self.moving_ms_per_mpix {
            // Time grows with the pixel count, i.e. with scale².
            Some(ms) if ms > 0.0 && pixels > 0 => {
                let full_ms = ms * pixels as f64 / 1e6;
                (self.budget_ms / full_ms).sqrt().clamp(self.min_scale, 1.0)
            }
            _ => 0.5,
        };
        Quality {
            mode: self.moving_mode,
            scale,
        }
    }

    /// Record a finished frame's GPU time to adapt the moving resolution.
    pub fn measured(&mut self, q: Quality, pixels_rendered: usize, ms: f64) {
        if q.mode != self.moving_mode || pixels_rendered == 0 || !ms.is_finite() {
            return;
        }
        let per = ms / (pixels_rendered as f64 / 1e6);
        self.moving_ms_per_mpix = Some(match self.moving_ms_per_mpix {
            Some(old) => 0.7 * old + 0.3 * per,
            None => per,
        });
    }

    /// Forget the measurements (after the mode or the field changed).
    pub fn reset(&mut self) {
        self.moving_ms_per_mpix = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resting_gives_full_quality() {
        let r = Refinement::default();
        let q = r.next(1.0, 640 * 480);
        assert_eq!(q.mode, Mode::Full);
        assert_eq!(q.scale, 1.0);
        assert_eq!(r.next(0.0, 640 * 480).mode, Mode::Coarse3);
    }

    #[test]
    fn moving_resolution_meets_the_budget() {
        let mut r = Refinement::default();
        // 100 ms for a 0.5-scale frame of 800×600: 0.12 Mpix → 833 ms/Mpix.
        let pixels = 800 * 600;
        let first = r.next(0.0, pixels);
        r.measured(first, (pixels as f64 * 0.25) as usize, 100.0);
        let q = r.next(0.0, pixels);
        let predicted = 833.3 * pixels as f64 * q.scale * q.scale / 1e6;
        assert!((predicted - 40.0).abs() < 1.0, "{predicted}");
        // A fast device renders the full size while moving.
        r.reset();
        r.measured(first, pixels, 2.0);
        assert_eq!(r.next(0.0, pixels).scale, 1.0);
        // A very slow one stops at the floor.
        r.reset();
        r.measured(first, 1000, 1000.0);
        assert_eq!(r.next(0.0, pixels).scale, r.min_scale);
    }

    #[test]
    fn resting_frames_do_not_change_the_moving_estimate() {
        let mut r = Refinement::default();
        r.measured(
            Quality {
                mode: Mode::Full,
                scale: 1.0,
            },
            1000,
            1e6,
        );
        assert_eq!(r.next(0.0, 1000).scale, 0.5);
    }
}
