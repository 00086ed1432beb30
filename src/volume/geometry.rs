//! Affines as headers state them: from rows, from an anatomical frame (LPS, LAS) to the RAS
//! world every reader returns, and the check that an affine is usable (finite, non-singular).

use glam::{DMat3, DMat4, DVec3, DVec4};

/// Anatomical frame of a header's world coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Frame {
    Ras,
    Lps,
    Las,
    /// No anatomical meaning: taken as is.
    AsIs,
}

impl Frame {
    /// The matrix taking this frame's world coordinates to RAS.
    pub(super) fn to_ras(self) -> DMat4 {
        match self {
            Frame::Ras | Frame::AsIs => DMat4::IDENTITY,
            Frame::Lps => DMat4::from_diagonal(DVec4::new(-1.0, -1.0, 1.0, 1.0)),
            Frame::Las => DMat4::from_diagonal(DVec4::new(-1.0, 1.0, 1.0, 1.0)),
        }
    }
}

/// Affine with the given index-axis columns and origin, converted from `frame` to RAS.
pub(super) fn affine_in_ras(cols: [DVec3; 3], origin: DVec3, frame: Frame) -> DMat4 {
    let m = DMat4::from_cols(
        cols[0].extend(0.0),
        cols[1].extend(0.0),
        cols[2].extend(0.0),
        origin.extend(1.0),
    );
    frame.to_ras() * m
}

/// Affine from three rows of a 3x4 matrix.
pub(super) fn affine_from_rows(rows: [[f64; 4]; 3]) -> DMat4 {
    DMat4::from_cols_array_2d(&[rows[0], rows[1], rows[2], [0.0, 0.0, 0.0, 1.0]]).transpose()
}

/// The affine must be finite with a non-singular linear part (and last row 0 0 0 1).
pub(super) fn check_affine(m: &DMat4, what: &str) -> Result<(), String> {
    if !m.is_finite() {
        return Err(format!("{what} contains non-finite values"));
    }
    let r3 = m.row(3);
    if r3 != DVec4::new(0.0, 0.0, 0.0, 1.0) {
        return Err(format!(
            "{what} has last row [{}, {}, {}, {}], expected [0, 0, 0, 1]",
            r3.x, r3.y, r3.z, r3.w
        ));
    }
    let lin = DMat3::from_mat4(*m);
    let norms = [
        lin.x_axis.length(),
        lin.y_axis.length(),
        lin.z_axis.length(),
    ];
    let scale = norms[0] * norms[1] * norms[2];
    let det = lin.determinant();
    if !scale.is_finite() || !det.is_finite() || scale <= 0.0 || det.abs() <= 1e-9 * scale {
        return Err(format!(
            "{what} is singular (linear part has determinant {det:e}, column lengths {}, {}, {})",
            norms[0], norms[1], norms[2]
        ));
    }
    Ok(())
}
