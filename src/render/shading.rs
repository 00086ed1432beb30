use glam::DVec3;

/// Phong material, light and background. Colours are display values in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// Direction *towards* the light in world space; `None` is a headlight (from the eye).
    pub light_dir: Option<DVec3>,
    pub ambient: f64,
    pub diffuse: f64,
    pub specular: f64,
    pub shininess: f64,
    pub colour: [f64; 3],
    pub background: [f64; 3],
}

impl Default for Shading {
    fn default() -> Self {
        Shading {
            light_dir: None,
            ambient: 0.12,
            diffuse: 0.78,
            specular: 0.35,
            shininess: 40.0,
            colour: [0.93, 0.86, 0.74],
            background: [0.07, 0.08, 0.10],
        }
    }
}

/// Two-sided Phong shading of a surface point with unit normal `n`, seen along unit ray `dir`.
pub fn shade(s: &Shading, n: DVec3, dir: DVec3) -> [u8; 4] {
    let v = -dir;
    let n = if n.dot(v) < 0.0 { -n } else { n };
    let l = s.light_dir.map(|d| d.normalize()).unwrap_or(v);
    let diff = n.dot(l).max(0.0);
    let r = 2.0 * n.dot(l) * n - l;
    let spec = if diff > 0.0 {
        r.dot(v).max(0.0).powf(s.shininess)
    } else {
        0.0
    };
    let mut out = [0u8; 4];
    for (o, c) in out.iter_mut().zip(s.colour) {
        let x = c * (s.ambient + s.diffuse * diff) + s.specular * spec;
        *o = (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    }
    out[3] = 255;
    out
}

/// The background as a pixel.
pub fn background(s: &Shading) -> [u8; 4] {
    let b = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    [
        b(s.background[0]),
        b(s.background[1]),
        b(s.background[2]),
        255,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headlight_facing_surface_is_brightest() {
        let s = Shading::default();
        let dir = DVec3::new(0.0, 0.0, -1.0);
        let facing = shade(&s, DVec3::Z, dir);
        let tilted = shade(&s, DVec3::new(0.0, 0.8, 0.6), dir);
        let back = shade(&s, -DVec3::Z, dir); // two-sided
        assert_eq!(facing, back);
        assert!(facing[0] > tilted[0]);
        // Hand value: ambient + diffuse + specular, clamped.
        let want = ((0.93 * (0.12 + 0.78) + 0.35f64).min(1.0) * 255.0).round() as u8;
        assert_eq!(facing[0], want);
    }
}
