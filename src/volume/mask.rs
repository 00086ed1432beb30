use super::{Volume, VolumeError};
use glam::DMat4;
use rayon::prelude::*;

/// How voxel values become inside/outside.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum MaskRule {
    /// `value > 0` (the default).
    #[default]
    NonZero,
    /// `value == label` (one label of a label map).
    Label(i64),
    /// `value > threshold` (gray data).
    Threshold(f64),
}

impl MaskRule {
    /// Is a voxel of value `v` inside?
    #[inline]
    pub fn holds(self, v: f64) -> bool {
        match self {
            MaskRule::NonZero => v > 0.0,
            MaskRule::Label(l) => v == l as f64,
            MaskRule::Threshold(t) => v > t,
        }
    }
}

/// A binary volume: `inside[i + nx*(j + ny*k)]`, with the affine of the volume it came from.
#[derive(Debug, Clone)]
pub struct Mask {
    pub dims: [usize; 3],
    pub inside: Vec<bool>,
    pub affine: DMat4,
}

impl Mask {
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> bool {
        self.inside[self.index(i, j, k)]
    }
    pub fn count_inside(&self) -> usize {
        self.inside.iter().filter(|&&b| b).count()
    }
    pub fn spacing(&self) -> [f64; 3] {
        super::spacing_of(&self.affine)
    }
    /// Inclusive index range of the inside voxels per axis (`None` for an empty mask).
    pub fn inside_bounds(&self) -> Option<([usize; 3], [usize; 3])> {
        let [nx, ny, _] = self.dims;
        let (mut lo, mut hi) = ([usize::MAX; 3], [0; 3]);
        for (v, _) in self.inside.iter().enumerate().filter(|(_, &b)| b) {
            let c = [v % nx, (v / nx) % ny, v / (nx * ny)];
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        (lo[0] != usize::MAX).then_some((lo, hi))
    }
    /// The smallest box holding every voxel where `self` and `other` (one grid) differ, as
    /// (lowest index, one past the highest) per axis; `None` when they are equal or their
    /// grids differ in size.
    pub fn differing_box(&self, other: &Mask) -> Option<([usize; 3], [usize; 3])> {
        if self.dims != other.dims {
            return None;
        }
        let [nx, ny, _] = self.dims;
        let (mut lo, mut hi) = ([usize::MAX; 3], [0; 3]);
        for (v, _) in self
            .inside
            .iter()
            .zip(&other.inside)
            .enumerate()
            .filter(|(_, (a, b))| a != b)
        {
            let c = [v % nx, (v / nx) % ny, v / (nx * ny)];
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a] + 1);
            }
        }
        (lo[0] != usize::MAX).then_some((lo, hi))
    }
    /// Build a mask from a closure over index coordinates (tests and analytic shapes).
    pub fn from_fn(
        dims: [usize; 3],
        affine: DMat4,
        f: impl Fn(usize, usize, usize) -> bool,
    ) -> Mask {
        let mut inside = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    inside.push(f(i, j, k));
                }
            }
        }
        Mask {
            dims,
            inside,
            affine,
        }
    }
}

pub(super) fn make_mask(vol: &Volume, rule: MaskRule) -> Result<Mask, VolumeError> {
    let n = vol.len();
    let inside: Vec<bool> = (0..n)
        .into_par_iter()
        .with_min_len(1 << 16)
        .map(|i| rule.holds(vol.voxels.get(i)))
        .collect();
    let mask = Mask {
        dims: vol.dims,
        inside,
        affine: vol.affine,
    };
    if mask.count_inside() == 0 {
        let what = match rule {
            MaskRule::NonZero => "no voxel is > 0".to_string(),
            MaskRule::Label(l) => format!("label {l} is not present"),
            MaskRule::Threshold(t) => format!("no voxel is > {t}"),
        };
        return Err(VolumeError::new(&vol.source, format!("empty mask: {what}")));
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_bounds_are_the_inclusive_index_range() {
        let m = Mask::from_fn([9, 7, 5], DMat4::IDENTITY, |i, j, k| {
            (2..=6).contains(&i) && j == 3 && (1..=4).contains(&k)
        });
        assert_eq!(m.inside_bounds(), Some(([2, 3, 1], [6, 3, 4])));
        let empty = Mask::from_fn([4, 4, 4], DMat4::IDENTITY, |_, _, _| false);
        assert_eq!(empty.inside_bounds(), None);
    }
}
