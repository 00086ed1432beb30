//! Volumes in, masks out: file readers (NIfTI-1, NRRD, MetaImage, NumPy `.npy`, raw + JSON
//! sidecar), the voxel grid with its index-to-world affine, and the rules that turn values into
//! a binary mask; label maps and their colours.
//!
//! Convention everywhere: index `[x, y, z]`, x fastest; voxel `(i, j, k)` has its centre at
//! `affine * (i, j, k, 1)` in world coordinates. The world frame is NIfTI's RAS: readers of
//! formats whose world is LPS (NRRD and MetaImage as Slicer and ITK write them) convert it,
//! RAS = diag(-1, -1, 1) · LPS.

mod decode;
mod error;
mod geometry;
mod labels;
mod mask;
mod metaimage;
mod nifti;
mod npy;
mod nrrd;
mod palette;
mod payload;
mod raw;
mod source;
mod stats;
mod zarr;

pub use error::VolumeError;
pub use labels::{format_runs, value_counts, LabelMap, LabelSet, MAX_SELECTED_LABELS};
pub use mask::{Mask, MaskRule};
pub use nrrd::segment_colours;
pub use palette::{
    default_colour, hsv_to_rgb, palette_for, parse_colour_table, read_colour_table, ColourTable,
};
pub use source::MaskSource;
pub use stats::VolumeInfo;
pub use zarr::{is_zarr, levels as zarr_levels, Level as ZarrLevel, ZarrMask};

use crate::progress::{NoProgress, Progress};
use glam::{DMat4, DVec3};
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// Voxel values as stored in the file (no conversion, so label maps stay exact).
#[derive(Debug, Clone)]
pub enum Voxels {
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    F32(Vec<f32>),
}

impl Voxels {
    pub fn len(&self) -> usize {
        match self {
            Voxels::U8(v) => v.len(),
            Voxels::I16(v) => v.len(),
            Voxels::U16(v) => v.len(),
            Voxels::I32(v) => v.len(),
            Voxels::F32(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Value of voxel at linear index `i` (x fastest).
    #[inline]
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Voxels::U8(v) => v[i] as f64,
            Voxels::I16(v) => v[i] as f64,
            Voxels::U16(v) => v[i] as f64,
            Voxels::I32(v) => v[i] as f64,
            Voxels::F32(v) => v[i] as f64,
        }
    }
    /// Bytes per value.
    pub fn item_size(&self) -> usize {
        match self {
            Voxels::U8(_) => 1,
            Voxels::I16(_) | Voxels::U16(_) => 2,
            Voxels::I32(_) | Voxels::F32(_) => 4,
        }
    }
    pub fn type_name(&self) -> &'static str {
        match self {
            Voxels::U8(_) => "uint8",
            Voxels::I16(_) => "int16",
            Voxels::U16(_) => "uint16",
            Voxels::I32(_) => "int32",
            Voxels::F32(_) => "float32",
        }
    }
}

/// A 3D grid of values with its voxel-index-to-world affine.
#[derive(Debug, Clone)]
pub struct Volume {
    pub dims: [usize; 3],
    pub voxels: Voxels,
    /// Voxel index (i, j, k) -> world (x, y, z): centre of voxel (i, j, k).
    pub affine: DMat4,
    /// Where it came from (for messages).
    pub source: PathBuf,
}

impl Volume {
    /// A volume from values already in memory (x fastest), checked as the readers check a
    /// file's: `dims` match the values, no NaN or infinity, a finite non-singular affine.
    /// `source` names it in messages.
    pub fn from_voxels(
        dims: [usize; 3],
        voxels: Voxels,
        affine: DMat4,
        source: PathBuf,
    ) -> Result<Volume, VolumeError> {
        let fail = |m: String| VolumeError::new(&source, m);
        let n = dims
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .filter(|&n| n > 0)
            .ok_or_else(|| fail(format!("dims {dims:?} hold no voxel or overflow")))?;
        if n != voxels.len() {
            return Err(fail(format!(
                "dims {}×{}×{} need {n} values, got {}",
                dims[0],
                dims[1],
                dims[2],
                voxels.len()
            )));
        }
        decode::check_finite(&voxels).map_err(fail)?;
        geometry::check_affine(&affine, "the affine").map_err(fail)?;
        Ok(Volume {
            dims,
            voxels,
            affine,
            source,
        })
    }

    /// Length of each index axis in world units (columns of the affine's linear part).
    pub fn spacing(&self) -> [f64; 3] {
        spacing_of(&self.affine)
    }
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }
    /// Turn values into a binary mask. Errors when no voxel is inside, or when every voxel is
    /// inside and no surface remains after border padding is impossible (never: padding closes it),
    /// so only the empty mask is an error here.
    pub fn mask(&self, rule: MaskRule) -> Result<Mask, VolumeError> {
        mask::make_mask(self, rule)
    }
    /// The label of every voxel for a selection of labels: its mask is the union of the
    /// selected labels. Errors when a requested label is absent or the values are not integers.
    pub fn label_map(&self, set: &LabelSet) -> Result<LabelMap, VolumeError> {
        labels::make_label_map(self, set)
    }
}

/// Lengths of the three columns of the affine's linear part.
pub fn spacing_of(affine: &DMat4) -> [f64; 3] {
    [
        affine.x_axis.truncate().length(),
        affine.y_axis.truncate().length(),
        affine.z_axis.truncate().length(),
    ]
}

/// The smallest of [`spacing_of`]: the world length of a field's unit (one voxel).
pub fn smallest_spacing(affine: &DMat4) -> f64 {
    spacing_of(affine).into_iter().fold(f64::INFINITY, f64::min)
}

/// World position of the centre of voxel `(i, j, k)` (fractional indices allowed).
pub fn index_to_world(affine: &DMat4, p: DVec3) -> DVec3 {
    affine.transform_point3(p)
}

thread_local! {
    /// The size check of [`load_checked`] while it runs on this thread.
    static SIZE_CHECK: std::cell::RefCell<Option<SizeCheck>> = const { std::cell::RefCell::new(None) };
}

type SizeCheck = Box<dyn Fn([usize; 3], usize) -> Result<(), String>>;

/// [`load`], calling `check(dims, bytes per voxel)` as soon as the header has given the size,
/// before the voxel data is read or allocated; its error refuses the file. (The readers reach
/// it through their shared size check, `decode::checked_sizes`, on the calling thread.)
pub fn load_checked(
    path: &Path,
    check: impl Fn([usize; 3], usize) -> Result<(), String> + 'static,
) -> Result<Volume, VolumeError> {
    load_with(path, check, &NoProgress)
}

/// [`load_checked`], reporting the reading of the voxel data to `progress` as a stage
/// "reading NAME" in bytes of the file (compressed bytes for a compressed file); a cancel stops
/// the read with an error.
pub fn load_with(
    path: &Path,
    check: impl Fn([usize; 3], usize) -> Result<(), String> + 'static,
    progress: &dyn Progress,
) -> Result<Volume, VolumeError> {
    load_options_with(path, &ReadOptions::default(), check, progress)
}

/// What a reader may be asked beyond the path.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// The resolution level of a multiscale image (OME-Zarr); `None`: level 0. Refused for
    /// formats without levels.
    pub level: Option<usize>,
}

/// [`load_with`] with [`ReadOptions`].
pub fn load_options_with(
    path: &Path,
    opts: &ReadOptions,
    check: impl Fn([usize; 3], usize) -> Result<(), String> + 'static,
    progress: &dyn Progress,
) -> Result<Volume, VolumeError> {
    struct Reset;
    impl Drop for Reset {
        fn drop(&mut self) {
            SIZE_CHECK.with(|c| *c.borrow_mut() = None);
        }
    }
    SIZE_CHECK.with(|c| *c.borrow_mut() = Some(Box::new(check)));
    let _reset = Reset;
    load_reporting(path, opts, progress)
}

/// The check [`load_checked`] installed, if any.
pub(crate) fn size_check(dims: [usize; 3], item: usize) -> Result<(), String> {
    SIZE_CHECK.with(|c| c.borrow().as_ref().map_or(Ok(()), |f| f(dims, item)))
}

/// Load a volume, choosing the reader by file name: `.nii`, `.nii.gz`; `.nrrd`, `.nhdr`
/// (NRRD, e.g. Slicer's `.seg.nrrd`); `.mha`, `.mhd` (MetaImage); `.npy` (NumPy); or `.json` /
/// `.raw` (raw data with a JSON sidecar, as in `../shared/data`).
pub fn load(path: &Path) -> Result<Volume, VolumeError> {
    load_reporting(path, &ReadOptions::default(), &NoProgress)
}

/// The files a volume at `path` is read from: the file itself and the data file its header
/// names (a `.json` sidecar's raw file, a `.mhd` or `.nhdr` header's data file; a `.raw` file's
/// sidecar). For a Zarr store, its folder. What `tricast view --watch` follows.
pub fn source_files(path: &Path) -> Vec<PathBuf> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let other = if name.ends_with(".nhdr") {
        nrrd::data_file(path)
    } else if name.ends_with(".mhd") {
        metaimage::data_file(path)
    } else if name.ends_with(".json") || name.ends_with(".raw") {
        raw::companion(path)
    } else {
        None
    };
    std::iter::once(path.to_path_buf()).chain(other).collect()
}

fn load_reporting(
    path: &Path,
    opts: &ReadOptions,
    progress: &dyn Progress,
) -> Result<Volume, VolumeError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if !path.exists() {
        return Err(VolumeError::new(path, "no such file"));
    }
    if zarr::is_zarr(path) {
        return zarr::read(path, opts, progress);
    }
    if name.ends_with(".zarr") {
        return Err(VolumeError::new(
            path,
            "not a Zarr array or group (no zarr.json, .zarray or .zgroup in it)",
        ));
    }
    if opts.level.is_some() {
        return Err(VolumeError::new(
            path,
            "--level applies to multiscale images (OME-Zarr) only",
        ));
    }
    if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        nifti::read(path, progress)
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        nrrd::read(path, progress)
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        metaimage::read(path, progress)
    } else if name.ends_with(".npy") {
        npy::read(path, progress)
    } else if name.ends_with(".json") || name.ends_with(".raw") {
        raw::read(path, progress)
    } else {
        Err(VolumeError::new(
            path,
            "unknown file type (expected .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .npy, \
             .raw/.json with a JSON sidecar, or a Zarr / OME-Zarr directory)",
        ))
    }
}

/// A data file's reader that reports the bytes read to a [`Progress`] (one stage, the file's
/// length as its total) and fails with "cancelled" once the receiver cancels.
pub(crate) struct ProgressReader<'p, R> {
    inner: R,
    progress: &'p dyn Progress,
}

impl<'p, R> ProgressReader<'p, R> {
    pub(crate) fn new(inner: R, path: &Path, total: u64, progress: &'p dyn Progress) -> Self {
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        progress.stage(&format!("reading {name}"), total);
        ProgressReader { inner, progress }
    }
}

impl<R: Read> Read for ProgressReader<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.progress.cancelled() {
            return Err(io::Error::other("cancelled"));
        }
        let n = self.inner.read(buf)?;
        self.progress.advance(n as u64);
        Ok(n)
    }
}

impl<R: Seek> Seek for ProgressReader<'_, R> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.inner.seek(pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::testing::Recorder;

    fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name)
    }

    #[test]
    fn reading_reports_the_file_bytes_and_stops_on_cancel() {
        for name in ["analytic_sphere_64.nii.gz", "analytic_sphere_64.json"] {
            let path = data(name);
            let r = Recorder::new(None);
            let v = load_with(&path, |_, _| Ok(()), &r).expect("reads");
            assert_eq!(v.dims, [64, 64, 64]);
            let stages = r.stages();
            assert_eq!(stages.len(), 1, "{stages:?}");
            let (stage, total, done) = &stages[0];
            assert!(stage.starts_with("reading analytic_sphere_64"), "{stage}");
            // The whole data file, in bytes of the file (compressed for .nii.gz).
            let file = if name.ends_with(".json") {
                path.with_extension("raw")
            } else {
                path.clone()
            };
            let len = std::fs::metadata(&file).unwrap().len();
            assert_eq!(*total, len, "{name}");
            assert!(
                *done >= len * 9 / 10 && *done <= len,
                "{name}: {done} of {len}"
            );
            // A receiver that cancels: a clear error, no volume.
            let r = Recorder::new(Some(0));
            match load_with(&path, |_, _| Ok(()), &r) {
                Ok(_) => panic!("{name}: read although cancelled"),
                Err(e) => assert!(e.to_string().contains("cancelled"), "{e}"),
            }
        }
    }
}
