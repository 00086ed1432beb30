//! `tricast._tricast`: the extension module under the `tricast` Python package
//! (`python/src/tricast`). It only converts: NumPy arrays to volumes and frames to arrays, Python
//! arguments to the library's options, the library's errors to Python exceptions. It releases
//! the GIL for every long call; preprocessing runs on a worker thread while the calling thread
//! reports progress, watches Ctrl-C and a cancel event, and waits.
//!
//! Errors: a file that cannot be read → `OSError` (`FileNotFoundError` when it is missing),
//! bad values or arguments → `ValueError`, more memory than the machine has → `MemoryError`,
//! no Vulkan device → `RuntimeError`, a cancelled preprocessing → `tricast.CancelledError`
//! (`KeyboardInterrupt` for Ctrl-C). A Rust panic becomes pyo3's `PanicException` on the
//! calling thread, and a `RuntimeError` when it happens on the worker.

mod args;
mod chunks;
mod errors;
mod py_scene;
mod py_volume;
mod worker;

use crate::args::*;
use crate::errors::*;
use crate::py_scene::*;
use crate::py_volume::*;
use crate::worker::*;
use glam::DVec3;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use tricast::field::store::{Overwrite, StoreWriter};
use tricast::scene::SceneError;

/// A triangle mesh of the field's zero set (`tricast mesh`): vertices and normals (N, 3)
/// float64 in world x, y, z; faces (M, 3) int64, counter-clockwise seen from outside.
#[pyfunction]
#[pyo3(signature = (volume, field, labels, threshold, refine, clip, decimate, max_error, progress, cancel))]
#[allow(clippy::too_many_arguments)]
fn mesh<'py>(
    py: Python<'py>,
    volume: &PyVolume,
    field: &str,
    labels: Option<&Bound<'_, PyAny>>,
    threshold: Option<f64>,
    refine: u32,
    clip: Vec<[f64; 4]>,
    decimate: Option<usize>,
    max_error: f64,
    progress: Option<&Bound<'_, PyAny>>,
    cancel: Option<&Bound<'_, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = mesh_kind(field, refine)?;
    let opts = mesh_options(refine, &clip, decimate, max_error)?;
    let selection = selection(labels, threshold, None, None)?;
    let vol = volume.inner.clone();
    let m = run_cancellable(py, progress, cancel, move |p| {
        let selected = selection.apply(&vol)?;
        let f = tricast::field::Field::from_owned_mask_with(selected.mask, kind, p)?;
        if f.inside_bounds_world().is_none() {
            return Err(SceneError::Input(
                "the mask has no surface left after preprocessing".into(),
            ));
        }
        let source = tricast::mesh::MeshSource::Field(std::sync::Arc::new(f));
        let mut meshes = source.meshes(&opts, p)?;
        Ok(meshes.swap_remove(0).mesh)
    })?;
    mesh_dict(py, &m)
}

/// The field kind of a mesh's `field` argument, and its `refine` checked.
fn mesh_kind(field: &str, refine: u32) -> PyResult<tricast::field::FieldKind> {
    check_refine(refine)?;
    parse_kind(field, None, None)
}

/// How a mesh is made: refined, clipped by `clip`'s planes and capped, simplified to at most
/// `decimate` triangles at most `max_error` voxels off; each checked.
pub(crate) fn mesh_options(
    refine: u32,
    clip: &[[f64; 4]],
    decimate: Option<usize>,
    max_error: f64,
) -> PyResult<tricast::mesh::MeshOptions> {
    check_refine(refine)?;
    let decimate = decimate
        .map(|t| tricast::mesh::DecimateTo::new(t, max_error).map_err(value_error))
        .transpose()?;
    Ok(tricast::mesh::MeshOptions {
        refine,
        clip: clip_planes(clip)?,
        decimate,
    })
}

/// A mesh's `refine` (times each triangle is split in four) checked.
fn check_refine(refine: u32) -> PyResult<()> {
    if refine > 3 {
        return Err(value_error("refine must be 0 to 3"));
    }
    Ok(())
}

/// `vertices`, `normals` (N, 3) float64 and `faces` (M, 3) int64 of `m`.
pub(crate) fn mesh_dict<'py>(
    py: Python<'py>,
    m: &tricast::mesh::Mesh,
) -> PyResult<Bound<'py, PyDict>> {
    let flat = |v: &[DVec3]| -> Vec<f64> { v.iter().flat_map(|p| p.to_array()).collect() };
    let d = PyDict::new(py);
    let (nv, nt) = (m.positions.len(), m.triangles.len());
    d.set_item(
        "vertices",
        PyArray1::from_vec(py, flat(&m.positions)).reshape([nv, 3])?,
    )?;
    d.set_item(
        "normals",
        PyArray1::from_vec(py, flat(&m.normals)).reshape([nv, 3])?,
    )?;
    let faces: Vec<i64> = m
        .triangles
        .iter()
        .flatten()
        .map(|&i| i64::from(i))
        .collect();
    d.set_item("faces", PyArray1::from_vec(py, faces).reshape([nt, 3])?)?;
    Ok(d)
}

/// A mesh per selected label (`tricast mesh --each-label`), by label value, each as [`mesh`]
/// gives it; where labels touch, their meshes share the interface's vertices.
#[pyfunction]
#[pyo3(signature = (volume, field, labels, refine, progress, cancel))]
fn label_meshes<'py>(
    py: Python<'py>,
    volume: &PyVolume,
    field: &str,
    labels: Option<&Bound<'_, PyAny>>,
    refine: u32,
    progress: Option<&Bound<'_, PyAny>>,
    cancel: Option<&Bound<'_, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = mesh_kind(field, refine)?;
    let selection = selection(labels, None, None, None)?;
    let vol = volume.inner.clone();
    let meshes = run_cancellable(py, progress, cancel, move |p| {
        let selected = selection.apply(&vol)?;
        let Some(labels) = selected.labels else {
            return Err(SceneError::Input(
                "a mesh per label needs labels (labels=\"all\" or a list of values)".into(),
            ));
        };
        // A malformed memory limit is a bad argument; too little memory, a MemoryError.
        tricast::field::memory::available_memory().map_err(SceneError::Input)?;
        tricast::mesh::check_label_meshes_fit(&labels.map, kind).map_err(SceneError::Memory)?;
        Ok(tricast::mesh::label_meshes(
            &labels.map,
            selected.mask.affine,
            kind,
            refine,
            p,
        )?)
    })?;
    let d = PyDict::new(py);
    for m in &meshes {
        d.set_item(m.value, mesh_dict(py, &m.mesh)?)?;
    }
    Ok(d)
}

/// Write a mesh (`vertices`, `normals` (N, 3) in world x, y, z; `faces` (M, 3) vertex indices)
/// to `path` with `tricast mesh`'s writers: binary PLY, binary STL or OBJ by its extension, under
/// a temporary name renamed into place. An existing file is replaced only with `overwrite`.
#[pyfunction]
#[pyo3(signature = (path, vertices, normals, faces, overwrite))]
fn write_mesh(
    py: Python<'_>,
    path: PathBuf,
    vertices: PyReadonlyArray2<'_, f64>,
    normals: PyReadonlyArray2<'_, f64>,
    faces: PyReadonlyArray2<'_, i64>,
    overwrite: bool,
) -> PyResult<()> {
    tricast::mesh::MeshFormat::of(&path).map_err(|e| value_error(format!("{e:#}")))?;
    if !overwrite && path.exists() {
        return Err(pyo3::exceptions::PyFileExistsError::new_err(format!(
            "{}: exists (overwrite=True replaces it)",
            path.display()
        )));
    }
    let (v, n, f) = (vertices.as_array(), normals.as_array(), faces.as_array());
    if v.ncols() != 3 || n.ncols() != 3 || f.ncols() != 3 {
        return Err(value_error(
            "vertices, normals and faces must each have 3 columns",
        ));
    }
    if n.nrows() != v.nrows() {
        return Err(value_error(format!(
            "{} normals for {} vertices",
            n.nrows(),
            v.nrows()
        )));
    }
    if v.nrows() > u32::MAX as usize {
        return Err(value_error(
            "more vertices than the formats index (2³² − 1)",
        ));
    }
    if v.iter().chain(n.iter()).any(|x| !x.is_finite()) {
        return Err(value_error("vertices and normals must be finite"));
    }
    let vertex = |i: i64| {
        u32::try_from(i)
            .ok()
            .filter(|&i| (i as usize) < v.nrows())
            .ok_or_else(|| {
                value_error(format!(
                    "face index {i} is not a vertex (0 … {})",
                    v.nrows() as i64 - 1
                ))
            })
    };
    let triangles = f
        .rows()
        .into_iter()
        .map(|r| Ok([vertex(r[0])?, vertex(r[1])?, vertex(r[2])?]))
        .collect::<PyResult<Vec<[u32; 3]>>>()?;
    let row = |a: &numpy::ndarray::ArrayView2<'_, f64>, i: usize| {
        DVec3::new(a[[i, 0]], a[[i, 1]], a[[i, 2]])
    };
    let mesh = tricast::mesh::Mesh {
        positions: (0..v.nrows()).map(|i| row(&v, i)).collect(),
        normals: (0..n.nrows()).map(|i| row(&n, i)).collect(),
        triangles,
    };
    py.detach(|| tricast::mesh::write_mesh(&path, &mesh))
        .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{e:#}")))
}

/// Preprocess `volume` and write the field, the mask and the labels as a store at `path`
/// (`tricast preprocess`); the destination is checked before the preprocessing.
#[pyfunction]
#[pyo3(signature = (volume, path, field, labels, threshold, colors, h_weight, h_offset, overwrite, progress, cancel))]
#[allow(clippy::too_many_arguments)]
fn preprocess(
    py: Python<'_>,
    volume: &PyVolume,
    path: PathBuf,
    field: &str,
    labels: Option<&Bound<'_, PyAny>>,
    threshold: Option<f64>,
    colors: Option<&Bound<'_, PyAny>>,
    h_weight: Option<f64>,
    h_offset: Option<f64>,
    overwrite: bool,
    progress: Option<&Bound<'_, PyAny>>,
    cancel: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    let kind = parse_kind(field, h_weight, h_offset)?;
    let selection = selection(labels, threshold, colors, None)?;
    let overwrite = if overwrite {
        Overwrite::Store
    } else {
        Overwrite::Never
    };
    let vol = volume.inner.clone();
    let source = vol.source.display().to_string();
    let mut writer = StoreWriter::create(&path, overwrite, &source).map_err(store_error)?;
    run_cancellable(py, progress, cancel, move |p| {
        let selected = selection.apply(&vol)?;
        drop(vol);
        writer.mask(&selected.mask, p)?;
        if let Some(l) = &selected.labels {
            writer.labels(l, p)?;
        }
        let f = tricast::field::Field::from_owned_mask_with(selected.mask, kind, p)?;
        if f.inside_bounds_world().is_none() {
            return Err(SceneError::Input(
                "the mask has no surface left after preprocessing".into(),
            ));
        }
        Ok(writer.finish(&f, p)?)
    })
}

/// Panics on purpose: the tests check that a panic reaches Python as an exception.
#[pyfunction]
fn _panic_for_tests(on_worker: bool, py: Python<'_>) -> PyResult<()> {
    if on_worker {
        run_cancellable(py, None, None, |_| -> Result<(), SceneError> {
            panic!("a test panic on the worker")
        })
    } else {
        panic!("a test panic on the calling thread")
    }
}

#[pymodule]
fn _tricast(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVolume>()?;
    m.add_class::<PyScene>()?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(mesh, m)?)?;
    m.add_function(wrap_pyfunction!(label_meshes, m)?)?;
    m.add_function(wrap_pyfunction!(write_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(preprocess, m)?)?;
    m.add_function(wrap_pyfunction!(chunks::chunk_plan, m)?)?;
    m.add_function(wrap_pyfunction!(chunks::chunk_field, m)?)?;
    m.add_class::<chunks::PyChunkedStore>()?;
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    m.add("CancelledError", m.py().get_type::<CancelledError>())?;
    let thresholds = PyDict::new(m.py());
    thresholds.set_item("hit_tolerance", tricast::analysis::HIT_TOLERANCE)?;
    thresholds.set_item("min_hit_agreement", tricast::analysis::MIN_HIT_AGREEMENT)?;
    thresholds.set_item(
        "min_hit_point_agreement",
        tricast::analysis::MIN_HIT_POINT_AGREEMENT,
    )?;
    thresholds.set_item(
        "min_colour_agreement",
        tricast::analysis::MIN_COLOUR_AGREEMENT,
    )?;
    m.add("COMPARE_THRESHOLDS", thresholds)?;
    m.add("ROWS_HALO", tricast::render::ROWS_HALO)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
