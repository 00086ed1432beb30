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

use clap::ValueEnum;
use glam::{DMat4, DVec3};
use numpy::{PyArray1, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{
    PyException, PyFileNotFoundError, PyMemoryError, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tricast::field::{smooth, FieldKind, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use tricast::progress::Progress;
use tricast::render::{
    CameraRequest, Filter, Frame, Mode, NormalMethod, RenderSettings, Renderer, Shading,
};
use tricast::scene::{Backend, Scene, SceneError, SceneOptions, Selection};
use tricast::volume::{self, ColourTable, LabelSet, MaskRule, Volume, VolumeError, Voxels};

pyo3::create_exception!(
    _tricast,
    CancelledError,
    PyException,
    "The preprocessing was cancelled (the `cancel` event was set or the progress callback asked to stop)."
);

/// A point or vector as Python sees it.
type Xyz = (f64, f64, f64);

/// How often the waiting thread looks at Ctrl-C, the cancel event and the progress.
const POLL: Duration = Duration::from_millis(50);

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn read_error(e: VolumeError) -> PyErr {
    if e.message == "no such file" {
        PyFileNotFoundError::new_err(e.to_string())
    } else {
        PyOSError::new_err(e.to_string())
    }
}

fn scene_error(e: SceneError) -> PyErr {
    match e {
        SceneError::Input(m) => PyValueError::new_err(m),
        SceneError::Memory(m) => PyMemoryError::new_err(m),
        SceneError::Cancelled => CancelledError::new_err("the preprocessing was cancelled"),
        SceneError::Device(m) => PyRuntimeError::new_err(m),
    }
}

/// Blocks from this size on are fresh mappings, asked for huge pages and copied on all cores.
/// Smaller ones come from glibc's heap once a first big one was freed (its mmap threshold grows
/// up to 32 MiB), already faulted in: one memcpy is fastest there.
const HUGE_PAGES_FROM: usize = 32 << 20;

/// Ask Linux to back a large, not yet touched allocation with transparent huge pages (where
/// they are enabled in `madvise` mode, as on Debian): 512 times fewer page faults on first write.
fn advise_huge_pages<T>(v: &mut [T]) {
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
struct PyVolume {
    inner: Arc<Volume>,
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
/// `level` picks an OME-Zarr resolution level.
#[pyfunction]
#[pyo3(signature = (path, level=None))]
fn load(py: Python<'_>, path: PathBuf, level: Option<usize>) -> PyResult<PyVolume> {
    let opts = volume::ReadOptions { level };
    let vol = py
        .detach(|| {
            volume::load_options_with(&path, &opts, |_, _| Ok(()), &tricast::progress::NoProgress)
        })
        .map_err(read_error)?;
    Ok(PyVolume {
        inner: Arc::new(vol),
    })
}

/// What the worker thread reports and the waiting thread reads.
#[derive(Default)]
struct Shared {
    stage: Mutex<(String, u64)>,
    stage_number: AtomicU64,
    done: AtomicU64,
    cancel: AtomicBool,
}

impl Progress for Shared {
    fn stage(&self, name: &str, total: u64) {
        if let Ok(mut s) = self.stage.lock() {
            *s = (name.to_string(), total);
        }
        self.done.store(0, Ordering::Relaxed);
        self.stage_number.fetch_add(1, Ordering::Relaxed);
    }
    fn advance(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Run `work` on a worker thread; meanwhile call `progress(stage, done, total)` as it changes,
/// and stop the work when Ctrl-C arrives, `cancel.is_set()` turns true or `progress` raises.
fn run_cancellable<T: Send + 'static>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    cancel: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(&Shared) -> Result<T, SceneError> + Send + 'static,
) -> PyResult<T> {
    let shared = Arc::new(Shared::default());
    let (tx, rx) = mpsc::channel();
    let rx = Mutex::new(rx); // detach needs a Sync closure
    let worker = shared.clone();
    std::thread::Builder::new()
        .name("tricast-preprocess".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&worker)));
            let _ = tx.send(r);
        })
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start a thread: {e}")))?;
    let mut reported = (u64::MAX, u64::MAX);
    let mut pending: Option<PyErr> = None;
    loop {
        let got = py.detach(|| match rx.lock() {
            Ok(rx) => rx.recv_timeout(POLL),
            Err(_) => Err(RecvTimeoutError::Disconnected),
        });
        match got {
            Ok(Ok(result)) => {
                return match (pending, result) {
                    (Some(e), _) => Err(e),
                    (None, r) => r.map_err(scene_error),
                }
            }
            Ok(Err(panic)) => {
                return Err(PyRuntimeError::new_err(format!(
                    "internal error in tricast (please report): {}",
                    panic_message(&*panic)
                )))
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "internal error in tricast: the worker thread stopped",
                ))
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
        if pending.is_some() {
            continue; // cancelled: wait for the worker to notice
        }
        let stop = |e: PyErr, pending: &mut Option<PyErr>| {
            shared.cancel.store(true, Ordering::Relaxed);
            *pending = Some(e);
        };
        if let Err(e) = py.check_signals() {
            stop(e, &mut pending);
            continue;
        }
        if let Some(c) = cancel {
            match c.call_method0("is_set").and_then(|v| v.is_truthy()) {
                Ok(true) => {
                    stop(
                        CancelledError::new_err("the preprocessing was cancelled"),
                        &mut pending,
                    );
                    continue;
                }
                Ok(false) => {}
                Err(e) => {
                    stop(e, &mut pending);
                    continue;
                }
            }
        }
        if let Some(cb) = progress {
            let now = (
                shared.stage_number.load(Ordering::Relaxed),
                shared.done.load(Ordering::Relaxed),
            );
            if now != reported && now.0 > 0 {
                reported = now;
                let (name, total) = shared.stage.lock().map(|s| s.clone()).unwrap_or_default();
                if let Err(e) = cb.call1((name, now.1, total)) {
                    stop(e, &mut pending);
                }
            }
        }
    }
}

fn parse_kind(field: &str, h_weight: Option<f64>, h_offset: Option<f64>) -> PyResult<FieldKind> {
    let finite = |v: Option<f64>, d: f64, what: &str| -> PyResult<f64> {
        let v = v.unwrap_or(d);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(value_error(format!("{what} must be a finite number")))
        }
    };
    let gray_only = h_weight.is_some() || h_offset.is_some();
    let kind = match field {
        "gray" => FieldKind::Gray {
            h_weight: finite(h_weight, DEFAULT_H_WEIGHT, "h_weight")?,
            h_offset: finite(h_offset, DEFAULT_H_OFFSET, "h_offset")?,
        },
        "binary" => FieldKind::Binary,
        "smooth" => FieldKind::Smooth {
            margin: smooth::DEFAULT_MARGIN,
        },
        other => {
            return Err(value_error(format!(
                "field must be \"smooth\", \"gray\" or \"binary\", not {other:?}"
            )))
        }
    };
    if gray_only && !matches!(kind, FieldKind::Gray { .. }) {
        return Err(value_error(
            "h_weight and h_offset belong to the gray field",
        ));
    }
    Ok(kind)
}

fn parse_labels(labels: Option<&Bound<'_, PyAny>>) -> PyResult<Option<LabelSet>> {
    let Some(l) = labels else { return Ok(None) };
    if let Ok(s) = l.extract::<String>() {
        return s.parse().map(Some).map_err(value_error);
    }
    let list: Vec<i64> = l
        .extract()
        .map_err(|_| value_error("labels must be \"all\" or a sequence of integer labels"))?;
    if list.is_empty() {
        return Err(value_error("labels is empty"));
    }
    let text: Vec<String> = list.iter().map(i64::to_string).collect();
    text.join(",").parse().map(Some).map_err(value_error)
}

fn parse_colours(colours: Option<&Bound<'_, PyAny>>) -> PyResult<Option<ColourTable>> {
    let Some(c) = colours else { return Ok(None) };
    if let Ok(d) = c.cast::<PyDict>() {
        let mut table = ColourTable::default();
        for (k, v) in d.iter() {
            let label: i64 = k
                .extract()
                .map_err(|_| value_error("colors: keys must be integer labels"))?;
            let rgb: [f64; 3] = v
                .extract()
                .map_err(|_| value_error(format!("colors[{label}] must be (r, g, b) in [0, 1]")))?;
            if !rgb.iter().all(|x| (0.0..=1.0).contains(x)) {
                return Err(value_error(format!(
                    "colors[{label}] = {rgb:?} is not in [0, 1]"
                )));
            }
            table.entries.insert(label, (rgb, String::new()));
        }
        return Ok(Some(table));
    }
    let path: PathBuf = c
        .extract()
        .map_err(|_| value_error("colors must be a path to a colour table or a dict"))?;
    volume::read_colour_table(&path)
        .map(Some)
        .map_err(read_error)
}

/// A preprocessed volume in a renderer (`tricast.Scene` wraps it).
#[pyclass(frozen, name = "Scene", module = "tricast._tricast")]
struct PyScene {
    scene: Mutex<Scene>,
    backend: Backend,
}

impl PyScene {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Scene>> {
        self.scene
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the scene was poisoned by a panic"))
    }
}

fn choice<T: ValueEnum>(s: &str, what: &str) -> PyResult<T> {
    T::from_str(s, true).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| format!("{:?}", p.get_name())))
            .collect();
        value_error(format!(
            "{what} must be one of {}, not {s:?}",
            names.join(", ")
        ))
    })
}

fn vec3(v: Option<[f64; 3]>) -> Option<DVec3> {
    v.map(DVec3::from_array)
}

/// The frame's pixels as arrays: always `rgba`, and the G-buffer when `gbuffer` is set.
fn frame_arrays<'py>(
    py: Python<'py>,
    frame: &Frame,
    gbuffer: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (h, w) = (frame.height, frame.width);
    let d = PyDict::new(py);
    let rgba: Vec<u8> = frame.rgba.iter().flatten().copied().collect();
    d.set_item("rgba", PyArray1::from_vec(py, rgba).reshape([h, w, 4])?)?;
    if !gbuffer {
        return Ok(d);
    }
    let n = h * w;
    let mut hit = Vec::with_capacity(n);
    let mut position = Vec::with_capacity(n * 3);
    let mut normal = Vec::with_capacity(n * 3);
    for (p, nrm) in frame.hits.iter().zip(&frame.normals) {
        hit.push(p.is_some());
        match p {
            Some(p) => {
                position.extend(p.point.to_array());
                normal.extend(nrm.to_array());
            }
            None => {
                position.extend([0.0; 3]);
                normal.extend([0.0; 3]);
            }
        }
    }
    let labels = if frame.labels.is_empty() {
        vec![0i64; n]
    } else {
        frame.labels.clone()
    };
    d.set_item("hit", PyArray1::from_vec(py, hit).reshape([h, w])?)?;
    d.set_item(
        "position",
        PyArray1::from_vec(py, position).reshape([h, w, 3])?,
    )?;
    d.set_item("normal", PyArray1::from_vec(py, normal).reshape([h, w, 3])?)?;
    d.set_item("label", PyArray1::from_vec(py, labels).reshape([h, w])?)?;
    Ok(d)
}

#[pymethods]
impl PyScene {
    #[new]
    #[pyo3(signature = (volume, field, labels, threshold, colors, backend, device, h_weight, h_offset, progress, cancel))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        volume: &PyVolume,
        field: &str,
        labels: Option<&Bound<'_, PyAny>>,
        threshold: Option<f64>,
        colors: Option<&Bound<'_, PyAny>>,
        backend: &str,
        device: Option<String>,
        h_weight: Option<f64>,
        h_offset: Option<f64>,
        progress: Option<&Bound<'_, PyAny>>,
        cancel: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyScene> {
        let kind = parse_kind(field, h_weight, h_offset)?;
        let backend: Backend = choice(backend, "backend")?;
        let labels = parse_labels(labels)?;
        if labels.is_some() && threshold.is_some() {
            return Err(value_error("labels and threshold exclude each other"));
        }
        if let Some(t) = threshold {
            if !t.is_finite() {
                return Err(value_error("threshold must be a finite number"));
            }
        }
        let colours = parse_colours(colors)?;
        if colours.is_some() && labels.is_none() {
            return Err(value_error("colors needs labels"));
        }
        let selection = Selection {
            rule: threshold.map_or(MaskRule::NonZero, MaskRule::Threshold),
            labels,
            colours,
        };
        let mut opts = SceneOptions::new(kind, backend);
        opts.device = device;
        let vol = volume.inner.clone();
        let scene = run_cancellable(py, progress, cancel, move |p| {
            Scene::from_volume(&vol, &selection, &opts, p)
        })?;
        Ok(PyScene {
            scene: Mutex::new(scene),
            backend,
        })
    }

    /// One frame as a dict of arrays: rgba (H, W, 4) uint8 and, with `gbuffer`, hit (H, W) bool,
    /// position and normal (H, W, 3) float64 (world; zero where nothing was hit), label (H, W)
    /// int64.
    #[pyo3(signature = (width, height, eye, target, up, fov, mode, normals, filter, light, color, background, gbuffer))]
    #[allow(clippy::too_many_arguments)]
    fn frame<'py>(
        &self,
        py: Python<'py>,
        width: usize,
        height: usize,
        eye: Option<[f64; 3]>,
        target: Option<[f64; 3]>,
        up: Option<[f64; 3]>,
        fov: f64,
        mode: &str,
        normals: &str,
        filter: &str,
        light: Option<[f64; 3]>,
        color: Option<[f64; 3]>,
        background: Option<[f64; 3]>,
        gbuffer: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !(1..=16384).contains(&width) || !(1..=16384).contains(&height) {
            return Err(value_error(format!(
                "image size {width}x{height} must be between 1x1 and 16384x16384"
            )));
        }
        let mode: Mode = choice(mode, "mode")?;
        let normals: NormalMethod = choice(normals, "normals")?;
        let filter: Filter = choice(filter, "filter")?;
        let mut shading = Shading::default();
        if let Some(l) = light {
            let l = DVec3::from_array(l);
            if !(l.is_finite() && l.length() > 0.0) {
                return Err(value_error("light must be a finite nonzero direction"));
            }
            shading.light_dir = Some(l);
        }
        for (what, given, slot) in [
            ("color", color, &mut shading.colour),
            ("background", background, &mut shading.background),
        ] {
            if let Some(c) = given {
                if !c.iter().all(|x| (0.0..=1.0).contains(x)) {
                    return Err(value_error(format!("{what} {c:?} is not in [0, 1]")));
                }
                *slot = c;
            }
        }
        let request = CameraRequest {
            eye: vec3(eye),
            target: vec3(target),
            up: vec3(up),
            fov_y_deg: fov,
            view: None,
        };
        let frame = py.detach(|| -> Result<Frame, PyErr> {
            let mut scene = self.lock()?;
            let camera = scene
                .camera(&request, width as f64 / height as f64)
                .map_err(value_error)?;
            let mut settings = RenderSettings::new(width, height, camera);
            settings.mode = mode;
            settings.normals = normals;
            settings.filter = filter;
            settings.shading = shading;
            scene
                .render(&settings)
                .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))
        })?;
        frame_arrays(py, &frame, gbuffer)
    }

    /// New colours (RGB in [0, 1]) for some of the selected labels; the field stays where it
    /// is (on the device for the GPU).
    fn set_colors(&self, py: Python<'_>, colors: Vec<(i64, [f64; 3])>) -> PyResult<()> {
        py.detach(|| -> PyResult<()> {
            self.lock()?
                .set_colours_of(&colors)
                .map_err(|e| value_error(format!("{e:#}")))
        })
    }

    /// The selected labels (ascending) with their colours.
    #[getter]
    fn colors(&self) -> PyResult<Vec<(i64, [f64; 3])>> {
        Ok(self.lock()?.label_colours())
    }

    /// "gpu" or "cpu".
    #[getter]
    fn backend(&self) -> &'static str {
        self.backend.name()
    }

    /// What draws the frames: "cpu reference" or the GPU's name.
    #[getter]
    fn renderer(&self) -> PyResult<String> {
        Ok(self.lock()?.name())
    }

    /// World bounds (min, max) of the centres of the voxels inside the mask.
    #[getter]
    fn bounds(&self) -> PyResult<(Xyz, Xyz)> {
        let (lo, hi) = self.lock()?.bounds_world();
        Ok((lo.into(), hi.into()))
    }

    /// "smooth", "gray" or "binary".
    #[getter]
    fn field(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.kind().name())
    }
}

/// A triangle mesh of the field's zero set (`tricast mesh`): vertices and normals (N, 3)
/// float64 in world x, y, z; faces (M, 3) int64, counter-clockwise seen from outside.
#[pyfunction]
#[pyo3(signature = (volume, field, labels, threshold, refine, progress, cancel))]
#[allow(clippy::too_many_arguments)]
fn mesh<'py>(
    py: Python<'py>,
    volume: &PyVolume,
    field: &str,
    labels: Option<&Bound<'_, PyAny>>,
    threshold: Option<f64>,
    refine: u32,
    progress: Option<&Bound<'_, PyAny>>,
    cancel: Option<&Bound<'_, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = parse_kind(field, None, None)?;
    if refine > 3 {
        return Err(value_error("refine must be 0 to 3"));
    }
    let selection = Selection {
        rule: threshold.map_or(MaskRule::NonZero, MaskRule::Threshold),
        labels: parse_labels(labels)?,
        colours: None,
    };
    let vol = volume.inner.clone();
    let m = run_cancellable(py, progress, cancel, move |p| {
        let selected = selection.apply(&vol)?;
        let f = tricast::field::Field::from_mask_with(&selected.mask, kind, p)?;
        if f.inside_bounds_world().is_none() {
            return Err(SceneError::Input(
                "the mask has no surface left after preprocessing".into(),
            ));
        }
        let mut m = tricast::mesh::Mesh::from_field(&f);
        for _ in 0..refine {
            m = m.refined(&f);
        }
        Ok(m)
    })?;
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
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
