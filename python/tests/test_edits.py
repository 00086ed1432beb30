"""Live edits: an edited scene draws what a scene of the edited array draws; bad edits raise."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ball

import tricast

SIZE = (64, 48)


def bump(a: np.ndarray) -> tuple[tuple[int, int, int], np.ndarray, np.ndarray]:
    """A box on the ball's +x side made inside: (start, box, the edited array), [z, y, x]."""
    start = (16, 14, 26)
    box = np.ones((8, 10, 9), dtype=bool)
    box[5:, 6:, 6:] = False
    edited = a.copy()
    edited[16:24, 14:24, 26:35] = box
    return start, box, edited


@pytest.mark.parametrize("field", ["gray", "binary", "smooth"])
def test_an_edited_scene_draws_the_edited_array(field: str) -> None:
    a = ball()
    start, box, edited = bump(a)
    scene = tricast.Scene(a, field=field, backend="cpu", editable=True)
    before = scene.render(size=SIZE)
    field_s, renderer_s = scene.update_region(start, box)
    assert field_s >= 0 and renderer_s >= 0
    fresh = tricast.Scene(edited, field=field, backend="cpu")
    assert scene.bounds == fresh.bounds
    img = scene.render(size=SIZE)
    assert not np.array_equal(img, before)
    if field != "smooth":
        assert np.array_equal(img, fresh.render(size=SIZE))
        return
    # The smooth field is solved again near the box, the rest kept with its boundary shifts:
    # the same surface within hundredths of a voxel.
    a_buf, b_buf = scene.gbuffer(size=SIZE), fresh.gbuffer(size=SIZE)
    assert np.count_nonzero(a_buf["hit"] != b_buf["hit"]) <= 4
    both = a_buf["hit"] & b_buf["hit"]
    cos = np.sum(a_buf["normal"][both] * b_buf["normal"][both], axis=-1)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    assert angle.mean() <= 1.0 and angle.max() <= 4.0  # measured: 0.31°, 2.4°
    # Hit points (voxels): grazing rays carry a small change far along them.
    moved = np.linalg.norm(a_buf["position"][both] - b_buf["position"][both], axis=-1)
    assert moved.mean() <= 0.05  # measured: 0.023


def test_fortran_order_edits_read_x_y_z() -> None:
    a = ball()
    start, box, edited = bump(a)
    scene = tricast.Scene(a, field="gray", backend="cpu", editable=True)
    # The same box as a Fortran-order array [x, y, z], its start in x, y, z order.
    scene.update_region(start[::-1], np.asfortranarray(box.transpose(2, 1, 0)))
    fresh = tricast.Scene(edited, field="gray", backend="cpu")
    assert np.array_equal(scene.render(size=SIZE), fresh.render(size=SIZE))


def test_gpu_edits_match_a_fresh_gpu_scene(gpu: None) -> None:
    a = ball()
    start, box, edited = bump(a)
    scene = tricast.Scene(a, field="gray", backend="gpu", editable=True)
    scene.update_region(start, box.astype(np.uint8))
    fresh = tricast.Scene(edited, field="gray", backend="gpu")
    assert np.array_equal(scene.render(size=SIZE), fresh.render(size=SIZE))


def test_bad_edits_raise() -> None:
    a = ball()
    plain = tricast.Scene(a, field="gray", backend="cpu")
    with pytest.raises(ValueError, match="not made editable"):
        plain.update_region((0, 0, 0), np.ones((2, 2, 2), bool))
    scene = tricast.Scene(a, field="gray", backend="cpu", editable=True)
    with pytest.raises(ValueError, match="not inside the volume"):
        scene.update_region((38, 0, 0), np.ones((4, 2, 2), bool))
    with pytest.raises(ValueError, match="three voxel indices"):
        scene.update_region((-1, 0, 0), np.ones((2, 2, 2), bool))
    with pytest.raises(ValueError, match="3-D"):
        scene.update_region((0, 0, 0), np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="no surface"):
        scene.update_region((0, 0, 0), np.zeros(a.shape, bool))
    with pytest.raises(ValueError, match="not inside the volume"):
        labelled = tricast.Scene(a.astype(np.uint8), labels=[1], backend="cpu", editable=True)
        labelled.update_region((38, 0, 0), np.ones((4, 2, 2), np.uint8))


def two_labels() -> np.ndarray:
    """Labels 2 and 5 in two balls, [z, y, x]."""
    z, y, x = np.mgrid[:40, :40, :40]
    a = np.zeros((40, 40, 40), dtype=np.uint8)
    a[(x - 13.2) ** 2 + (y - 19.6) ** 2 + (z - 19.1) ** 2 <= 8.5**2] = 2
    a[(x - 27.4) ** 2 + (y - 20.3) ** 2 + (z - 19.8) ** 2 <= 7.0**2] = 5
    return a


@pytest.mark.parametrize("labels", ["all", [2, 5]])
def test_a_labelled_edit_draws_the_edited_labels(labels: str | list[int]) -> None:
    a = two_labels()
    box = np.zeros((6, 12, 14), dtype=np.uint8)  # [z, y, x] at (24, 14, 16)
    box[2:] = 3  # a new label on top
    box[:2, :, 8:] = 2  # label 5 painted as 2
    edited = a.copy()
    edited[24:30, 14:26, 16:30] = box
    scene = tricast.Scene(a, labels=labels, field="gray", backend="cpu", editable=True)
    scene.update_region((24, 14, 16), box)
    if labels != "all":
        edited[edited == 3] = 0  # a chosen list leaves other values outside
    fresh = tricast.Scene(edited, labels=labels, field="gray", backend="cpu")
    assert scene.colors.keys() == fresh.colors.keys()
    a_buf, b_buf = scene.gbuffer(size=SIZE), fresh.gbuffer(size=SIZE)
    assert np.array_equal(a_buf["label"], b_buf["label"])
    assert np.array_equal(scene.render(size=SIZE), fresh.render(size=SIZE))
    assert (3 in np.unique(a_buf["label"])) == (labels == "all")
    with pytest.raises(ValueError, match="integers"):
        scene.update_region((24, 14, 16), box.astype(np.float32))
