//! The sign-constrained smooth field (issue 6). Being written: for now the signed distance `g`.

use crate::volume::Mask;

/// Default margin: |f| at voxel centres is at least this, with the mask's sign.
pub const DEFAULT_MARGIN: f64 = 0.03;

/// The smooth field on the (padded) mask's grid, in voxels, negative inside.
pub fn smooth_field(mask: &Mask, margin: f64) -> Vec<f64> {
    let _ = margin;
    super::signed_distance(mask)
}
