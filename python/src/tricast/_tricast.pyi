"""Types of the extension module under ``tricast`` (python/rust/lib.rs); use ``tricast`` itself."""

from collections.abc import Callable, Sequence
from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str
COMPARE_THRESHOLDS: dict[str, float]
ROWS_HALO: int

class CancelledError(Exception): ...

class Volume:
    @staticmethod
    def from_values(
        values: npt.NDArray[Any],
        dims: tuple[int, int, int],
        affine: Sequence[Sequence[float]],
        source: str,
    ) -> Volume: ...
    @property
    def dims(self) -> tuple[int, int, int]: ...
    @property
    def affine(self) -> list[list[float]]: ...
    @property
    def spacing(self) -> tuple[float, float, float]: ...
    @property
    def dtype(self) -> str: ...
    @property
    def source(self) -> str: ...
    def values(self) -> npt.NDArray[Any]: ...
    def label_counts(self) -> list[tuple[int, int]]: ...

def load(path: str | PathLike[str], level: int | None = None) -> Volume: ...

class Scene:
    def __init__(
        self,
        volume: Volume,
        field: str,
        labels: str | list[int] | None,
        threshold: float | None,
        colors: str | dict[int, tuple[float, ...]] | None,
        backend: str,
        device: str | None,
        h_weight: float | None,
        h_offset: float | None,
        progress: Callable[[str, int, int], object] | None,
        cancel: Any,
        editable: bool = False,
        opacity: float | dict[int, float] | None = None,
        gpu_memory: int | None = None,
    ) -> None: ...
    @staticmethod
    def open(
        path: str | PathLike[str],
        field: str | None,
        backend: str,
        device: str | None,
        editable: bool,
        progress: Callable[[str, int, int], object] | None,
        cancel: Any,
        gpu_memory: int | None = None,
        share: tuple[int, int] | None = None,
    ) -> Scene: ...
    def mesh(
        self,
        refine: int,
        clip: list[list[float]],
        decimate: int | None,
        max_error: float,
        progress: Callable[[str, int, int], object] | None,
        cancel: Any,
    ) -> dict[str, npt.NDArray[Any]]: ...
    def update_region(
        self, origin: list[int], size: list[int], inside: npt.NDArray[np.bool_]
    ) -> tuple[float, float]: ...
    def update_labels(
        self, origin: list[int], size: list[int], values: npt.NDArray[np.int64]
    ) -> tuple[float, float]: ...
    @property
    def labelled(self) -> bool: ...
    def frame(
        self,
        width: int,
        height: int,
        eye: list[float] | None,
        target: list[float] | None,
        up: list[float] | None,
        fov: float,
        mode: str,
        normals: str,
        filter: str,
        light: list[float] | None,
        color: list[float] | None,
        background: list[float] | None,
        gbuffer: bool,
        clip: list[list[float]] = ...,
        rows: tuple[int, int] | None = None,
    ) -> dict[str, npt.NDArray[Any]]: ...
    def set_colors(self, colors: list[tuple[int, tuple[float, float, float]]]) -> None: ...
    @property
    def colors(self) -> list[tuple[int, list[float]]]: ...
    @property
    def translucent(self) -> list[tuple[int, float]]: ...
    @property
    def backend(self) -> str: ...
    @property
    def renderer(self) -> str: ...
    @property
    def pool_mib(self) -> float | None: ...
    @property
    def field_mib(self) -> float | None: ...
    @property
    def field(self) -> str: ...
    @property
    def bounds(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]: ...

def mesh(
    volume: Volume,
    field: str,
    labels: str | list[int] | None,
    threshold: float | None,
    refine: int,
    clip: list[list[float]],
    decimate: int | None,
    max_error: float,
    progress: Callable[[str, int, int], object] | None,
    cancel: Any,
) -> dict[str, npt.NDArray[Any]]: ...
def label_meshes(
    volume: Volume,
    field: str,
    labels: str | list[int] | None,
    refine: int,
    progress: Callable[[str, int, int], object] | None,
    cancel: Any,
) -> dict[int, dict[str, npt.NDArray[Any]]]: ...
def write_mesh(
    path: str | PathLike[str],
    vertices: npt.NDArray[np.float64],
    normals: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    overwrite: bool,
) -> None: ...
def preprocess(
    volume: Volume,
    path: str | PathLike[str],
    field: str,
    labels: str | list[int] | None,
    threshold: float | None,
    colors: str | dict[int, tuple[float, ...]] | None,
    h_weight: float | None,
    h_offset: float | None,
    overwrite: bool,
    progress: Callable[[str, int, int], object] | None,
    cancel: Any,
) -> None: ...
def chunk_plan(
    path: str, field: str, chunk: int, level: int | None, threshold: float | None
) -> dict[str, Any]: ...
def chunk_field(
    path: str, field: str, chunk: int, level: int | None, threshold: float | None, c: int
) -> tuple[
    npt.NDArray[np.int64], npt.NDArray[np.float32], npt.NDArray[np.bool_], npt.NDArray[np.float32]
]: ...

class ChunkedStore:
    def __init__(
        self,
        out: str | PathLike[str],
        path: str,
        field: str,
        chunk: int,
        level: int | None,
        threshold: float | None,
        overwrite: bool,
    ) -> None: ...
    def add(
        self,
        index: npt.NDArray[np.int64],
        constant: npt.NDArray[np.float32],
        stored: npt.NDArray[np.bool_],
        values: npt.NDArray[np.float32],
    ) -> None: ...
    def finish(self) -> None: ...

def _panic_for_tests(on_worker: bool) -> None: ...
