//! Python exceptions for the library's errors (the mapping is in the crate doc).

use pyo3::exceptions::{
    PyException, PyFileExistsError, PyFileNotFoundError, PyMemoryError, PyOSError, PyRuntimeError,
    PyValueError,
};
use pyo3::prelude::*;
use tricast::field::store::StoreError;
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
        SceneError::Store(e) => store_error(e),
    }
}

pub(crate) fn store_error(e: StoreError) -> PyErr {
    match e {
        StoreError::Exists(m) => PyFileExistsError::new_err(m),
        StoreError::Missing(m) => PyFileNotFoundError::new_err(m),
        StoreError::Io(m) => PyOSError::new_err(m),
        StoreError::Memory(m) => PyMemoryError::new_err(m),
        StoreError::Cancelled => CancelledError::new_err("the preprocessing was cancelled"),
    }
}
