//! `tricast._tricast.Scene`: a preprocessed volume in a renderer, and frames as arrays.

use crate::args::*;
use crate::errors::*;
use crate::py_volume::*;
use crate::worker::*;
use crate::{mesh_dict, mesh_options};
use glam::DVec3;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use tricast::field::share::{brick_dims, brick_dims_of, BrickShare};
use tricast::field::store;
use tricast::render::{
    CameraRequest, Filter, Frame, Mode, NormalMethod, RenderSettings, Renderer, Shading,
};
use tricast::scene::{Backend, Scene, SceneOptions};

/// A point or vector as Python sees it.
pub(crate) type Xyz = (f64, f64, f64);

/// A preprocessed volume in a renderer (`tricast.Scene` wraps it).
#[pyclass(frozen, name = "Scene", module = "tricast._tricast")]
pub(crate) struct PyScene {
    scene: Mutex<Scene>,
    backend: Backend,
}

impl PyScene {
    /// A live edit with `values` (copied out of the array), run with the GIL released.
    fn edit<T: numpy::Element + Copy + Send>(
        &self,
        py: Python<'_>,
        values: &Bound<'_, PyArray1<T>>,
        what: &str,
        apply: impl FnOnce(
                &mut Scene,
                &[T],
            ) -> Result<tricast::scene::UpdateReport, tricast::scene::SceneError>
            + Send,
    ) -> PyResult<(f64, f64)> {
        let values: Vec<T> = values
            .readonly()
            .as_slice()
            .map_err(|_| value_error(format!("{what} must be contiguous")))?
            .to_vec();
        let mut guard = self.lock()?;
        let scene: &mut Scene = &mut guard;
        py.detach(move || apply(scene, &values))
            .map(|r| (r.field_seconds, r.renderer_seconds))
            .map_err(scene_error)
    }

    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Scene>> {
        self.scene
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the scene was poisoned by a panic"))
    }
}

/// The frame's pixels as arrays: always `rgba`, and the G-buffer when `gbuffer` is set.
pub(crate) fn frame_arrays<'py>(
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
    let depth: Vec<f64> = frame
        .hits
        .iter()
        .map(|p| p.map_or(f64::INFINITY, |p| p.t))
        .collect();
    d.set_item("depth", PyArray1::from_vec(py, depth).reshape([h, w])?)?;
    Ok(d)
}

#[pymethods]
impl PyScene {
    #[new]
    #[pyo3(signature = (volume, field, labels, threshold, colors, backend, device, h_weight, h_offset, progress, cancel, editable=false, opacity=None, gpu_memory=None))]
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
        editable: bool,
        opacity: Option<&Bound<'_, PyAny>>,
        gpu_memory: Option<u64>,
    ) -> PyResult<PyScene> {
        let kind = parse_kind(field, h_weight, h_offset)?;
        let backend: Backend = choice(backend, "backend")?;
        let selection = selection(labels, threshold, colors, opacity)?;
        let mut opts = SceneOptions::new(kind, backend);
        opts.device = device;
        opts.gpu_memory_mib = gpu_memory;
        opts.editable = editable;
        let vol = volume.inner.clone();
        let scene = run_cancellable(py, progress, cancel, move |p| {
            Scene::from_volume(&vol, &selection, &opts, p)
        })?;
        Ok(PyScene {
            scene: Mutex::new(scene),
            backend,
        })
    }

    /// A scene from a store (`tricast.preprocess`): its own field when `field` is None or
    /// names it, else its mask preprocessed into `field`.
    #[staticmethod]
    #[pyo3(signature = (path, field, backend, device, editable, progress, cancel, gpu_memory=None, share=None))]
    #[allow(clippy::too_many_arguments)]
    fn open(
        py: Python<'_>,
        path: PathBuf,
        field: Option<&str>,
        backend: &str,
        device: Option<String>,
        editable: bool,
        progress: Option<&Bound<'_, PyAny>>,
        cancel: Option<&Bound<'_, PyAny>>,
        gpu_memory: Option<u64>,
        share: Option<(usize, usize)>,
    ) -> PyResult<PyScene> {
        let backend: Backend = choice(backend, "backend")?;
        if let Some((index, count)) = share {
            if count == 0 || index >= count {
                return Err(value_error(format!(
                    "share {index} of {count}: the index must be below a count of at least 1"
                )));
            }
        }
        let stored_kind = store::info(&path).map_err(store_error)?.kind;
        let kind = match field {
            None => stored_kind,
            Some(f) => parse_kind(f, None, None)?,
        };
        let mut opts = SceneOptions::new(kind, backend);
        opts.device = device;
        opts.gpu_memory_mib = gpu_memory;
        opts.editable = editable;
        let scene = run_cancellable(py, progress, cancel, move |p| {
            let mut opts = opts;
            let slab = |dims, (index, count)| {
                BrickShare::slab(dims, index, count).map_err(tricast::scene::SceneError::Input)
            };
            if kind != stored_kind {
                // The mask made into another kind: the stored field is not read.
                let stored = store::open_mask(&path, p)?;
                let padded = stored.mask.dims.map(|d| d + 2 * tricast::field::PAD);
                opts.share = share.map(|s| slab(brick_dims_of(padded), s)).transpose()?;
                return Scene::from_mask(stored.mask, stored.labels, &opts, p);
            }
            let stored = match share {
                // The share's blocks only: what its renderer reads of the stored field.
                Some((index, count)) if !editable => {
                    let (stored, share) = store::open_share(&path, index, count, p)?;
                    opts.share = Some(share);
                    stored
                }
                Some(s) => {
                    let stored = store::open(&path, editable, p)?;
                    opts.share = Some(slab(brick_dims(&stored.field), s)?);
                    stored
                }
                None => store::open(&path, editable, p)?,
            };
            Scene::from_stored(stored, &opts, p)
        })?;
        Ok(PyScene {
            scene: Mutex::new(scene),
            backend,
        })
    }

    /// One frame as a dict of arrays: rgba (H, W, 4) uint8 and, with `gbuffer`, hit (H, W) bool,
    /// position and normal (H, W, 3) float64 (world; zero where nothing was hit), label (H, W)
    /// int64, depth (H, W) float64 (the hit's distance from the eye; infinite for a miss).
    #[pyo3(signature = (width, height, eye, target, up, fov, mode, normals, filter, light, color, background, gbuffer, clip=Vec::new(), rows=None))]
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
        clip: Vec<[f64; 4]>,
        rows: Option<(usize, usize)>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let clip = clip_planes(&clip)?;
        if !(1..=16384).contains(&width) || !(1..=16384).contains(&height) {
            return Err(value_error(format!(
                "image size {width}x{height} must be between 1x1 and 16384x16384"
            )));
        }
        if let Some((start, end)) = rows {
            if start >= end || end > height {
                return Err(value_error(format!(
                    "rows {start}..{end}: need start < end <= the height {height}"
                )));
            }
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
            settings.clip = clip;
            settings.rows = rows;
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

    /// Replace the mask inside the box at voxel `origin` (x, y, z) of `size` voxels by
    /// `inside` (x fastest) and bring the field and the renderer up to date, with the GIL
    /// released. Returns the seconds spent on the field and on the renderer.
    fn update_region(
        &self,
        py: Python<'_>,
        origin: [usize; 3],
        size: [usize; 3],
        inside: &Bound<'_, PyArray1<bool>>,
    ) -> PyResult<(f64, f64)> {
        self.edit(py, inside, "the mask", move |scene, v| {
            scene.update_region(origin, size, v, &tricast::progress::NoProgress)
        })
    }

    /// Replace the label values inside the box at voxel `origin` (x, y, z) of `size` voxels by
    /// `values` (x fastest; 0 is outside) in a scene with labels, as `update_region` does the
    /// mask, with the GIL released.
    fn update_labels(
        &self,
        py: Python<'_>,
        origin: [usize; 3],
        size: [usize; 3],
        values: &Bound<'_, PyArray1<i64>>,
    ) -> PyResult<(f64, f64)> {
        self.edit(py, values, "the labels", move |scene, v| {
            scene.update_labels(origin, size, v, &tricast::progress::NoProgress)
        })
    }

    /// A closed mesh of the surface the scene draws (`tricast mesh` of its field; with
    /// translucent labels, of every visible label), as `mesh` returns it, made on a worker
    /// thread with the GIL released.
    #[pyo3(signature = (refine, clip, decimate, max_error, progress, cancel))]
    #[allow(clippy::too_many_arguments)]
    fn mesh<'py>(
        &self,
        py: Python<'py>,
        refine: u32,
        clip: Vec<[f64; 4]>,
        decimate: Option<usize>,
        max_error: f64,
        progress: Option<&Bound<'_, PyAny>>,
        cancel: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let opts = mesh_options(refine, &clip, decimate, max_error)?;
        let source = self.lock()?.mesh_source().map_err(scene_error)?;
        let mesh = run_cancellable(py, progress, cancel, move |p| {
            let mut meshes = source.meshes(&opts, p)?;
            Ok(meshes.swap_remove(0).mesh)
        })?;
        mesh_dict(py, &mesh)
    }

    /// Whether the scene colours its hits by label.
    #[getter]
    fn labelled(&self) -> PyResult<bool> {
        Ok(self.lock()?.labelled())
    }

    /// The selected labels (ascending) with their colours.
    #[getter]
    fn colors(&self) -> PyResult<Vec<(i64, [f64; 3])>> {
        Ok(self.lock()?.label_colours())
    }

    /// The labels drawn translucent, with their opacities.
    #[getter]
    fn translucent(&self) -> PyResult<Vec<(i64, f64)>> {
        Ok(self.lock()?.translucent_labels())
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

    /// MiB of the device's brick pool when the bricks go through one, else None.
    #[getter]
    fn pool_mib(&self) -> PyResult<Option<f64>> {
        let scene = self.lock()?;
        Ok(scene
            .device
            .as_ref()
            .and_then(|d| d.pool)
            .map(|p| p.bytes as f64 / 1048576.0))
    }

    /// MiB of the field's bricks the device holds (its share's with `share`), None on the CPU.
    #[getter]
    fn field_mib(&self) -> PyResult<Option<f64>> {
        let scene = self.lock()?;
        Ok(scene
            .device
            .as_ref()
            .map(|d| d.field_bytes as f64 / 1048576.0))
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
