"""Chunked preprocessing and batch rendering on a Dask cluster (``dask.distributed``).

:func:`preprocess` cuts a Zarr mask's padded grid into chunks (as ``tricast preprocess --chunk``
does), computes each chunk's field on the cluster's workers — a worker reads only its chunk and a
halo around it from the Zarr, so every worker must be able to read the Zarr (a shared file system)
— and writes the store on the client, chunk by chunk in order, as the results come back: the store
is the one ``tricast preprocess --chunk`` writes, bit for bit. The gray and binary fields are
chunked; the smooth field is solved over the whole surface and is not.

With ``client=None`` a ``LocalCluster`` of worker processes is started for the call. Any other Dask
cluster works unchanged: pass its ``Client`` — dask-jobqueue's ``SLURMCluster``, dask-kubernetes'
``KubeCluster``, a ``dask scheduler`` started by hand. A worker that dies mid-run has its chunks
recomputed by Dask elsewhere; the store is the same.

:func:`render_many` renders many masks (paths or arrays), one task per mask. :func:`render` draws
one frame of a store on several workers, a band of rows each: each worker holds only the bricks
that its band sees on its device (through a brick pool, ``gpu_memory=``, when they are more than
it has), and the frame is the one a single process draws, bit for bit.
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Iterable, Sequence
from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _tricast

__all__ = ["preprocess", "render_many"]

_Blocks = tuple[
    npt.NDArray[np.int64], npt.NDArray[np.float32], npt.NDArray[np.bool_], npt.NDArray[np.float32]
]


def _chunk(
    path: str, field: str, chunk: int, level: int | None, threshold: float | None, c: int
) -> tuple[_Blocks, int]:
    """One chunk's blocks and the worker's peak resident memory while it made them, in bytes
    (runs on a worker)."""
    _reset_peak_memory()
    blocks = _tricast.chunk_field(path, field, chunk, level, threshold, c)
    return blocks, _peak_memory()


def _reset_peak_memory() -> None:
    """Start the process's resident-memory high-water mark afresh (Linux; elsewhere the peak
    since the process started is what :func:`_peak_memory` reports)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _peak_memory() -> int:
    """The process's resident-memory high-water mark in bytes."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource
    import sys

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) if sys.platform == "darwin" else int(peak) * 1024


def _local_client(workers: int) -> Any:
    from distributed import Client, LocalCluster

    cluster = LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
    )
    return Client(cluster)  # type: ignore[no-untyped-call]


def preprocess(
    zarr_path: str | PathLike[str],
    out: str | PathLike[str],
    client: Any = None,
    chunks: int = 256,
    field: str = "gray",
    level: int | None = None,
    threshold: float | None = None,
    overwrite: bool = False,
    workers: int = 2,
    window: int | None = None,
) -> dict[str, Any]:
    """Preprocess the Zarr (or OME-Zarr ``level``) at ``zarr_path`` into the store ``out`` on a
    Dask cluster; returns the plan (``count`` chunks of ``chunk`` voxels, ``halo``) and
    ``worker_peak_mib``, the largest resident memory of a worker process while it made one
    chunk (its high-water mark reset before each chunk on Linux). Zarr
    chunks that are not stored read as the fill value, with one ``UserWarning`` saying how many.

    ``chunks`` bounds a chunk's edge in voxels (each task holds about 16 bytes per voxel of its
    chunk and halo). Inside is ``value > 0``, or ``value > threshold``. ``client``: a
    ``distributed.Client``; ``None`` starts a ``LocalCluster`` of ``workers`` processes for the
    call. At most ``window`` chunks (default four per worker) are in flight or waiting to be
    written, which bounds the memory the results hold. The store is written as
    :func:`tricast.preprocess` writes one (``FileExistsError`` unless ``overwrite``).
    """
    path = str(zarr_path)
    plan: dict[str, Any] = _tricast.chunk_plan(path, field, int(chunks), level, threshold)
    for warning in plan.pop("warnings"):
        warnings.warn(warning, UserWarning, stacklevel=2)
    own = client is None
    if own:
        client = _local_client(workers)
    try:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        ahead = window if window is not None else 4 * n_workers
        store = _tricast.ChunkedStore(out, path, field, int(chunks), level, threshold, overwrite)
        count = int(plan["count"])
        pending: deque[Any] = deque()
        submitted = 0
        worker_peak = 0
        for _ in range(count):
            while submitted < count and len(pending) < max(1, ahead):
                pending.append(
                    client.submit(
                        _chunk, path, field, int(chunks), level, threshold, submitted, pure=False
                    )
                )
                submitted += 1
            blocks, peak = pending.popleft().result()
            store.add(*blocks)
            worker_peak = max(worker_peak, peak)
        store.finish()
    finally:
        if own:
            cluster = client.cluster
            client.close()
            cluster.close()
    plan["worker_peak_mib"] = worker_peak / 2**20
    return plan


def _render_one(item: Any, kwargs: dict[str, Any]) -> npt.NDArray[np.uint8]:
    """One image (runs on a worker)."""
    from . import load, render

    source = load(item) if isinstance(item, (str, PathLike)) else item
    return render(source, **kwargs)


def render_many(
    items: Iterable[str | PathLike[str] | npt.ArrayLike],
    client: Any = None,
    workers: int = 2,
    **render_kw: Any,
) -> list[npt.NDArray[np.uint8]]:
    """``tricast.render(item, **render_kw)`` for every item (a file path or an array), one task
    each on the cluster (``client``, or a ``LocalCluster`` of ``workers`` processes); the images
    in the order of ``items``."""
    listed: Sequence[Any] = list(items)
    own = client is None
    if own:
        client = _local_client(workers)
    try:
        futures = [client.submit(_render_one, it, render_kw, pure=False) for it in listed]
        return [f.result() for f in futures]
    finally:
        if own:
            cluster = client.cluster
            client.close()
            cluster.close()


# Per worker process: the scenes its bands were drawn from, by what opened them.
_SCENES: dict[tuple[str, str, str | None, int | None, str | None], Any] = {}


def _render_band(
    path: str,
    opened: dict[str, Any],
    rows: tuple[int, int],
    view: dict[str, Any],
) -> npt.NDArray[np.uint8]:
    """Rows ``rows`` of the frame, drawn with a halo of ``ROWS_HALO`` rows (runs on a worker)."""
    from . import ROWS_HALO, Scene

    key = (path, opened["backend"], opened["device"], opened["gpu_memory"], opened["field"])
    scene = _SCENES.get(key)
    if scene is None:
        scene = Scene.open(path, **opened)
        _SCENES[key] = scene
    height = int(view["size"][1])
    start, end = rows
    drawn = (max(0, start - ROWS_HALO), min(height, end + ROWS_HALO))
    image: npt.NDArray[np.uint8] = scene.render(rows=drawn, **view)
    return image[start:end]


def render(
    path: str | PathLike[str],
    client: Any = None,
    workers: int = 2,
    bands: int | None = None,
    backend: str = "gpu",
    device: int | str | None = None,
    gpu_memory: int | None = None,
    field: str | None = None,
    **view: Any,
) -> npt.NDArray[np.uint8]:
    """One frame of the store at ``path`` (:func:`preprocess`, ``tricast preprocess``) drawn on
    the cluster (``client``, or a ``LocalCluster`` of ``workers`` processes) in ``bands`` bands of
    rows (default: two per worker), one task each; ``view`` holds :meth:`Scene.render`'s
    arguments (``size``, ``eye``, ``mode``, ...). Each worker opens the store once and keeps it for
    later frames; on the GPU its device holds only the bricks its bands see (``gpu_memory``: the
    MiB they may take there before they stream through a pool). Each band is drawn with
    ``ROWS_HALO`` rows more on each side, so the frame equals :meth:`Scene.render` of one process,
    bit for bit; bands are sort-first (by screen), so no depth composite is needed and every
    mode, translucent label and clipping plane draws as on one device. Every worker must be able
    to read the store (a shared file system)."""
    size = view.get("size", (640, 480))
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise ValueError(f"image size {width}x{height} must be at least 1x1")
    view["size"] = (width, height)
    own = client is None
    if own:
        client = _local_client(workers)
    try:
        if bands is None:
            bands = 2 * max(1, len(client.scheduler_info().get("workers", {})) or workers)
        bands = max(1, min(int(bands), height))
        edges = [round(k * height / bands) for k in range(bands + 1)]
        opened = {"backend": backend, "device": device, "gpu_memory": gpu_memory, "field": field}
        futures = [
            client.submit(
                _render_band, str(path), opened, (edges[k], edges[k + 1]), view, pure=False
            )
            for k in range(bands)
        ]
        return np.concatenate([f.result() for f in futures], axis=0)
    finally:
        if own:
            cluster = client.cluster
            client.close()
            cluster.close()
