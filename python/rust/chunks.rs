//! Chunked preprocessing for `tricast.dask`: the plan of a Zarr mask's chunks, one chunk's
//! blocks computed (on any worker) as arrays, and the store written from them in order.

use crate::args::*;
use crate::errors::*;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::{PyOSError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use tricast::field::chunked::{chunk_blocks, ChunkBlocks, ChunkPlan};
use tricast::field::store::{ChunkedWriter, Overwrite, StoreWriter};
use tricast::field::FieldKind;
use tricast::progress::NoProgress;
use tricast::volume::{MaskRule, MaskSource, ReadOptions, ZarrMask};

/// A Zarr mask and how it is cut: what every task of a chunked preprocessing opens again.
struct Source {
    mask: ZarrMask,
    plan: ChunkPlan,
    kind: FieldKind,
}

fn open_source(
    path: &std::path::Path,
    field: &str,
    chunk: usize,
    level: Option<usize>,
    threshold: Option<f64>,
) -> PyResult<Source> {
    let kind = parse_kind(field, None, None)?;
    let rule = match threshold {
        None => MaskRule::NonZero,
        Some(t) if t.is_finite() => MaskRule::Threshold(t),
        Some(_) => return Err(value_error("threshold must be a finite number")),
    };
    let mask = ZarrMask::open(path, &ReadOptions { level }, rule).map_err(read_error)?;
    let plan = ChunkPlan::new(mask.dims(), &mask.affine(), kind, chunk).map_err(value_error)?;
    Ok(Source { mask, plan, kind })
}

/// The chunks of a Zarr mask: `count`, `chunk` (voxels per edge), `halo`, `dims` (padded grid),
/// and the reader's `warnings` (chunks not stored), for the client to say once.
#[pyfunction]
#[pyo3(signature = (path, field, chunk, level, threshold))]
pub(crate) fn chunk_plan<'py>(
    py: Python<'py>,
    path: PathBuf,
    field: &str,
    chunk: usize,
    level: Option<usize>,
    threshold: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = open_source(&path, field, chunk, level, threshold)?;
    let d = PyDict::new(py);
    d.set_item("count", s.plan.count())?;
    d.set_item("chunk", s.plan.chunk)?;
    d.set_item("halo", s.plan.halo)?;
    d.set_item("dims", s.plan.dims.to_vec())?;
    d.set_item("warnings", s.mask.warnings())?;
    Ok(d)
}

/// Chunk `c`'s blocks: (index int64, constant float32, stored bool, values float32), computed
/// with the GIL released.
#[pyfunction]
#[pyo3(signature = (path, field, chunk, level, threshold, c))]
#[allow(clippy::type_complexity)]
pub(crate) fn chunk_field<'py>(
    py: Python<'py>,
    path: PathBuf,
    field: &str,
    chunk: usize,
    level: Option<usize>,
    threshold: Option<f64>,
    c: usize,
) -> PyResult<(
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<f32>>,
)> {
    let s = open_source(&path, field, chunk, level, threshold)?;
    if c >= s.plan.count() {
        return Err(value_error(format!(
            "chunk {c} of {} chunks",
            s.plan.count()
        )));
    }
    let b = py
        .detach(|| chunk_blocks(&s.mask, &s.plan, s.kind, c, &NoProgress))
        .map_err(|e| PyOSError::new_err(e.to_string()))?;
    let index: Vec<i64> = b.index.iter().map(|&i| i as i64).collect();
    Ok((
        PyArray1::from_vec(py, index),
        PyArray1::from_vec(py, b.constant),
        PyArray1::from_vec(py, b.stored),
        PyArray1::from_vec(py, b.values),
    ))
}

/// A store written from chunks computed elsewhere: the mask first (at creation), then
/// `add` each chunk in order, then `finish`.
#[pyclass(name = "ChunkedStore", module = "tricast._tricast")]
pub(crate) struct PyChunkedStore {
    writer: Mutex<Option<ChunkedWriter>>,
}

#[pymethods]
impl PyChunkedStore {
    #[new]
    #[pyo3(signature = (out, path, field, chunk, level, threshold, overwrite))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        out: PathBuf,
        path: PathBuf,
        field: &str,
        chunk: usize,
        level: Option<usize>,
        threshold: Option<f64>,
        overwrite: bool,
    ) -> PyResult<PyChunkedStore> {
        let s = open_source(&path, field, chunk, level, threshold)?;
        let overwrite = if overwrite {
            Overwrite::Store
        } else {
            Overwrite::Never
        };
        let source = path.display().to_string();
        let mut w = StoreWriter::create(&out, overwrite, &source).map_err(store_error)?;
        let writer = py
            .detach(|| {
                w.mask(&s.mask, &NoProgress)?;
                w.chunked(&s.plan, s.kind)
            })
            .map_err(store_error)?;
        Ok(PyChunkedStore {
            writer: Mutex::new(Some(writer)),
        })
    }

    /// One chunk's blocks, as `chunk_field` returns them.
    fn add(
        &self,
        py: Python<'_>,
        index: PyReadonlyArray1<'_, i64>,
        constant: PyReadonlyArray1<'_, f32>,
        stored: PyReadonlyArray1<'_, bool>,
        values: PyReadonlyArray1<'_, f32>,
    ) -> PyResult<()> {
        let index: Vec<usize> = index
            .as_array()
            .iter()
            .map(|&i| usize::try_from(i).map_err(|_| value_error("a negative block index")))
            .collect::<PyResult<_>>()?;
        let blocks = ChunkBlocks {
            index,
            constant: constant.as_array().to_vec(),
            stored: stored.as_array().to_vec(),
            values: values.as_array().to_vec(),
        };
        let mut guard = self.lock()?;
        let w = guard
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("the store is finished"))?;
        py.detach(|| w.add(&blocks)).map_err(store_error)
    }

    /// The tables and the header; the store takes its name.
    fn finish(&self, py: Python<'_>) -> PyResult<()> {
        let w = self
            .lock()?
            .take()
            .ok_or_else(|| PyRuntimeError::new_err("the store is finished"))?;
        py.detach(|| w.finish(&NoProgress)).map_err(store_error)
    }
}

impl PyChunkedStore {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Option<ChunkedWriter>>> {
        self.writer
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the store was poisoned by a panic"))
    }
}
