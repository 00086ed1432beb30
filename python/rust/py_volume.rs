//! `tricast._tricast.Volume` and `load`: arrays and files to the library's volumes.

use crate::errors::*;
use glam::DMat4;
use numpy::{PyArray1, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;
use tricast::volume::{self, Volume, Voxels};

/// Blocks from this size on are fresh mappings, asked for huge pages and copied on all cores.
/// Smaller ones come from glibc's heap once a first big one was freed (its mmap threshold grows
/// up to 32 MiB), already faulted in: one memcpy is fastest there.
pub(crate) const HUGE_PAGES_FROM: usize = 32 << 20;

/// Ask Linux to back a large, not yet touched allocation with transparent huge pages (where
/// they are enabled in `madvise` mode, as on Debian): 512 times fewer page faults on first write.
pub(crate) fn advise_huge_pages<T>(v: &mut [T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = v.as_mut_ptr() as usize;
        let end = start + std::mem::size_of_val(v);
        let aligned = start.next_multiple_of(HUGE);
        if end > aligned + HUGE {
            // SAFETY: the range lies inside `v`'s allocation; MADV_HUGEPAGE changes only how the
            // kernel backs the pages, never their contents, and a failure is harmless.
            unsafe {
                libc::madvise(
                    aligned as *mut libc::c_void,
                    (end - aligned) / HUGE * HUGE,
                    libc::MADV_HUGEPAGE,
                );
            }
        }
    }
}

/// A grid of values with its voxel-to-world affine (`tricast.Volume` wraps it).
#[pyclass(frozen, name = "Volume", module = "tricast._tricast")]
pub(crate) struct PyVolume {
    pub(crate) inner: Arc<Volume>,
}

#[pymethods]
impl PyVolume {
    /// From a 1-D array of `uint8`, `int16`, `uint16`, `int32` or `float32` values in x-fastest
    /// order, its dims `(nx, ny, nz)` and the 4x4 affine (rows). The values are copied once.
    #[staticmethod]
    fn from_values(
        py: Python<'_>,
        values: &Bound<'_, PyUntypedArray>,
        dims: [usize; 3],
        affine: [[f64; 4]; 4],
        source: String,
    ) -> PyResult<PyVolume> {
        if values.ndim() != 1 {
            return Err(value_error("values must be a 1-D array"));
        }
        // A zeroed vector is mapped lazily: asked for huge pages (as NumPy does for its own
        // arrays) and written in parallel, the copy costs about what NumPy's does.
        fn copy<T: numpy::Element + Copy + Default + Send + Sync>(
            a: &Bound<'_, PyUntypedArray>,
        ) -> PyResult<Vec<T>> {
            let a = a
                .cast::<PyArray1<T>>()
                .map_err(|e| value_error(e.to_string()))?;
            let view = a.readonly();
            let src = view
                .as_slice()
                .map_err(|_| value_error("values must be contiguous"))?;
            if std::mem::size_of_val(src) < HUGE_PAGES_FROM {
                return Ok(src.to_vec()); // glibc's heap, one memcpy
            }
            let mut out = vec![T::default(); src.len()];
            advise_huge_pages(&mut out);
            out.par_chunks_mut(1 << 16)
                .zip(src.par_chunks(1 << 16))
                .for_each(|(d, s)| d.copy_from_slice(s));
            Ok(out)
        }
        let dt = values.dtype();
        let is = |other: Bound<'_, numpy::PyArrayDescr>| dt.is_equiv_to(&other);
        let voxels = if is(numpy::dtype::<u8>(py)) {
            Voxels::U8(copy(values)?)
        } else if is(numpy::dtype::<i16>(py)) {
            Voxels::I16(copy(values)?)
        } else if is(numpy::dtype::<u16>(py)) {
            Voxels::U16(copy(values)?)
        } else if is(numpy::dtype::<i32>(py)) {
            Voxels::I32(copy(values)?)
        } else if is(numpy::dtype::<f32>(py)) {
            Voxels::F32(copy(values)?)
        } else {
            return Err(value_error(format!(
                "unsupported value type {} (expected uint8, int16, uint16, int32 or float32 in native byte order)",
                dt.str()?
            )));
        };
        let affine = DMat4::from_cols_array_2d(&affine).transpose();
        let source = PathBuf::from(source);
        let vol = py
            .detach(|| Volume::from_voxels(dims, voxels, affine, source))
            .map_err(value_error)?;
        Ok(PyVolume {
            inner: Arc::new(vol),
        })
    }

    /// (nx, ny, nz): x is the fastest axis in memory.
    #[getter]
    fn dims(&self) -> (usize, usize, usize) {
        let [x, y, z] = self.inner.dims;
        (x, y, z)
    }

    /// Voxel index (i, j, k, 1) → world (x, y, z, 1), as rows.
    #[getter]
    fn affine(&self) -> [[f64; 4]; 4] {
        self.inner.affine.transpose().to_cols_array_2d()
    }

    /// Length of each index axis in world units.
    #[getter]
    fn spacing(&self) -> (f64, f64, f64) {
        let [x, y, z] = self.inner.spacing();
        (x, y, z)
    }

    /// The value type as stored: uint8, int16, uint16, int32 or float32.
    #[getter]
    fn dtype(&self) -> &'static str {
        self.inner.voxels.type_name()
    }

    /// Where the values came from (a path, or a description of the array).
    #[getter]
    fn source(&self) -> String {
        self.inner.source.display().to_string()
    }

    /// The values as a 1-D array in x-fastest order (a copy).
    fn values<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        match &self.inner.voxels {
            Voxels::U8(v) => PyArray1::from_slice(py, v).into_any(),
            Voxels::I16(v) => PyArray1::from_slice(py, v).into_any(),
            Voxels::U16(v) => PyArray1::from_slice(py, v).into_any(),
            Voxels::I32(v) => PyArray1::from_slice(py, v).into_any(),
            Voxels::F32(v) => PyArray1::from_slice(py, v).into_any(),
        }
    }

    /// Every value present (sorted, 0 included) with its voxel count; integer data only.
    fn label_counts(&self, py: Python<'_>) -> PyResult<Vec<(i64, usize)>> {
        let vol = self.inner.clone();
        py.detach(move || volume::value_counts(&vol.voxels))
            .map_err(value_error)
    }
}

/// Read a volume file or Zarr store (every format the CLI reads), with the GIL released;
/// `level` picks an OME-Zarr resolution level. What the reader warns of (missing Zarr chunks)
/// becomes a Python `UserWarning`.
#[pyfunction]
#[pyo3(signature = (path, level=None))]
pub(crate) fn load(py: Python<'_>, path: PathBuf, level: Option<usize>) -> PyResult<PyVolume> {
    let opts = volume::ReadOptions { level };
    let said = crate::worker::Shared::default();
    let vol = py
        .detach(|| volume::load_options_with(&path, &opts, |_, _| Ok(()), &said))
        .map_err(read_error)?;
    said.flush_warnings(py)?;
    Ok(PyVolume {
        inner: Arc::new(vol),
    })
}
