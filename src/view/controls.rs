//! The viewer's camera controls: orbit (drag), pan, zoom (wheel) and a fly mode (WASD + mouse
//! look) whose speed shrinks with the distance to the surface, so the eye can approach it
//! without overshooting. Pure state, no window: the panel and the event loop drive it.

use crate::render::Camera;
use glam::DVec3;

/// What dragging and the movement keys do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Navigation {
    /// Drag rotates about the target; wheel zooms towards it; right or middle drag pans.
    Orbit,
    /// Drag turns the head; W/S forward and back, A/D sideways, Q/E down and up.
    Fly,
}

/// Held movement keys, as unit steps along (right, up, forward).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Motion {
    pub right: f64,
    pub up: f64,
    pub forward: f64,
    /// Shift: four times faster.
    pub fast: bool,
}

impl Motion {
    pub fn is_idle(&self) -> bool {
        self.right == 0.0 && self.up == 0.0 && self.forward == 0.0
    }
}

/// Eye, heading and pitch about a fixed world up, and the distance to the orbit target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCamera {
    pub eye: DVec3,
    /// Heading about `up`, radians, measured from `front`.
    pub yaw: f64,
    /// Elevation above the plane normal to `up`, radians, within ±89°.
    pub pitch: f64,
    /// Distance from the eye to the orbit target along the view direction.
    pub distance: f64,
    pub up: DVec3,
    /// The heading yaw = 0 looks along (perpendicular to `up`).
    pub front: DVec3,
    pub fov_y_deg: f64,
    pub navigation: Navigation,
}

const MAX_PITCH: f64 = 89.0 * std::f64::consts::PI / 180.0;
/// Radians of rotation per pixel of drag.
const TURN_PER_PIXEL: f64 = 0.008;

impl ViewCamera {
    pub fn from_camera(c: &Camera) -> ViewCamera {
        let up = c.up.try_normalize().unwrap_or(DVec3::Z);
        let offset = c.target - c.eye;
        let distance = offset.length().max(1e-9);
        let fwd = offset / distance;
        let flat = fwd - fwd.dot(up) * up;
        let front = flat
            .try_normalize()
            .unwrap_or_else(|| up.any_orthonormal_vector());
        ViewCamera {
            eye: c.eye,
            yaw: 0.0,
            pitch: fwd
                .dot(up)
                .clamp(-1.0, 1.0)
                .asin()
                .clamp(-MAX_PITCH, MAX_PITCH),
            distance,
            up,
            front,
            fov_y_deg: c.fov_y_deg,
            navigation: Navigation::Orbit,
        }
    }

    /// Unit view direction.
    pub fn forward(&self) -> DVec3 {
        let side = self.up.cross(self.front);
        let flat = self.front * self.yaw.cos() + side * self.yaw.sin();
        (flat * self.pitch.cos() + self.up * self.pitch.sin()).normalize()
    }

    pub fn right(&self) -> DVec3 {
        self.forward()
            .cross(self.up)
            .try_normalize()
            .unwrap_or(self.front)
    }

    pub fn target(&self) -> DVec3 {
        self.eye + self.forward() * self.distance
    }

    pub fn camera(&self) -> Camera {
        Camera {
            eye: self.eye,
            target: self.target(),
            up: self.up,
            fov_y_deg: self.fov_y_deg,
        }
    }

    fn turn(&mut self, dx: f64, dy: f64) {
        self.yaw -= dx * TURN_PER_PIXEL;
        self.pitch = (self.pitch - dy * TURN_PER_PIXEL).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// A primary-button drag of (dx, dy) pixels: orbit about the target, or look around.
    pub fn drag(&mut self, dx: f64, dy: f64) {
        match self.navigation {
            Navigation::Orbit => {
                let target = self.target();
                self.turn(dx, dy);
                self.eye = target - self.forward() * self.distance;
            }
            // Looking around: the screen point under the cursor follows it.
            Navigation::Fly => self.turn(-dx, -dy),
        }
    }

    /// Orbit about the target by `degrees` of heading (the automated `--orbit`).
    pub fn orbit_by(&mut self, degrees: f64) {
        let target = self.target();
        self.yaw += degrees.to_radians();
        self.eye = target - self.forward() * self.distance;
    }

    /// A secondary-button drag: move eye and target in the image plane so the target follows
    /// the cursor; `viewport_height` converts pixels to world units at the target's distance.
    pub fn pan(&mut self, dx: f64, dy: f64, viewport_height: f64) {
        let per_pixel = 2.0 * self.distance * (self.fov_y_deg.to_radians() * 0.5).tan()
            / viewport_height.max(1.0);
        let fwd = self.forward();
        let right = self.right();
        let up = right.cross(fwd);
        self.eye += (-right * dx + up * dy) * per_pixel;
    }

    /// Mouse wheel: `steps` > 0 moves towards the target (orbit) or forward (fly). In orbit
    /// mode the target stays; each step covers 12 % of the remaining distance.
    pub fn zoom(&mut self, steps: f64, surface_distance: f64) {
        match self.navigation {
            Navigation::Orbit => {
                let target = self.target();
                self.distance = (self.distance * 0.88f64.powf(steps)).max(1e-6);
                self.eye = target - self.forward() * self.distance;
            }
            Navigation::Fly => {
                let step = (fly_speed(surface_distance) * 0.1 * steps)
                    .clamp(-f64::INFINITY, 0.4 * surface_distance.abs());
                self.eye += self.forward() * step;
            }
        }
    }

    /// Fly for `seconds` with the keys held, at a speed set by the distance to the surface
    /// (at least `min_speed` world units per second).
    pub fn fly(&mut self, m: &Motion, seconds: f64, surface_distance: f64, min_speed: f64) {
        if m.is_idle() {
            return;
        }
        let speed = fly_speed(surface_distance).max(min_speed) * if m.fast { 4.0 } else { 1.0 };
        let fwd = self.forward();
        let right = self.right();
        let up = right.cross(fwd);
        let dir = right * m.right + up * m.up + fwd * m.forward;
        let len = dir.length();
        if len > 0.0 {
            // A step never covers more than 40 % of the distance to the surface, so the eye
            // approaches it geometrically and never passes through it.
            let step = (speed * seconds).min(0.4 * surface_distance.abs());
            self.eye += dir / len * step;
        }
    }
}

/// World units per second for flying at `surface_distance` from the surface: proportional to
/// that distance (one second covers it).
pub fn fly_speed(surface_distance: f64) -> f64 {
    surface_distance.abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> ViewCamera {
        ViewCamera::from_camera(&Camera {
            eye: DVec3::new(0.0, -10.0, 3.0),
            target: DVec3::new(0.0, 0.0, 3.0),
            up: DVec3::Z,
            fov_y_deg: 30.0,
        })
    }

    #[test]
    fn round_trip_of_a_camera() {
        let c = Camera {
            eye: DVec3::new(3.0, -4.0, 5.0),
            target: DVec3::new(1.0, 2.0, -1.0),
            up: DVec3::Z,
            fov_y_deg: 40.0,
        };
        let v = ViewCamera::from_camera(&c);
        let back = v.camera();
        assert!((back.eye - c.eye).length() < 1e-12);
        assert!((back.target - c.target).length() < 1e-9);
    }

    #[test]
    fn orbit_keeps_the_target_and_distance() {
        let mut v = cam();
        let target = v.target();
        v.drag(100.0, -40.0);
        assert!((v.target() - target).length() < 1e-9);
        assert!(((v.eye - target).length() - 10.0).abs() < 1e-9);
        // A quarter turn of heading: the eye moves from -y to the side.
        let mut q = cam();
        q.orbit_by(90.0);
        assert!((q.target() - target).length() < 1e-9);
        assert!(q.eye.y.abs() < 1e-9 && (q.eye.x.abs() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn pitch_is_clamped_short_of_the_pole() {
        let mut v = cam();
        v.drag(0.0, -1e6);
        assert!(v.pitch <= MAX_PITCH + 1e-12);
        let f = v.forward();
        assert!(f.is_finite() && f.dot(DVec3::Z).abs() < 1.0);
        assert!(v.right().is_finite());
    }

    #[test]
    fn zoom_approaches_the_target_and_pan_moves_it() {
        let mut v = cam();
        let target = v.target();
        v.zoom(1.0, 1.0);
        assert!((v.distance - 8.8).abs() < 1e-9);
        assert!((v.target() - target).length() < 1e-9);
        // Dragging right moves the scene right: the target moves left (−x, as right is +x).
        v.pan(10.0, 0.0, 100.0);
        assert!(v.target().x < target.x);
        assert!((v.target().z - target.z).abs() < 1e-9);
    }

    #[test]
    fn flying_towards_a_wall_never_passes_it() {
        // A wall at y = 0, eye at y = -10 looking at it: distance to the surface = -y.
        let mut v = cam();
        v.navigation = Navigation::Fly;
        let forward = Motion {
            forward: 1.0,
            ..Default::default()
        };
        for _ in 0..2000 {
            let d = -v.eye.y;
            v.fly(&forward, 1.0 / 60.0, d, 0.02);
            assert!(v.eye.y < 0.0, "passed through the wall at {:?}", v.eye);
        }
        // It gets close: within the speed floor's reach.
        assert!(-v.eye.y < 0.05, "still {} away", -v.eye.y);
    }

    #[test]
    fn fly_look_turns_the_view_not_the_position() {
        let mut v = cam();
        v.navigation = Navigation::Fly;
        let eye = v.eye;
        v.drag(50.0, 0.0);
        assert_eq!(v.eye, eye);
        assert!(v.forward().x != 0.0);
    }
}
