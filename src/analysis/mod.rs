//! Accuracy on known shapes (SPEC §8): analytic shapes with exact signed distance, their
//! voxelization, the error of rendered hit points and normals against the true surface, the
//! enclosed volume and sign consistency of a field, where it puts the surface by the shape's
//! curvature, thin structures, and the least-squares
//! calibration of the gray field's h term.

mod accuracy;
mod calibrate;
mod compare;
mod displacement;
mod shapes;
mod thin;
mod volume;

pub use accuracy::{close_up_views, measure, ErrorStats, Measurement};
pub use calibrate::{calibration_shapes, fit_h_term, HFit};
pub use compare::{
    frame_diff, FrameDiff, HIT_TOLERANCE, MIN_COLOUR_AGREEMENT, MIN_HIT_AGREEMENT,
    MIN_HIT_POINT_AGREEMENT,
};
pub use displacement::{displacement_by_curvature, CurvatureBin, CURVATURE_BIN};
pub use shapes::{voxelize, voxelize_spaced, Shape};
pub use thin::{measure_thin, thin_cases, RayProbe, ThinCase, ThinKind, ThinMeasure};
pub use volume::{enclosed_volume, sign_consistency, SignConsistency};
