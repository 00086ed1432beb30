//! Clipping planes (issue 14): each keeps the half-space `n·p ≤ offset` (world coordinates, `n`
//! a unit vector pointing into the removed half). Rays start on the kept side; where a plane
//! cuts through the inside of the mask, the ray's entry point on the plane is a hit (a cap),
//! shaded with the plane's normal. The shade passes tell a cap from the surface by where the
//! hit is: on a plane, with the field clearly inside there (the surface's hits are roots).
//! GPU twins: `clip_interval` and `cap_plane` in `shaders/walk.wgsl` and `shaders/shade.wgsl`.

use glam::{DMat3, DMat4, DVec3};

/// At most this many planes (a box takes six).
pub const MAX_CLIP_PLANES: usize = 6;

/// A hit is a cap when the field there is below −CAP_DEPTH (voxels): clearly inside, where the
/// surface's hits are roots (|f| ≈ 0). Cap pixels within this depth of the rim are drawn as
/// the surface, a ring far thinner than a pixel at any usual zoom.
pub const CAP_DEPTH: f64 = 0.02;

/// A clipping plane in world coordinates: keeps `normal·p ≤ offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipPlane {
    /// Unit normal, pointing out of the kept half-space.
    pub normal: DVec3,
    pub offset: f64,
}

impl ClipPlane {
    /// The plane `n·p = d` keeping `n·p ≤ d`, normalised; `None` for a zero or non-finite `n`.
    pub fn new(n: DVec3, d: f64) -> Option<ClipPlane> {
        let len = n.length();
        (len > 0.0 && len.is_finite() && d.is_finite()).then(|| ClipPlane {
            normal: n / len,
            offset: d / len,
        })
    }

    /// "NX,NY,NZ,D".
    pub fn parse(text: &str) -> Result<ClipPlane, String> {
        let v: Vec<f64> = text
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("{text}: a clipping plane is NX,NY,NZ,D (four numbers)"))?;
        match v[..] {
            [x, y, z, d] => ClipPlane::new(DVec3::new(x, y, z), d).ok_or_else(|| {
                format!("{text}: a clipping plane needs a non-zero normal and finite numbers")
            }),
            _ => Err(format!(
                "{text}: a clipping plane is NX,NY,NZ,D (four numbers)"
            )),
        }
    }

    /// The six planes keeping the axis-aligned box `lo ≤ p ≤ hi`.
    pub fn box_planes(lo: DVec3, hi: DVec3) -> Result<[ClipPlane; 6], String> {
        if !(lo.is_finite() && hi.is_finite() && lo.cmplt(hi).all()) {
            return Err(format!(
                "a clipping box needs X0 < X1, Y0 < Y1 and Z0 < Z1, not {lo} .. {hi}"
            ));
        }
        let p = |n: DVec3, d: f64| ClipPlane {
            normal: n,
            offset: d,
        };
        Ok([
            p(DVec3::X, hi.x),
            p(-DVec3::X, -lo.x),
            p(DVec3::Y, hi.y),
            p(-DVec3::Y, -lo.y),
            p(DVec3::Z, hi.z),
            p(-DVec3::Z, -lo.z),
        ])
    }

    /// Signed distance of world point `p` beyond the plane (> 0: removed).
    pub fn beyond(&self, p: DVec3) -> f64 {
        self.normal.dot(p) - self.offset
    }

    /// The same half-space in field index coordinates (`world_to_index` maps world points to
    /// index points): `n·q ≤ d` for index points `q`, `n` not normalised.
    pub fn to_index(&self, world_to_index: &DMat4) -> IndexPlane {
        // p = A q + b with A, b the index → world map: n·(A q + b) ≤ offset.
        let index_to_world = world_to_index.inverse();
        let a = DMat3::from_mat4(index_to_world);
        let b = index_to_world.w_axis.truncate();
        IndexPlane {
            normal: a.transpose() * self.normal,
            offset: self.offset - self.normal.dot(b),
        }
    }
}

/// A clipping plane in field index coordinates: keeps `normal·q ≤ offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IndexPlane {
    pub normal: DVec3,
    pub offset: f64,
}

/// What is left of the ray segment `[t0, t1]` (`o + t d`, index space) on the kept side of
/// every plane: the new `[t0, t1]` and whether `t0` is on a plane (the ray enters the kept part
/// there), or `None` when nothing is left.
pub fn clip_interval(
    planes: &[IndexPlane],
    o: DVec3,
    d: DVec3,
    t0: f64,
    t1: f64,
) -> Option<(f64, f64, bool)> {
    let (mut lo, mut hi, mut entered) = (t0, t1, false);
    for p in planes {
        let s = p.offset - p.normal.dot(o);
        let v = p.normal.dot(d);
        if v == 0.0 {
            if s < 0.0 {
                return None;
            }
        } else if v > 0.0 {
            hi = hi.min(s / v);
        } else if s / v > lo {
            lo = s / v;
            entered = true;
        }
    }
    (lo <= hi).then_some((lo, hi, entered))
}

/// How far from a plane a hit may be and still be its cap, in pixel footprints: enough for the
/// hit-interpolating modes' points (on the plane between the cast ones, then moved onto their
/// rays).
pub const CAP_TOLERANCE: f64 = 0.5;

/// [`CAP_TOLERANCE`] in world units for a pixel of `footprint`.
pub fn cap_tolerance(footprint: f64) -> f64 {
    CAP_TOLERANCE * footprint
}

/// The plane a hit at world point `p` lies on as a cap, if any: the field `value` there (voxels)
/// is below −[`CAP_DEPTH`] and `p` is within `tolerance` (world units) of the plane.
pub fn cap_plane(planes: &[ClipPlane], p: DVec3, value: f64, tolerance: f64) -> Option<usize> {
    if value >= -CAP_DEPTH {
        return None;
    }
    planes
        .iter()
        .enumerate()
        .map(|(k, pl)| (k, pl.beyond(p).abs()))
        .filter(|&(_, dist)| dist <= tolerance)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planes_parse_and_normalise() {
        let p = ClipPlane::parse("0, 0, 2, 3").unwrap();
        assert_eq!(p.normal, DVec3::Z);
        assert_eq!(p.offset, 1.5);
        for bad in ["1,2,3", "0,0,0,1", "a,b,c,d", "1,0,0,inf", "1,0,0,1,2"] {
            assert!(ClipPlane::parse(bad).is_err(), "{bad}");
        }
        assert!(ClipPlane::box_planes(DVec3::ONE, DVec3::ZERO).is_err());
    }

    #[test]
    fn index_planes_cut_the_same_points() {
        // An anisotropic, shifted grid: index q ↦ world (2 q.x + 1, 0.5 q.y, 3 q.z − 4).
        let index_to_world = DMat4::from_cols_array(&[
            2.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 1.0, 0.0, -4.0, 1.0,
        ]);
        let plane = ClipPlane::new(DVec3::new(1.0, -2.0, 0.5), 0.7).unwrap();
        let ip = plane.to_index(&index_to_world.inverse());
        for q in [
            DVec3::new(0.3, 4.0, 1.0),
            DVec3::new(-2.0, 0.1, 5.0),
            DVec3::new(3.0, -1.0, 0.2),
        ] {
            let w = index_to_world.transform_point3(q);
            let lhs = ip.normal.dot(q) - ip.offset;
            assert!((lhs - plane.beyond(w)).abs() < 1e-12, "{q}");
        }
    }

    #[test]
    fn intervals_start_on_the_kept_side() {
        // Keep z ≤ 5; a ray down from z = 10 enters at t = 5, one going up leaves there.
        let planes = [ClipPlane::new(DVec3::Z, 5.0)
            .unwrap()
            .to_index(&DMat4::IDENTITY)];
        let o = DVec3::new(0.0, 0.0, 10.0);
        assert_eq!(
            clip_interval(&planes, o, -DVec3::Z, 0.0, 20.0),
            Some((5.0, 20.0, true))
        );
        assert_eq!(
            clip_interval(&planes, DVec3::ZERO, DVec3::Z, 0.0, 20.0),
            Some((0.0, 5.0, false))
        );
        assert_eq!(clip_interval(&planes, o, DVec3::Z, 0.0, 20.0), None);
        assert_eq!(clip_interval(&planes, o, DVec3::X, 0.0, 20.0), None);
        let box_planes = ClipPlane::box_planes(DVec3::ZERO, DVec3::ONE).unwrap();
        let bp: Vec<IndexPlane> = box_planes
            .iter()
            .map(|p| p.to_index(&DMat4::IDENTITY))
            .collect();
        let (lo, hi, entered) =
            clip_interval(&bp, DVec3::new(-1.0, 0.5, 0.5), DVec3::X, 0.0, 9.0).unwrap();
        assert_eq!((lo, hi, entered), (1.0, 2.0, true));
    }

    #[test]
    fn caps_are_inside_and_on_a_plane() {
        let planes = [
            ClipPlane::new(DVec3::Z, 5.0).unwrap(),
            ClipPlane::new(DVec3::X, 2.0).unwrap(),
        ];
        let p = DVec3::new(1.99, 0.0, 5.0);
        assert_eq!(cap_plane(&planes, p, -0.5, 0.05), Some(0));
        assert_eq!(
            cap_plane(&planes, DVec3::new(2.0, 0.0, 4.9), -0.5, 0.05),
            Some(1)
        );
        // A root of the field is the surface, wherever it lies.
        assert_eq!(cap_plane(&planes, p, 0.0, 0.05), None);
        assert_eq!(
            cap_plane(&planes, DVec3::new(0.0, 0.0, 4.0), -0.5, 0.05),
            None
        );
    }
}
