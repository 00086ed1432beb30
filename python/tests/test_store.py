"""Stores: preprocess once, open without preprocessing; the same pixels as a fresh scene."""

from __future__ import annotations

import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import ball

import tricast
import tricast.dask

SIZE = (64, 48)


def two_labels() -> np.ndarray:
    """A ball labelled 3 with a box labelled 7 beside it, int16, [z, y, x]."""
    a = ball(40, 10.0).astype(np.int16) * 3
    a[12:28, 10:30, 30:38] = 7
    return a


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_a_stored_scene_draws_what_a_fresh_one_draws(
    tmp_path: Path, backend: str, request: pytest.FixtureRequest
) -> None:
    if backend == "gpu":
        request.getfixturevalue("gpu")
    a = two_labels()
    colors = {3: (1.0, 0.2, 0.1), 7: (0.1, 0.3, 0.9)}
    path = tmp_path / "labels.tricast"
    tricast.preprocess(a, path, field="gray", labels="all", colors=colors)
    assert (path / "zarr.json").is_file()
    stored = tricast.Scene.open(path, backend=backend)
    fresh = tricast.Scene(a, field="gray", labels="all", colors=colors, backend=backend)
    assert stored.field == "gray" and stored.colors == fresh.colors
    assert stored.bounds == fresh.bounds
    assert np.array_equal(stored.render(size=SIZE), fresh.render(size=SIZE))
    got, want = stored.gbuffer(size=SIZE), fresh.gbuffer(size=SIZE)
    for key in ("hit", "position", "normal", "label"):
        assert np.array_equal(got[key], want[key]), key
    assert "store" in repr(stored)


def test_another_field_comes_from_the_stored_mask(tmp_path: Path) -> None:
    a = two_labels()
    path = tmp_path / "labels.tricast"
    tricast.preprocess(a, path, field="binary", labels="all")
    # The stored field is not read for another kind: without its values it still opens.
    shutil.rmtree(path / "field" / "entries" / "c")
    with pytest.raises(OSError, match="missing"):
        tricast.Scene.open(path, backend="cpu")
    gray = tricast.Scene.open(path, field="gray", backend="cpu")
    assert gray.field == "gray"
    fresh = tricast.Scene(a, field="gray", labels="all", backend="cpu")
    assert gray.colors == fresh.colors
    assert np.array_equal(gray.render(size=SIZE), fresh.render(size=SIZE))
    # Shares of the bricks of the field made again draw the whole frame between them.
    view = {"size": SIZE, "mode": "full"}
    frames = []
    for k in range(2):
        share = tricast.Scene.open(path, field="gray", backend="cpu", share=(k, 2))
        g = share.gbuffer(**view)
        frames.append((share.render(**view), g["depth"]))
    assert np.array_equal(tricast.dask.nearest_of(frames), fresh.render(**view))


def test_a_stored_scene_can_be_edited(tmp_path: Path) -> None:
    a = ball()
    path = tmp_path / "ball.tricast"
    tricast.preprocess(a, path, field="gray")
    scene = tricast.Scene.open(path, backend="cpu", editable=True)
    box = np.ones((6, 6, 6), dtype=bool)
    scene.update_region((17, 17, 30), box)
    edited = a.copy()
    edited[17:23, 17:23, 30:36] = True
    fresh = tricast.Scene(edited, field="gray", backend="cpu")
    assert np.array_equal(scene.render(size=SIZE), fresh.render(size=SIZE))
    # Without editable=True the stored scene keeps no mask to edit.
    with pytest.raises(ValueError):
        tricast.Scene.open(path, backend="cpu").update_region((0, 0, 0), box)


def test_stores_are_not_overwritten_unasked_and_broken_ones_raise(tmp_path: Path) -> None:
    a = ball()
    path = tmp_path / "ball.tricast"
    tricast.preprocess(a, path, field="binary")
    with pytest.raises(FileExistsError, match="already exists"):
        tricast.preprocess(a, path, field="gray")
    tricast.preprocess(a, path, field="gray", overwrite=True)
    assert tricast.Scene.open(path, backend="cpu").field == "gray"
    keep = tmp_path / "keep.txt"
    keep.write_text("mine")
    with pytest.raises(FileExistsError, match="not a tricast store"):
        tricast.preprocess(a, keep, overwrite=True)
    assert keep.read_text() == "mine"
    with pytest.raises(FileNotFoundError):
        tricast.Scene.open(tmp_path / "absent.tricast", backend="cpu")
    (path / "field" / "constant" / "c" / "0" / "0" / "0").unlink()
    with pytest.raises(OSError, match="is missing"):
        tricast.Scene.open(path, backend="cpu")


def test_a_cancelled_preprocess_leaves_no_store(tmp_path: Path) -> None:
    cancel = threading.Event()
    cancel.set()
    path = tmp_path / "ball.tricast"
    with pytest.raises(tricast.CancelledError):
        tricast.preprocess(ball(64, 25.0), path, field="smooth", cancel=cancel)
    assert list(tmp_path.iterdir()) == []
