//! Live edits: after the mask changed inside a box, the field brought up to date by recomputing
//! only as far as the change reaches (issue 15 item 4), not the whole grid.
//!
//! The gray and binary fields are local: a value depends on the mask within
//! [`reach`] voxels (chessboard) of it — the binary field on its own voxel, the gray field on the
//! chamfer paths of length ≤ `distance_cap` (at most `cap` steps of at least the smallest spacing),
//! the seeds' 26-neighbours and `h`'s box counts. So the values that can change lie within
//! `reach` of the box, and the mask within `reach` of those decides them: the field is
//! recomputed on that crop (aligned to the blocks, its border treated as the grid's end, which
//! moves only values more than `reach` from the box) and copied back where it differs. The
//! result equals preprocessing the edited mask from scratch, bit for bit (tested).
//!
//! The smooth field is global (its solves couple the whole band, the volume matching the whole
//! surface), but an edit's effect on it decays along the surface within a few voxels: it is
//! solved again in a window, the changed box grown by [`EDIT_APRON`] voxels, the values beyond
//! it kept and each solve taking the boundary shift the field's own solve used
//! ([`SmoothWindow`]). Near the surface it stays within 0.04 voxel of preprocessing the edited
//! mask from scratch inside the window and 0.08 everywhere (beyond the window the difference is
//! the volume matching's response to the edit, which the window does not spread; tested); a
//! window that covers the grid gives the fresh field itself.
//!
//! Units: field voxel indices (the padded grid, x fastest).

use super::blocks::BLOCK;
use super::smooth::{smooth_window_with, window_margin, SmoothOptions, SmoothWindow, EDIT_APRON};
use super::{distance_cap, Field, FieldKind};
use crate::progress::{check, Cancelled, Progress};
use crate::volume::Mask;

/// A box of field voxels, `lo` inclusive, `hi` exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VoxelBox {
    pub lo: [usize; 3],
    pub hi: [usize; 3],
}

impl VoxelBox {
    /// The box grown by `r` voxels on every side, clamped to a grid of `dims`.
    pub fn grown(&self, r: usize, dims: [usize; 3]) -> VoxelBox {
        VoxelBox {
            lo: self.lo.map(|x| x.saturating_sub(r)),
            hi: [0, 1, 2].map(|a| (self.hi[a] + r).min(dims[a])),
        }
    }

    pub fn is_empty(&self) -> bool {
        (0..3).any(|a| self.lo[a] >= self.hi[a])
    }

    /// Whether voxel `c` lies in the box.
    #[inline]
    pub fn contains(&self, c: [usize; 3]) -> bool {
        (0..3).all(|a| c[a] >= self.lo[a] && c[a] < self.hi[a])
    }
}

/// How far (voxels, chessboard) a change of the mask moves the values of a field of `kind` on
/// the grid of `mask`; `None` for the smooth field, which any change can move everywhere.
pub fn reach(mask: &Mask, kind: FieldKind) -> Option<usize> {
    match kind {
        FieldKind::Binary => Some(0),
        // The chamfer paths, the seeds' neighbours, the box counts of h.
        FieldKind::Gray { .. } => Some(distance_cap(mask, 0.0).ceil() as usize + 2),
        FieldKind::Smooth { .. } => None,
    }
}

impl Field {
    /// Bring the field up to date after `padded` (the mask on this field's grid: padded by
    /// [`super::PAD`]) changed inside `changed`. Returns the box of voxels whose values may
    /// have changed, for the bricks to rebuild.
    ///
    /// # Panics
    /// When `padded` is not on this field's grid.
    pub fn update_region(
        &mut self,
        padded: &Mask,
        changed: VoxelBox,
        progress: &dyn Progress,
    ) -> Result<VoxelBox, Cancelled> {
        assert_eq!(padded.dims, self.dims, "the mask is on the field's grid");
        check(progress)?;
        let dims = self.dims;
        let whole = VoxelBox {
            lo: [0; 3],
            hi: dims,
        };
        let changed = VoxelBox {
            lo: changed.lo,
            hi: [0, 1, 2].map(|a| changed.hi[a].min(dims[a])),
        };
        if changed.is_empty() {
            return Ok(VoxelBox {
                lo: [0; 3],
                hi: [0; 3],
            });
        }
        let Some(r) = reach(padded, self.kind) else {
            return match self.kind {
                FieldKind::Smooth { margin } => {
                    self.update_smooth(padded, changed, margin, progress)
                }
                _ => {
                    *self = Field::from_padded_mask(padded.clone(), self.kind, progress)?;
                    Ok(whole)
                }
            };
        };
        let moved = changed.grown(r, dims);
        // The crop: the mask within `r` of the moved values, its origin on a block corner so
        // that its blocks are the grid's.
        let mut crop = moved.grown(r, dims);
        crop.lo = crop.lo.map(|x| x / BLOCK * BLOCK);
        let o = crop.lo;
        let cd = [0, 1, 2].map(|a| crop.hi[a] - o[a]);
        let sub = Mask::from_fn(cd, padded.affine, |i, j, k| {
            padded.get(i + o[0], j + o[1], k + o[2])
        });
        let local = Field::from_padded_mask(sub, self.kind, progress)?;
        for k in moved.lo[2]..moved.hi[2] {
            for j in moved.lo[1]..moved.hi[1] {
                for i in moved.lo[0]..moved.hi[0] {
                    let new = local.values.at(i - o[0], j - o[1], k - o[2]);
                    if new.to_bits() != self.values.at(i, j, k).to_bits() {
                        self.values.set_at(i, j, k, new);
                    }
                }
            }
        }
        Ok(moved)
    }

    /// The largest difference `|self − other|` over the voxels of `region` near `other`'s
    /// surface (|other| < 1.5 voxels): how far apart two fields of one grid put the zero set.
    ///
    /// # Panics
    /// When the grids differ.
    pub fn surface_difference_in(&self, other: &Field, region: &VoxelBox) -> f64 {
        assert_eq!(self.dims, other.dims, "fields on one grid");
        let mut worst = 0.0f64;
        for k in region.lo[2]..region.hi[2].min(self.dims[2]) {
            for j in region.lo[1]..region.hi[1].min(self.dims[1]) {
                for i in region.lo[0]..region.hi[0].min(self.dims[0]) {
                    let (a, b) = (self.values.at(i, j, k), other.values.at(i, j, k));
                    if b.abs() < 1.5 {
                        worst = worst.max(f64::from((a - b).abs()));
                    }
                }
            }
        }
        worst
    }

    /// The smooth field's live edit: solved again within [`EDIT_APRON`] voxels of the change,
    /// the old values kept beyond (see [`SmoothWindow`]).
    fn update_smooth(
        &mut self,
        padded: &Mask,
        changed: VoxelBox,
        margin: f64,
        progress: &dyn Progress,
    ) -> Result<VoxelBox, Cancelled> {
        let dims = self.dims;
        let opts = SmoothOptions {
            margin,
            ..SmoothOptions::default()
        };
        let free = changed.grown(EDIT_APRON, dims);
        let mut crop = free.grown(window_margin(padded, &opts), dims);
        crop.lo = crop.lo.map(|x| x / BLOCK * BLOCK);
        let o = crop.lo;
        let cd = [0, 1, 2].map(|a| crop.hi[a] - o[a]);
        let sub = Mask::from_fn(cd, padded.affine, |i, j, k| {
            padded.get(i + o[0], j + o[1], k + o[2])
        });
        let values = &self.values;
        let old = |i: usize, j: usize, k: usize| values.at(i + o[0], j + o[1], k + o[2]);
        let window = SmoothWindow {
            free: VoxelBox {
                lo: [0, 1, 2].map(|a| free.lo[a] - o[a]),
                hi: [0, 1, 2].map(|a| free.hi[a] - o[a]),
            },
            old: &old,
            shifts: &self.boundary_shifts,
        };
        let (local, _) = smooth_window_with(&sub, &opts, &window, progress)?;
        for k in free.lo[2]..free.hi[2] {
            for j in free.lo[1]..free.hi[1] {
                for i in free.lo[0]..free.hi[0] {
                    let new = local.at(i - o[0], j - o[1], k - o[2]);
                    if new.to_bits() != self.values.at(i, j, k).to_bits() {
                        self.values.set_at(i, j, k, new);
                    }
                }
            }
        }
        Ok(free)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{pad_mask, PAD};
    use crate::progress::NoProgress;
    use glam::{DMat4, DVec3};

    /// Edit `before` into `after` inside `edit` (unpadded mask coordinates) and check the
    /// updated field against the one preprocessed from scratch, bit for bit.
    fn check(
        dims: [usize; 3],
        affine: DMat4,
        before: impl Fn(usize, usize, usize) -> bool,
        after: impl Fn(usize, usize, usize) -> bool,
        edit: VoxelBox,
        kind: FieldKind,
    ) {
        let old = Mask::from_fn(dims, affine, &before);
        let inside = |i: usize, j: usize, k: usize| {
            let in_box = (0..3).all(|a| [i, j, k][a] >= edit.lo[a] && [i, j, k][a] < edit.hi[a]);
            if in_box {
                after(i, j, k)
            } else {
                before(i, j, k)
            }
        };
        let new = Mask::from_fn(dims, affine, inside);
        let mut field = Field::from_mask(&old, kind);
        let padded = pad_mask(&new, PAD);
        let changed = VoxelBox {
            lo: edit.lo.map(|x| x + PAD),
            hi: edit.hi.map(|x| x + PAD),
        };
        let moved = field
            .update_region(&padded, changed, &NoProgress)
            .expect("no cancel");
        let fresh = Field::from_mask(&new, kind);
        let (a, b) = (field.values.to_dense(), fresh.values.to_dense());
        let differ = a
            .iter()
            .zip(&b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        assert_eq!(
            differ, 0,
            "{kind:?}: {differ} values differ; moved {moved:?}"
        );
        // The edit did change the field (the test would pass on an edit that does nothing).
        let before_field = Field::from_mask(&old, kind).values.to_dense();
        assert!(
            before_field
                .iter()
                .zip(&b)
                .any(|(x, y)| x.to_bits() != y.to_bits()),
            "the edit changes nothing"
        );
    }

    fn kinds() -> [FieldKind; 2] {
        [FieldKind::default(), FieldKind::Binary]
    }

    #[test]
    fn a_bump_added_to_a_ball_equals_the_fresh_field() {
        let dims = [40, 36, 33];
        let c = DVec3::new(19.3, 17.6, 16.2);
        for kind in kinds() {
            check(
                dims,
                DMat4::IDENTITY,
                |i, j, k| (DVec3::new(i as f64, j as f64, k as f64) - c).length() <= 9.0,
                |i, j, k| {
                    (DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(27.0, 18.0, 16.0))
                        .length()
                        <= 5.5
                },
                VoxelBox {
                    lo: [22, 12, 11],
                    hi: [34, 24, 22],
                },
                kind,
            );
        }
    }

    #[test]
    fn a_hole_cut_and_a_new_island_far_away_equal_the_fresh_field() {
        // Anisotropic spacing (the cap and the reach grow with it); an island where the
        // field had no stored blocks; a cut at the grid's border.
        let dims = [48, 30, 26];
        let affine = DMat4::from_scale(DVec3::new(0.8, 1.0, 1.7));
        let c = DVec3::new(14.0, 15.0, 12.0);
        let ball = move |i: usize, j: usize, k: usize| {
            let d = (DVec3::new(i as f64, j as f64, k as f64) - c) * DVec3::new(0.8, 1.0, 1.7);
            d.length() <= 9.0
        };
        for kind in kinds() {
            check(
                dims,
                affine,
                ball,
                |i, j, k| (38..44).contains(&i) && (10..16).contains(&j) && (5..9).contains(&k),
                VoxelBox {
                    lo: [36, 8, 3],
                    hi: [46, 18, 11],
                },
                kind,
            );
            check(
                dims,
                affine,
                ball,
                |_, _, _| false,
                VoxelBox {
                    lo: [0, 12, 9],
                    hi: [14, 20, 16],
                },
                kind,
            );
        }
    }

    /// How far a smooth edit's field is from the fresh one ([`Field::surface_difference_in`]).
    #[derive(Debug)]
    struct SmoothEdit {
        /// In the window solved again.
        window: f64,
        /// Everywhere (beyond the window: the field before the edit).
        whole: f64,
        /// The field before the edit, everywhere.
        before: f64,
    }

    fn whole(dims: [usize; 3]) -> VoxelBox {
        VoxelBox {
            lo: [0; 3],
            hi: dims,
        }
    }

    /// Edit `before` into `after` inside `edit` with the smooth field (with `same_shift`, the
    /// boundary shifts the fresh field's solves used instead of the old ones), against the
    /// edited mask preprocessed from scratch.
    fn smooth_edit(
        dims: [usize; 3],
        before: impl Fn(usize, usize, usize) -> bool,
        after: impl Fn(usize, usize, usize) -> bool,
        edit: VoxelBox,
        same_shift: bool,
    ) -> SmoothEdit {
        let kind = FieldKind::Smooth {
            margin: crate::field::smooth::DEFAULT_MARGIN,
        };
        let old = Mask::from_fn(dims, DMat4::IDENTITY, &before);
        let new = Mask::from_fn(dims, DMat4::IDENTITY, |i, j, k| {
            if edit.contains([i, j, k]) {
                after(i, j, k)
            } else {
                before(i, j, k)
            }
        });
        let mut field = Field::from_mask(&old, kind);
        let before_edit = field.clone();
        if same_shift {
            // The fresh field's shift: what is left is the window's own difference.
            field.boundary_shifts = Field::from_mask(&new, kind).boundary_shifts;
        }
        let changed = VoxelBox {
            lo: edit.lo.map(|x| x + PAD),
            hi: edit.hi.map(|x| x + PAD),
        };
        field
            .update_region(&pad_mask(&new, PAD), changed, &NoProgress)
            .expect("no cancel");
        let fresh = Field::from_mask(&new, kind);
        let window = changed.grown(crate::field::smooth::EDIT_APRON, field.dims);
        SmoothEdit {
            window: field.surface_difference_in(&fresh, &window),
            whole: field.surface_difference_in(&fresh, &whole(field.dims)),
            before: before_edit.surface_difference_in(&fresh, &whole(field.dims)),
        }
    }

    #[test]
    fn a_smooth_window_over_the_whole_grid_is_the_fresh_field() {
        // The window reaches past the grid on every side: with the fresh field's shifts it
        // solves what preprocessing from scratch solves (a tunnel drilled through a slab
        // that meets the grid's border).
        let slab = |_: usize, _: usize, k: usize| (10..22).contains(&k);
        let hole = |i: usize, j: usize, _: usize| {
            let (x, y) = (i as f64 - 24.5, j as f64 - 23.2);
            x * x + y * y > 16.0
        };
        let edit = VoxelBox {
            lo: [16, 16, 8],
            hi: [33, 31, 24],
        };
        let drilled = |i, j, k| slab(i, j, k) && hole(i, j, k);
        let e = smooth_edit([48, 46, 32], slab, drilled, edit, true);
        assert!(e.before > 1.0, "the edit changes the field: {e:?}");
        // Equal to the single precision the solver runs in (an ulp at |f| ≈ 10 is 1e-6).
        assert!(e.whole < 1e-5, "{e:?}");
    }

    #[test]
    fn a_smooth_edit_is_close_to_the_fresh_field() {
        // A bump on one end of a long ellipsoid: the window covers a third of it.
        let ellipsoid = |i: usize, j: usize, k: usize| {
            let d = (DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(47.3, 14.6, 13.8))
                / DVec3::new(40.0, 9.0, 8.5);
            d.length_squared() <= 1.0
        };
        let bump = |i: usize, j: usize, k: usize| {
            (DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(80.0, 20.0, 14.0)).length()
                <= 4.5
        };
        let edit = VoxelBox {
            lo: [74, 14, 8],
            hi: [86, 26, 20],
        };
        let bumped = |i, j, k| ellipsoid(i, j, k) || bump(i, j, k);
        // Beyond the window the field is the old one: there it differs from the fresh one by
        // what the global volume matching moves.
        let e = smooth_edit([96, 30, 28], ellipsoid, bumped, edit, false);
        assert!(e.before > 1.0, "the edit changes the field: {e:?}");
        assert!(e.whole < 0.08 && e.window < 0.08, "{e:?}");
        // With the same shifts, what is left in the window is freezing the rest.
        let e = smooth_edit([96, 30, 28], ellipsoid, bumped, edit, true);
        assert!(e.window < 0.04, "{e:?}");
    }
}
