//! How far the eye is from the surface, in world units: what sets the speed of fly mode and
//! zoom (`controls`).

use crate::field::Field;
use glam::DVec3;

/// Distance from a world point to the field's surface, in world units: the field value there
/// (in voxels of the smallest spacing) where the point is inside the grid, plus the distance to
/// the grid outside it. The field is exact near the surface and clamped at
/// [`crate::field::distance_cap`] beyond, so far from the surface this is a lower bound.
pub fn surface_distance(field: &Field, p: DVec3) -> f64 {
    let q = field.world_to_index().transform_point3(p);
    let hi = DVec3::new(
        (field.dims[0] - 1) as f64,
        (field.dims[1] - 1) as f64,
        (field.dims[2] - 1) as f64,
    );
    let c = q.clamp(DVec3::ZERO, hi);
    let outside = (field.to_world(c) - p).length();
    let (cell, local) = field.locate(c);
    let corners = crate::field::cell_coefficients(field, cell[0], cell[1], cell[2]);
    crate::interp::trilinear_value(&corners, local).abs() * voxel_size(field) + outside
}

/// The smallest voxel spacing: the world length of the field's unit.
pub(super) fn voxel_size(field: &Field) -> f64 {
    crate::volume::smallest_spacing(&field.affine)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldKind;
    use crate::volume::Mask;

    #[test]
    fn surface_distance_of_a_sphere() {
        // The gray field of a voxelized ball: at the centre the distance reads the field's cap,
        // on the surface about zero, and far away it grows with the distance to the grid.
        let n = 32;
        let r = 8.0;
        let mask = Mask::from_fn([n, n, n], glam::DMat4::IDENTITY, |i, j, k| {
            let c = (n as f64 - 1.0) / 2.0;
            let d = DVec3::new(i as f64 - c, j as f64 - c, k as f64 - c);
            d.length() <= r
        });
        let field = Field::from_mask(&mask, FieldKind::default());
        let (lo, hi) = field.inside_bounds_world().unwrap();
        let centre = (lo + hi) * 0.5;
        // The field holds distances up to its cap (≈ 6 voxels) and the cap beyond, so deep
        // inside the distance reads as the cap: a lower bound, which is what fly speed needs.
        let at_centre = surface_distance(&field, centre);
        let cap = crate::field::distance_cap(&mask, 0.0);
        assert!(at_centre >= cap - 0.5 && at_centre < r, "{at_centre}");
        let on_surface = surface_distance(&field, centre + DVec3::X * r);
        assert!(on_surface < 0.5, "{on_surface}");
        let far = surface_distance(&field, centre + DVec3::X * 100.0);
        assert!(far > 60.0, "{far}");
    }
}
