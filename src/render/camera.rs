use glam::DVec3;

/// A perspective pinhole camera in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub eye: DVec3,
    pub target: DVec3,
    pub up: DVec3,
    /// Vertical field of view in degrees.
    pub fov_y_deg: f64,
}

/// Default viewing direction (from the target towards the eye) and up vector for framing:
/// slightly above and in front, with +z up (the RAS convention of medical volumes).
pub const DEFAULT_VIEW: DVec3 = DVec3::new(0.55, -1.0, 0.45);
pub const DEFAULT_UP: DVec3 = DVec3::Z;
/// The bundled bunny is y-up and faces +z.
pub const BUNNY_VIEW: (DVec3, DVec3) = (DVec3::new(0.35, 0.2, 1.0), DVec3::Y);

/// A camera as a user asks for it: any part may be missing, and comes from a framing of the
/// mask's bounds seen from `view` (direction target → eye, and up; default [`DEFAULT_VIEW`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRequest {
    pub eye: Option<DVec3>,
    pub target: Option<DVec3>,
    pub up: Option<DVec3>,
    /// Vertical field of view in degrees.
    pub fov_y_deg: f64,
    pub view: Option<(DVec3, DVec3)>,
}

impl Default for CameraRequest {
    fn default() -> Self {
        CameraRequest {
            eye: None,
            target: None,
            up: None,
            fov_y_deg: 30.0,
            view: None,
        }
    }
}

impl CameraRequest {
    /// The camera for the world box `(lo, hi)` and an image of this aspect (width / height):
    /// the framing, then the given target (moving the eye with it), eye and up.
    pub fn camera(&self, (lo, hi): (DVec3, DVec3), aspect: f64) -> Result<Camera, String> {
        if !(self.fov_y_deg > 0.1 && self.fov_y_deg < 179.0) {
            return Err("the field of view (fov) must be between 0.1 and 179 degrees".into());
        }
        let finite = |v: Option<DVec3>| v.is_none_or(|v| v.is_finite());
        if !(finite(self.eye) && finite(self.target) && finite(self.up)) {
            return Err("eye, target and up must be finite".into());
        }
        let (view, up) = self.view.unwrap_or((DEFAULT_VIEW, DEFAULT_UP));
        let mut cam =
            Camera::framing_from(lo, hi, aspect, view, self.up.unwrap_or(up), self.fov_y_deg);
        if let Some(t) = self.target {
            let off = cam.eye - cam.target;
            cam.target = t;
            cam.eye = t + off;
        }
        if let Some(e) = self.eye {
            cam.eye = e;
        }
        if let Some(u) = self.up {
            cam.up = u;
        }
        if (cam.target - cam.eye).length() < 1e-12 {
            return Err("the eye and the target are the same point".into());
        }
        if (cam.target - cam.eye)
            .normalize()
            .cross(cam.up.normalize_or_zero())
            .length()
            < 1e-9
        {
            return Err("up is parallel to the viewing direction (or zero)".into());
        }
        Ok(cam)
    }
}

impl Camera {
    /// Orthonormal basis: (forward, right, up).
    pub fn basis(&self) -> (DVec3, DVec3, DVec3) {
        let fwd = (self.target - self.eye).normalize();
        let mut right = fwd.cross(self.up);
        if right.length_squared() < 1e-20 {
            right = fwd.any_orthonormal_vector();
        }
        let right = right.normalize();
        let up = right.cross(fwd);
        (fwd, right, up)
    }

    /// Unit world direction of the ray through the centre of pixel (px, py); row 0 is the top.
    #[inline]
    pub fn ray_dir(
        &self,
        basis: &(DVec3, DVec3, DVec3),
        px: f64,
        py: f64,
        w: usize,
        h: usize,
    ) -> DVec3 {
        let (fwd, right, up) = *basis;
        let tan = (self.fov_y_deg.to_radians() * 0.5).tan();
        let aspect = w as f64 / h as f64;
        let x = (2.0 * (px + 0.5) / w as f64 - 1.0) * tan * aspect;
        let y = (1.0 - 2.0 * (py + 0.5) / h as f64) * tan;
        (fwd + right * x + up * y).normalize()
    }

    /// World size of one pixel at distance `t` from the eye (vertical).
    pub fn pixel_footprint(&self, t: f64, h: usize) -> f64 {
        2.0 * t * (self.fov_y_deg.to_radians() * 0.5).tan() / h as f64
    }

    /// A camera that frames the axis-aligned box `(lo, hi)` from the default angle.
    pub fn framing(lo: DVec3, hi: DVec3, aspect: f64) -> Camera {
        Self::framing_from(lo, hi, aspect, DEFAULT_VIEW, DEFAULT_UP, 30.0)
    }

    /// A camera looking at the box centre from direction `view` (target → eye), near enough
    /// that the box's bounding sphere, shrunk a little (boxes are rarely full to their corners),
    /// fills the narrower side of the image.
    pub fn framing_from(
        lo: DVec3,
        hi: DVec3,
        aspect: f64,
        view: DVec3,
        up: DVec3,
        fov_y_deg: f64,
    ) -> Camera {
        let centre = (lo + hi) * 0.5;
        let radius = 0.85 * ((hi - lo) * 0.5).length().max(1e-9);
        let half_y = fov_y_deg.to_radians() * 0.5;
        let half_x = (half_y.tan() * aspect).atan();
        let dist = radius / half_y.min(half_x).sin();
        Camera {
            eye: centre + view.normalize() * dist,
            target: centre,
            up,
            fov_y_deg,
        }
    }

    /// The camera turned by `angle` radians about the axis through the target along `up` (a
    /// turntable's frame): the eye moves on a circle about that axis, counter-clockwise seen
    /// from the tip of `up`, looking at the target with the same up. Angle 0 is this camera.
    pub fn orbited(&self, angle: f64) -> Camera {
        let axis = self.up.normalize_or_zero();
        if angle == 0.0 || axis == DVec3::ZERO {
            return *self;
        }
        let turn = glam::DQuat::from_axis_angle(axis, angle);
        Camera {
            eye: self.target + turn * (self.eye - self.target),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_fill_in_from_the_framing() {
        let b = (DVec3::ZERO, DVec3::splat(10.0));
        let framed = CameraRequest::default().camera(b, 1.0).unwrap();
        assert_eq!(framed.target, DVec3::splat(5.0));
        assert!(
            (framed.eye - framed.target)
                .normalize()
                .dot(DEFAULT_VIEW.normalize())
                > 1.0 - 1e-12
        );
        let moved = CameraRequest {
            target: Some(DVec3::new(1.0, 2.0, 3.0)),
            ..Default::default()
        }
        .camera(b, 1.0)
        .unwrap();
        assert_eq!(moved.eye - moved.target, framed.eye - framed.target);
        let bad = [
            CameraRequest {
                fov_y_deg: 0.0,
                ..Default::default()
            },
            CameraRequest {
                eye: Some(DVec3::splat(5.0)),
                ..Default::default()
            },
            CameraRequest {
                up: Some(DEFAULT_VIEW),
                ..Default::default()
            },
            CameraRequest {
                eye: Some(DVec3::new(f64::NAN, 0.0, 0.0)),
                ..Default::default()
            },
        ];
        for r in bad {
            assert!(r.camera(b, 1.0).is_err(), "{r:?}");
        }
    }

    #[test]
    fn centre_ray_points_at_target() {
        let c = Camera {
            eye: DVec3::new(0.0, -10.0, 0.0),
            target: DVec3::ZERO,
            up: DVec3::Z,
            fov_y_deg: 40.0,
        };
        let b = c.basis();
        // Even size: the centre lies between pixels; average the four middle rays.
        let d = (c.ray_dir(&b, 1.0, 1.0, 4, 4) + c.ray_dir(&b, 2.0, 2.0, 4, 4)).normalize();
        assert!((d - DVec3::Y).length() < 1e-12);
        // Row 0 is the top: its ray points up (+z).
        assert!(c.ray_dir(&b, 1.5, 0.0, 4, 4).z > 0.0);
        // Column 0 is the left: with forward +y and up +z, right is +x.
        assert!(c.ray_dir(&b, 0.0, 1.5, 4, 4).x < 0.0);
        // Top edge of the image is fov/2 above the axis.
        let top = c.ray_dir(&b, 0.0, -0.5, 1, 1);
        assert!((top.z.atan2(top.y).to_degrees() - 20.0).abs() < 1e-9);
    }

    #[test]
    fn orbits_turn_the_eye_about_up_through_the_target() {
        let c = Camera {
            eye: DVec3::new(4.0, 2.0, 7.0),
            target: DVec3::new(1.0, 2.0, 3.0),
            up: DVec3::new(0.0, 0.0, 2.0),
            fov_y_deg: 30.0,
        };
        assert_eq!(c.orbited(0.0), c);
        // A quarter turn counter-clockwise about +z: +x → +y; the height stays.
        let q = c.orbited(std::f64::consts::FRAC_PI_2);
        assert!(
            (q.eye - DVec3::new(1.0, 5.0, 7.0)).length() < 1e-12,
            "{q:?}"
        );
        assert_eq!((q.target, q.up, q.fov_y_deg), (c.target, c.up, c.fov_y_deg));
        let mut turned = c;
        for _ in 0..4 {
            turned = turned.orbited(std::f64::consts::FRAC_PI_2);
        }
        assert!((turned.eye - c.eye).length() < 1e-12);
    }

    #[test]
    fn framing_contains_the_box() {
        let (lo, hi) = (DVec3::new(-1.0, -2.0, -3.0), DVec3::new(4.0, 5.0, 6.0));
        let c = Camera::framing(lo, hi, 1.0);
        let (fwd, _, _) = c.basis();
        let centre = (lo + hi) * 0.5;
        assert!(((c.target - c.eye).normalize() - fwd).length() < 1e-12);
        let r = 0.85 * ((hi - lo) * 0.5).length();
        let half = c.fov_y_deg.to_radians() * 0.5;
        assert!((c.eye - centre).length() * half.sin() >= r - 1e-9);
    }
}
