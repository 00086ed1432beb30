//! Python exceptions for the library's errors (the mapping is in the crate doc).

use pyo3::exceptions::{
    PyException, PyFileNotFoundError, PyMemoryError, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use tricast::scene::SceneError;
use tricast::volume::VolumeError;

pyo3::create_exception!(
    _tricast,
    CancelledError,
    PyException,
    "The preprocessing was cancelled (the `cancel` event was set or the progress callback asked to stop)."
);

pub(crate) fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

pub(crate) fn read_error(e: VolumeError) -> PyErr {
    if e.message == "no such file" {
        PyFileNotFoundError::new_err(e.to_string())
    } else {
        PyOSError::new_err(e.to_string())
    }
}

pub(crate) fn scene_error(e: SceneError) -> PyErr {
    match e {
        SceneError::Input(m) => PyValueError::new_err(m),
        SceneError::Memory(m) => PyMemoryError::new_err(m),
        SceneError::Cancelled => CancelledError::new_err("the preprocessing was cancelled"),
        SceneError::Device(m) => PyRuntimeError::new_err(m),
    }
}
