"""Volumes from arrays and files: axis order, value types, geometry, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import BUNNY, ball

import tricast


def test_c_order_is_z_y_x_and_fortran_order_is_x_y_z() -> None:
    a = np.zeros((4, 5, 6), dtype=np.uint8)  # [z, y, x]
    a[3, 2, 1] = 7
    v = tricast.Volume(a)
    assert v.dims == (6, 5, 4)
    f = np.asfortranarray(a.transpose(2, 1, 0))  # [x, y, z], same memory order
    w = tricast.Volume(f)
    assert w.dims == (6, 5, 4)
    assert np.array_equal(v.to_numpy(), a)
    assert np.array_equal(w.to_numpy(), a)
    # A strided view is read in its logical C order.
    s = np.zeros((8, 5, 6), dtype=np.uint8)[::2]
    s[3, 2, 1] = 7
    assert np.array_equal(tricast.Volume(s).to_numpy(), a)


@pytest.mark.parametrize(
    ("dtype", "stored"),
    [
        (np.bool_, "uint8"),
        (np.uint8, "uint8"),
        (np.int8, "int16"),
        (np.int16, "int16"),
        (np.uint16, "uint16"),
        (np.int32, "int32"),
        (np.uint32, "int32"),
        (np.int64, "int32"),
        (np.float16, "float32"),
        (np.float32, "float32"),
        (np.float64, "float32"),
        (np.dtype(">i2"), "int16"),
    ],
)
def test_value_types(dtype: np.dtype, stored: str) -> None:
    a = np.arange(2 * 3 * 4).reshape(2, 3, 4) % 2
    v = tricast.Volume(a.astype(dtype))
    assert str(v.dtype) == stored
    assert np.array_equal(v.to_numpy(), a)


def test_spacing_and_affine() -> None:
    v = tricast.Volume(np.ones((2, 3, 4), np.uint8), spacing=(0.5, 0.8, 2.0))
    assert v.spacing == pytest.approx((0.5, 0.8, 2.0))
    m = np.array([[0, 0, 2, 10], [0, 1, 0, 20], [3, 0, 0, 30], [0, 0, 0, 1]], float)
    w = tricast.Volume(np.ones((2, 3, 4), np.uint8), affine=m)
    assert np.array_equal(w.affine, m)
    assert w.spacing == pytest.approx((3, 1, 2))


@pytest.mark.parametrize(
    ("array", "kw", "message"),
    [
        (np.array(1), {}, "3-D"),
        (np.ones((3, 3)), {}, "3-D"),
        (np.ones((0, 3, 3)), {}, "no voxel"),
        (np.full((2, 2, 2), np.nan), {}, "NaN"),
        (np.full((2, 2, 2), np.inf, np.float32), {}, "infinite"),
        (np.full((2, 2, 2), 1e300), {}, "float32 range"),
        (np.full((2, 2, 2), 2**40), {}, "int32"),
        (np.ones((2, 2, 2), complex), {}, "unsupported"),
        (np.ones((2, 2, 2)), {"spacing": (1, 0, 1)}, "positive"),
        (np.ones((2, 2, 2)), {"spacing": (1, 1)}, "three numbers"),
        (np.ones((2, 2, 2)), {"affine": np.zeros((4, 4))}, "affine"),
        (np.ones((2, 2, 2)), {"affine": np.eye(3)}, "4x4"),
        (np.ones((2, 2, 2)), {"affine": np.eye(4), "spacing": (1, 1, 1)}, "not both"),
    ],
)
def test_bad_arrays_raise_value_error(array: np.ndarray, kw: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        tricast.Volume(array, **kw)


def test_files_load_and_bad_files_raise_os_errors(tmp_path) -> None:
    v = tricast.load(BUNNY)
    assert v.dims == (256, 250, 197)
    assert str(v.dtype) == "uint8"
    with pytest.raises(FileNotFoundError, match="no such file"):
        tricast.load(tmp_path / "missing.nii")
    broken = tmp_path / "broken.nii"
    broken.write_bytes(b"\x5c\x01\x00\x00" + b"\x00" * 100)
    with pytest.raises(OSError, match=r"broken\.nii") as e:
        tricast.load(broken)
    assert "\n" not in str(e.value)
    unknown = tmp_path / "x.png"
    unknown.write_bytes(b"x")
    with pytest.raises(OSError, match="unknown file type"):
        tricast.load(unknown)


def test_npy_file_and_array_hold_the_same_values(tmp_path) -> None:
    a = ball(20, 6).astype(np.int16) * 3
    np.save(tmp_path / "b.npy", a)
    f = tricast.load(tmp_path / "b.npy")
    assert f.dims == tricast.Volume(a).dims
    assert np.array_equal(f.to_numpy(), a)
    assert tricast.Volume(a).label_counts() == {0: int((a == 0).sum()), 3: int((a == 3).sum())}


def test_a_zarr_directory_loads(tmp_path) -> None:
    # A Zarr v2 array written by hand: raw little-endian chunks of 4 x 4 x 4, C order.
    a = (ball(10, 3.5) * 5).astype(np.uint16)
    root = tmp_path / "mask.zarr"
    root.mkdir()
    (root / ".zarray").write_text(
        '{"zarr_format": 2, "shape": [10, 10, 10], "chunks": [4, 4, 4], "dtype": "<u2", '
        '"compressor": null, "fill_value": 0, "order": "C", "filters": null}'
    )
    padded = np.zeros((12, 12, 12), np.uint16)
    padded[:10, :10, :10] = a
    for cz in range(3):
        for cy in range(3):
            for cx in range(3):
                chunk = padded[cz * 4 : cz * 4 + 4, cy * 4 : cy * 4 + 4, cx * 4 : cx * 4 + 4]
                (root / f"{cz}.{cy}.{cx}").write_bytes(chunk.astype("<u2").tobytes())
    v = tricast.load(root)
    assert v.dims == (10, 10, 10)
    assert np.array_equal(v.to_numpy(), a)
    with pytest.raises(OSError, match="has 1 level"):
        tricast.load(root, level=2)


def test_missing_zarr_chunks_read_as_the_fill_value_with_one_warning(tmp_path: Path) -> None:
    import json
    import warnings

    # A Zarr v2 array of 8³ in chunks of 4³, raw bytes; chunk (1, 0, 0) is not written.
    root = tmp_path / "holes.zarr"
    root.mkdir()
    meta = {
        "zarr_format": 2,
        "shape": [8, 8, 8],
        "chunks": [4, 4, 4],
        "dtype": "|u1",
        "compressor": None,
        "fill_value": 0,
        "order": "C",
        "filters": None,
    }
    (root / ".zarray").write_text(json.dumps(meta))
    for cz in range(2):
        for cy in range(2):
            for cx in range(2):
                if (cz, cy, cx) != (1, 0, 0):
                    (root / f"{cz}.{cy}.{cx}").write_bytes(bytes([7]) * 64)
    with pytest.warns(UserWarning, match="1 of 8 chunks are not stored") as said:
        vol = tricast.load(root)
    assert len([w for w in said if "chunks are not stored" in str(w.message)]) == 1
    values = vol.to_numpy()
    assert (values[4:, :4, :4] == 0).all() and (values[:4] == 7).all()
    # A complete array says nothing.
    (root / "1.0.0").write_bytes(bytes([7]) * 64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (tricast.load(root).to_numpy() == 7).all()
