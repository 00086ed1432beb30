//! Error of a rendering against the true surface: per hit pixel, position error = |SDF(p)| in
//! voxels, normal error = angle between the rendered normal and the true normal at the closest
//! surface point.

use super::Shape;
use crate::cpu::CpuRenderer;
use crate::render::{Camera, Filter, Mode, NormalMethod, RenderSettings};
use glam::DVec3;

/// Mean, RMS, 95th percentile and maximum of a set of errors.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorStats {
    pub mean: f64,
    pub rms: f64,
    pub p95: f64,
    pub max: f64,
    pub count: usize,
}

impl ErrorStats {
    pub fn of(values: &mut [f64]) -> ErrorStats {
        if values.is_empty() {
            return ErrorStats::default();
        }
        values.sort_by(|a, b| a.total_cmp(b));
        let n = values.len() as f64;
        let p95 = values[((0.95 * (n - 1.0)).round() as usize).min(values.len() - 1)];
        ErrorStats {
            mean: values.iter().sum::<f64>() / n,
            rms: (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            p95,
            max: values[values.len() - 1],
            count: values.len(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Degrees.
    pub normal: ErrorStats,
    /// Voxels.
    pub position: ErrorStats,
}

/// Close-up views of a shape: six directions spread over the sphere (a golden spiral), each
/// camera near enough that the shape fills the frame.
pub fn close_up_views(shape: &Shape) -> Vec<Camera> {
    let (centre, r) = shape.bounds();
    let n = 6;
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt()) + 0.3;
            let rho = (1.0 - z * z).sqrt();
            let dir = DVec3::new(rho * phi.cos(), rho * phi.sin(), z);
            let dist = 2.2 * r;
            let up = if dir.z.abs() > 0.9 {
                DVec3::Y
            } else {
                DVec3::Z
            };
            Camera {
                eye: centre + dir * dist,
                target: centre,
                up,
                fov_y_deg: 2.0 * (r / dist).atan().to_degrees() * 1.05,
            }
        })
        .collect()
}

/// Render the views with the given filter and normals (full mode) and measure the errors: the
/// distance of each hit to the true surface (in units of the smallest spacing) and the angle
/// between the rendered and the true normal. `shape` is in the mask's index coordinates times
/// its spacing (the world coordinates of a mask whose affine is that scaling, as
/// [`super::voxelize_spaced`] makes).
pub fn measure(
    renderer: &CpuRenderer,
    shape: &Shape,
    views: &[Camera],
    size: usize,
    filter: Filter,
    normals: NormalMethod,
) -> Measurement {
    let mut pos = Vec::new();
    let mut ang = Vec::new();
    let spacing = DVec3::from_array(crate::volume::spacing_of(&renderer.field.affine));
    let smallest = spacing.min_element();
    for cam in views {
        let mut s = RenderSettings::new(size, size, *cam);
        s.filter = filter;
        s.normals = normals;
        s.mode = Mode::Full;
        let frame = renderer.render(&s);
        for (hit, n) in frame.hits.iter().zip(&frame.normals) {
            if let Some(h) = hit {
                let p = renderer.field.world_to_index().transform_point3(h.point);
                // Shapes are defined in the mask's index coordinates scaled by its spacing
                // (index coordinates for unit spacing): undo the padding, then scale.
                let q = (p - DVec3::splat(crate::field::PAD as f64)) * spacing;
                pos.push(shape.sdf(q).abs() / smallest);
                let truth = shape.normal(q);
                ang.push(n.dot(truth).clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
    }
    Measurement {
        normal: ErrorStats::of(&mut ang),
        position: ErrorStats::of(&mut pos),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_hand_values() {
        let mut v = vec![3.0, 1.0, 2.0, 4.0];
        let s = ErrorStats::of(&mut v);
        assert_eq!(s.mean, 2.5);
        assert_eq!(s.max, 4.0);
        assert!((s.rms - (30.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.p95, 4.0);
    }
}
