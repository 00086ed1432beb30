"""tricast.dask: chunks preprocessed on a LocalCluster of 2 worker processes give the store a
single process writes, also when a worker dies mid-run; render_many renders each mask."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ball

import tricast

distributed = pytest.importorskip("distributed")
import tricast.dask as tdask  # noqa: E402

SIZE = (64, 48)


def write_zarr(path: Path, a: np.ndarray, chunk: int = 16) -> None:
    """A Zarr v3 array of uint8 ``a`` ([z, y, x]), uncompressed: the format tricast reads."""
    path.mkdir()
    meta = {
        "zarr_format": 3,
        "node_type": "array",
        "shape": list(a.shape),
        "data_type": "uint8",
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [chunk] * 3}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "codecs": [{"name": "bytes"}],
        "fill_value": 0,
    }
    (path / "zarr.json").write_text(json.dumps(meta))
    grid = [-(-n // chunk) for n in a.shape]
    for z in range(grid[0]):
        for y in range(grid[1]):
            for x in range(grid[2]):
                block = np.zeros((chunk,) * 3, dtype=np.uint8)
                part = a[
                    z * chunk : (z + 1) * chunk,
                    y * chunk : (y + 1) * chunk,
                    x * chunk : (x + 1) * chunk,
                ]
                block[: part.shape[0], : part.shape[1], : part.shape[2]] = part
                d = path / "c" / str(z) / str(y)
                d.mkdir(parents=True, exist_ok=True)
                (d / str(x)).write_bytes(block.tobytes())


def mask() -> np.ndarray:
    a = ball(44, 14.0).astype(np.uint8)
    a[5:12, 6:40, 30:36] = 1  # a slab beside the ball
    return a


@pytest.fixture(scope="module")
def client():  # type: ignore[no-untyped-def]
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def draw(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    s = tricast.Scene.open(path, backend="cpu")
    return s.render(size=SIZE), s.gbuffer(size=SIZE)


def same(a: tuple[np.ndarray, dict[str, np.ndarray]], b: tuple[np.ndarray, dict[str, np.ndarray]]):
    assert np.array_equal(a[0], b[0])
    for k in ("hit", "position", "normal"):
        assert np.array_equal(a[1][k], b[1][k]), k


def test_chunks_on_two_workers_give_the_single_process_store(tmp_path: Path, client) -> None:
    a = mask()
    zarr = tmp_path / "mask.zarr"
    write_zarr(zarr, a)
    whole = tmp_path / "whole.tricast"
    tricast.preprocess(tricast.load(zarr), whole, field="gray")
    out = tmp_path / "dask.tricast"
    plan = tdask.preprocess(zarr, out, client=client, chunks=16)
    assert plan["count"] == 27
    # A worker process (Python, numpy, distributed and the chunk) stays far below a GiB.
    assert 10 < plan["worker_peak_mib"] < 1024, plan
    same(draw(out), draw(whole))
    assert tricast.Scene.open(out, backend="cpu").field == "gray"
    with pytest.raises(FileExistsError):
        tdask.preprocess(zarr, out, client=client, chunks=16)
    with pytest.raises(ValueError, match="not chunked"):
        tdask.preprocess(zarr, tmp_path / "s.tricast", client=client, field="smooth")


def test_a_worker_killed_mid_run_is_replaced_and_the_store_is_the_same(
    tmp_path: Path, client
) -> None:
    a = mask()
    zarr = tmp_path / "mask.zarr"
    write_zarr(zarr, a)
    whole = tmp_path / "whole.tricast"
    tricast.preprocess(tricast.load(zarr), whole, field="binary")
    out = tmp_path / "dask.tricast"
    done: list[BaseException | dict] = []

    def run() -> None:
        try:
            done.append(tdask.preprocess(zarr, out, client=client, chunks=8, field="binary"))
        except BaseException as e:  # reported below
            done.append(e)

    t = threading.Thread(target=run)
    t.start()
    # Once chunks are being computed, kill one worker process (its nanny starts another).
    deadline = time.time() + 60
    while not any(tmp_path.glob(".dask.tricast.partial-*/mask")) and time.time() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)
    assert t.is_alive(), "the run ended before a worker could be killed"
    victim = next(iter(client.scheduler_info()["workers"]))
    try:
        client.run(os._exit, 1, workers=[victim])
    except Exception:
        pass  # the connection to the dying worker closes
    t.join(120)
    assert done and isinstance(done[0], dict), done
    assert len(client.scheduler_info()["workers"]) >= 1
    same(draw(out), draw(whole))


def test_render_many_renders_each_mask(client) -> None:
    masks = [ball(32, 9.0), ball(32, 12.0)]
    images = tdask.render_many(masks, client=client, backend="cpu", size=SIZE, field="gray")
    for m, img in zip(masks, images):
        assert np.array_equal(img, tricast.render(m, backend="cpu", size=SIZE, field="gray"))


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_a_frame_drawn_in_bands_on_two_workers_is_the_single_process_frame(
    tmp_path: Path, client, backend: str
) -> None:
    if backend == "gpu" and os.environ.get("TRICAST_SKIP_GPU") == "1":
        pytest.skip("TRICAST_SKIP_GPU=1 is set")
    store = tmp_path / "m.tricast"
    tricast.preprocess(mask(), store, field="gray")
    one = tricast.Scene.open(store, backend=backend)
    for mode, normals in (
        ("full", "gradient"),
        ("hit-interp-edges", "image"),
        ("coarse3", "image"),
    ):
        view = {"size": (64, 61), "mode": mode, "normals": normals}
        a = one.render(**view)
        assert (a[..., :3] != a[0, 0, :3]).any(axis=-1).sum() > 500
        b = tdask.render(store, client=client, backend=backend, bands=5, **view)
        assert np.array_equal(a, b), (mode, normals)


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_a_frame_drawn_from_slabs_of_bricks_composites_to_the_single_process_frame(
    tmp_path: Path, client, backend: str
) -> None:
    if backend == "gpu" and os.environ.get("TRICAST_SKIP_GPU") == "1":
        pytest.skip("TRICAST_SKIP_GPU=1 is set")
    store = tmp_path / "m.tricast"
    tricast.preprocess(mask(), store, field="smooth")
    one = tricast.Scene.open(store, backend=backend)
    lo, hi = (np.array(v) for v in one.bounds)
    centre = (lo + hi) / 2
    for eye in (None, centre + (hi - lo) * np.array([1.5, -1.2, 0.9])):
        view = {"size": (64, 61), "eye": eye}
        a = one.render(**view)
        background = (a[..., :3] == a[0, 0, :3]).all(axis=-1)
        assert (~background).sum() > 500
        b = tdask.render(store, client=client, backend=backend, split="bricks", bands=3, **view)
        # Each hit is the same root, found from another start within the root finder's
        # tolerance: at most a step of 1 in a colour.
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1
        # Each slab draws a part of the frame, the others show the background there; on the
        # GPU each slab's device holds its bricks and their neighbours (on a grid of 6 bricks
        # across, the middle slab's neighbours are all the ball's bricks).
        slabs = [tricast.Scene.open(store, backend=backend, share=(k, 3)) for k in range(3)]
        drawn = [(s.render(**view)[..., :3] != a[0, 0, :3]).any(axis=-1).sum() for s in slabs]
        assert sum(1 for d in drawn if d > 0) >= 2 and max(drawn) < (~background).sum(), drawn
        if backend == "gpu":
            whole, parts = one.field_mib, [s.field_mib for s in slabs]
            assert whole is not None and all(p is not None and p <= whole for p in parts)
            assert min(p for p in parts if p is not None) < whole, (whole, parts)


def test_a_frame_split_by_bricks_refuses_what_a_slab_cannot_draw(tmp_path: Path, client) -> None:
    store = tmp_path / "m.tricast"
    tricast.preprocess(mask(), store, field="gray")
    for view in ({"mode": "coarse3"}, {"normals": "image"}, {"clip": [(1, 0, 0, 20)]}):
        with pytest.raises(ValueError, match="split by bricks"):
            tdask.render(store, client=client, backend="cpu", split="bricks", **view)
    with pytest.raises(ValueError, match="split must be"):
        tdask.render(store, client=client, backend="cpu", split="depth")
    with pytest.raises(ValueError, match="share 3 of 3"):
        tricast.Scene.open(store, backend="cpu", share=(3, 3))
    # The eye inside the volume's box: refused by the slab's scene.
    scene = tricast.Scene.open(store, backend="cpu", share=(0, 2))
    lo, hi = (np.array(v) for v in scene.bounds)
    with pytest.raises(RuntimeError, match="inside the volume's box"):
        scene.render(size=(16, 16), eye=(lo + hi) / 2, target=hi)
    assert tdask.nearest_of(
        [
            (np.zeros((1, 2, 4), np.uint8), np.array([[1.0, np.inf]])),
            (np.ones((1, 2, 4), np.uint8), np.array([[0.5, np.inf]])),
        ]
    ).tolist() == [[[1, 1, 1, 1], [0, 0, 0, 0]]]
