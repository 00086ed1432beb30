"""Scenes: rendering from arrays and files, both backends, labels, spacing, errors, cancelling."""

from __future__ import annotations

import _thread
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import BUNNY, REPO, ball

import tricast

SIZE = (64, 48)


def agreement(a: dict, b: dict, ra: np.ndarray, rb: np.ndarray) -> dict[str, float]:
    """The shares `tricast compare` checks (positions in world units; spacing 1 here)."""
    both = a["hit"] & b["hit"]
    d = np.linalg.norm(a["position"] - b["position"], axis=-1)[both]
    colour = np.abs(ra[..., :3].astype(int) - rb[..., :3].astype(int)).max(axis=-1)
    return {
        "hit": float((a["hit"] == b["hit"]).mean()),
        "point": float((d <= tricast.COMPARE_THRESHOLDS["hit_tolerance"]).mean()),
        "colour": float((colour <= 2).mean()),
    }


def test_an_array_and_its_file_give_identical_images(tmp_path: Path) -> None:
    a = ball()
    np.save(tmp_path / "ball.npy", a)
    from_array = tricast.Scene(a, backend="cpu")
    from_file = tricast.Scene(tricast.load(tmp_path / "ball.npy"), backend="cpu")
    img = from_array.render(size=SIZE)
    assert img.shape == (48, 64, 4) and img.dtype == np.uint8
    assert np.array_equal(img, from_file.render(size=SIZE))
    hits = from_array.gbuffer(size=SIZE)["hit"]
    assert 0.2 < hits.mean() < 0.9
    # The same data in Fortran order, indexed [x, y, z].
    fortran = np.asfortranarray(a.transpose(2, 1, 0))
    assert np.array_equal(img, tricast.render(fortran, size=SIZE, backend="cpu"))


def test_the_gbuffer_equals_the_cli_one(tmp_path: Path) -> None:
    binary = shutil.which("tricast") or str(REPO / "target" / "release" / "tricast")
    if not os.path.exists(binary):
        pytest.skip("the tricast binary is not built (cargo build --release)")
    a = (ball(30, 9) * 4).astype(np.uint8)
    np.save(tmp_path / "b.npy", a)
    out = tmp_path / "g.npy"
    subprocess.run(
        [
            binary,
            "render",
            str(tmp_path / "b.npy"),
            "-o",
            str(tmp_path / "r.png"),
            "--backend",
            "cpu",
            "--field",
            "smooth",
            "--size",
            "40x30",
            "--fov",
            "25",
            "--gbuffer",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    cli = np.load(out)
    g = tricast.Scene(a, backend="cpu").gbuffer(size=(40, 30), fov=25)
    assert np.array_equal(cli[..., 0] == 1, g["hit"])
    assert np.array_equal(cli[..., 1:4], g["position"].astype(np.float32))
    assert np.array_equal(cli[..., 4:7], g["normal"].astype(np.float32))
    assert np.array_equal(cli[..., 7], g["label"].astype(np.float32))


def test_gpu_agrees_with_the_cpu_reference(gpu: None) -> None:
    a = ball()
    cpu = tricast.Scene(a, backend="cpu")
    dev = tricast.Scene(a, backend="gpu")
    assert dev.backend == "gpu" and cpu.renderer.startswith("cpu")
    for kw in ({}, {"mode": "hit-interp", "normals": "image"}, {"eye": (80, -40, 60)}):
        r = agreement(
            cpu.gbuffer(size=SIZE, **kw),
            dev.gbuffer(size=SIZE, **kw),
            cpu.render(size=SIZE, **kw),
            dev.render(size=SIZE, **kw),
        )
        t = tricast.COMPARE_THRESHOLDS
        assert r["hit"] * 100 >= t["min_hit_agreement"], (kw, r)
        assert r["point"] * 100 >= t["min_hit_point_agreement"], (kw, r)
        assert r["colour"] * 100 >= t["min_colour_agreement"], (kw, r)


@pytest.mark.parametrize("dtype", [np.bool_, np.uint8, np.int16])
def test_label_maps(dtype: type) -> None:
    labels = np.zeros((32, 32, 48), dtype=np.int16)
    labels[ball(32, 9, (15.5, 15.5, 14.7))[:, :, :32].nonzero()] = 2
    right = np.zeros((32, 32, 48), bool)
    right[:, :, 16:] = ball(32, 9, (15.5, 15.5, 15.3))
    labels[right] = 5
    if dtype is np.bool_:
        mask = labels > 0
        assert np.array_equal(
            tricast.render(mask, size=SIZE, backend="cpu", field="gray"),
            tricast.render(mask.astype(np.uint8), size=SIZE, backend="cpu", field="gray"),
        )
        return
    scene = tricast.Scene(
        labels.astype(dtype),
        labels=[2, 5],
        backend="cpu",
        field="gray",
        colors={2: (1.0, 0.0, 0.0), 5: (0.0, 0.0, 1.0)},
    )
    g = scene.gbuffer(size=SIZE)
    found = set(np.unique(g["label"][g["hit"]]).tolist())
    assert found == {2, 5}
    img = scene.render(size=SIZE)
    red = img[g["label"] == 2]
    blue = img[g["label"] == 5]
    assert (red[:, 0] >= red[:, 2]).all() and (blue[:, 2] >= blue[:, 0]).all()
    only5 = tricast.Scene(labels.astype(dtype), labels=[5], backend="cpu", field="gray")
    assert set(np.unique(only5.gbuffer(size=SIZE)["label"]).tolist()) == {0, 5}
    with pytest.raises(ValueError, match="7"):
        tricast.Scene(labels.astype(dtype), labels=[7], backend="cpu")
    with pytest.raises(ValueError, match="background"):
        tricast.Scene(labels.astype(dtype), labels=[0], backend="cpu")


def test_spacing_is_honoured() -> None:
    # A sphere of radius 12 sampled with voxels 2 units tall in z: 12 voxels across in z.
    z, y, x = np.mgrid[:16, :32, :32]
    squashed = (x - 15.5) ** 2 + (y - 15.5) ** 2 + (2 * (z - 7.5)) ** 2 <= 12**2

    def aspect(img_hit: np.ndarray) -> float:
        rows = np.nonzero(img_hit.any(axis=1))[0]
        cols = np.nonzero(img_hit.any(axis=0))[0]
        return (rows[-1] - rows[0] + 1) / (cols[-1] - cols[0] + 1)

    side = {"eye": (15.5, -200.0, 15.0), "target": (15.5, 15.5, 15.0), "fov": 12, "size": (96, 96)}
    honest = tricast.Scene(tricast.Volume(squashed, spacing=(1, 1, 2)), backend="cpu")
    flat = tricast.Scene(tricast.Volume(squashed), backend="cpu")
    lo, hi = honest.bounds
    assert hi[2] - lo[2] == pytest.approx(2 * (flat.bounds[1][2] - flat.bounds[0][2]))
    side_flat = dict(side, eye=(15.5, -200.0, 7.5), target=(15.5, 15.5, 7.5))
    assert aspect(honest.gbuffer(**side)["hit"]) == pytest.approx(1.0, abs=0.05)
    assert aspect(flat.gbuffer(**side_flat)["hit"]) == pytest.approx(0.5, abs=0.08)


@pytest.mark.parametrize(
    ("array", "kw", "error", "message"),
    [
        (np.zeros((8, 8, 8)), {}, ValueError, "empty mask"),
        (np.ones((8, 8, 8)) * 0.4, {"threshold": 0.5}, ValueError, "empty mask"),
        (np.pad(np.ones((1, 1, 1)), 3), {"field": "gray"}, ValueError, "no surface left"),
        (ball(16, 5), {"field": "wavy"}, ValueError, "field must be"),
        (ball(16, 5), {"backend": "tpu"}, ValueError, "backend must be one of"),
        (ball(16, 5), {"labels": "some"}, ValueError, "all"),
        (ball(16, 5), {"labels": [1], "threshold": 0.5}, ValueError, "exclude"),
        (ball(16, 5), {"colors": {1: (1, 0, 0)}}, ValueError, "colors needs labels"),
        (ball(16, 5), {"labels": [1], "colors": {1: (2, 0, 0)}}, ValueError, r"\[0, 1\]"),
        (ball(16, 5), {"h_weight": 1.0}, ValueError, "gray field"),
        (ball(16, 5), {"opacity": 0.5}, ValueError, "opacity needs labels"),
        (ball(16, 5), {"labels": [1], "opacity": 1.5}, ValueError, r"\[0, 1\]"),
        (ball(16, 5), {"labels": [1], "opacity": {1: "a"}}, ValueError, "float|number"),
        (ball(16, 5), {"labels": [1], "opacity": {4: 0.5}}, ValueError, "label 4"),
        (ball(16, 5), {"labels": [1], "opacity": 0}, ValueError, "nothing to draw"),
    ],
)
def test_bad_scenes_raise(array: np.ndarray, kw: dict, error: type, message: str) -> None:
    kw.setdefault("backend", "cpu")
    with pytest.raises(error, match=message):
        tricast.Scene(array, **kw)


def test_bad_render_arguments_raise() -> None:
    scene = tricast.Scene(ball(16, 5), backend="cpu", field="gray")
    bad = [
        ({"size": (0, 10)}, "image size"),
        ({"mode": "fast"}, "mode must be one of"),
        ({"normals": "sobel"}, "normals must be one of"),
        ({"fov": 180}, "field of view"),
        ({"eye": (7.5, 7.5, 7.5), "target": (7.5, 7.5, 7.5)}, "same point"),
        ({"eye": (1, 2)}, "three numbers"),
        ({"light": (0, 0, 0)}, "light"),
        ({"color": (0.5, 2, 0)}, r"\[0, 1\]"),
    ]
    for kw, message in bad:
        with pytest.raises(ValueError, match=message):
            scene.render(**kw)


def test_too_little_memory_raises_memory_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TRICAST_MEMORY_LIMIT_MB", "1")
    with pytest.raises(MemoryError, match="TRICAST_MEMORY_LIMIT_MB=1"):
        tricast.Scene(ball(64, 20), backend="cpu")


def test_a_panic_becomes_an_exception() -> None:
    with pytest.raises(RuntimeError, match="a test panic on the worker"):
        tricast._tricast._panic_for_tests(True)
    with pytest.raises(BaseException, match="a test panic on the calling thread"):
        tricast._tricast._panic_for_tests(False)
    # The module still works afterwards.
    assert tricast.render(ball(16, 5), size=(8, 8), backend="cpu").shape == (8, 8, 4)


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_many_renders_do_not_grow_memory(backend: str, request: pytest.FixtureRequest) -> None:
    if backend == "gpu":
        request.getfixturevalue("gpu")
    scene = tricast.Scene(ball(), backend=backend, field="gray")
    for _ in range(20):
        scene.render(size=SIZE)
    before = rss_bytes()
    for i in range(200):
        scene.render(size=SIZE, eye=(60 + i % 7, -50, 40))
    growth = rss_bytes() - before
    assert growth < 4 << 20, f"{growth / 2**20:.1f} MiB more after 200 renders"


def long_scene(**kw: object) -> tricast.Scene:
    """The bundled bunny's smooth field: several seconds on two cores."""
    return tricast.Scene(tricast.load(BUNNY), backend="cpu", **kw)


def test_cancelling_from_another_thread_returns_quickly() -> None:
    ev = threading.Event()
    stages: list[str] = []
    set_at: list[float] = []

    def cancel_soon() -> None:
        time.sleep(0.7)
        set_at.append(time.perf_counter())
        ev.set()

    threading.Thread(target=cancel_soon).start()
    with pytest.raises(tricast.CancelledError):
        long_scene(cancel=ev, progress=lambda stage, done, total: stages.append(stage))
    assert time.perf_counter() - set_at[0] < 2.0
    assert stages, "the progress callback was never called"


def test_ctrl_c_and_a_raising_callback_stop_the_preprocessing() -> None:
    timer = threading.Timer(0.7, _thread.interrupt_main)
    timer.start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        long_scene()
    assert time.perf_counter() - t0 < 2.7

    class Stop(Exception):
        pass

    def stop(stage: str, done: int, total: int) -> None:
        raise Stop(stage)

    with pytest.raises(Stop):
        long_scene(progress=stop)


def test_the_gil_is_released_while_preprocessing() -> None:
    ticks = 0
    running = True

    def count() -> None:
        nonlocal ticks
        while running:
            ticks += 1
            time.sleep(0.005)

    t = threading.Thread(target=count)
    t.start()
    try:
        t0 = time.perf_counter()
        tricast.Scene(ball(48, 15), backend="cpu")
        elapsed = time.perf_counter() - t0
    finally:
        running = False
        t.join()
    assert ticks >= 0.3 * elapsed / 0.005, (ticks, elapsed)


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_label_colours_change_without_preprocessing(backend: str, request) -> None:
    if backend == "gpu":
        request.getfixturevalue("gpu")
    labels = np.where(ball(32, 10), 1 + (np.mgrid[:32, :32, :32][2] > 15), 0).astype(np.uint8)
    scene = tricast.Scene(labels, labels="all", field="gray", backend=backend)
    assert set(scene.colors) == {1, 2}
    before = scene.gbuffer(size=SIZE)
    img = scene.render(size=SIZE, colors={2: (0.0, 1.0, 0.0)})
    assert scene.colors[2] == (0.0, 1.0, 0.0)
    two = before["label"] == 2
    rgb = img[..., :3].astype(int)
    assert (rgb[two][:, 1] >= rgb[two][:, 0]).all() and (rgb[two][:, 1] >= rgb[two][:, 2]).all()
    assert np.array_equal(scene.gbuffer(size=SIZE)["hit"], before["hit"])
    with pytest.raises(ValueError, match="label 9 is not in"):
        scene.set_colors({9: (1, 0, 0)})
    with pytest.raises(ValueError, match="without labels"):
        tricast.Scene(labels, field="gray", backend="cpu").set_colors({1: (1, 0, 0)})


def test_a_mesh_of_the_surface() -> None:
    r = 10.3
    m = tricast.mesh(ball(40, r), refine=1)
    v, f, n = m["vertices"], m["faces"], m["normals"]
    assert v.shape[1] == 3 and f.shape[1] == 3 and n.shape == v.shape
    c = np.array([19.5 + 0.1, 19.5 - 0.2, 19.5 + 0.3])  # conftest's ball centre, (x, y, z)
    radial = np.linalg.norm(v - c, axis=1)
    assert np.abs(radial - r).mean() < 0.1
    outward = ((v - c) / radial[:, None] * n).sum(axis=1)
    assert (outward > 0.99).mean() > 0.99
    a, b, cc = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, cc)).sum() / 6
    assert volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.02)
    with pytest.raises(ValueError, match="empty mask"):
        tricast.mesh(np.zeros((8, 8, 8)))


def test_a_mesh_per_label_shares_the_interface() -> None:
    # A ball in two labels, cut at z = 15.5 (array axes z, y, x).
    r = 10.3
    labels = np.where(ball(40, r), 1 + (np.mgrid[:40, :40, :40][0] > 15), 0).astype(np.uint8)
    meshes = tricast.label_meshes(labels, refine=0)
    assert sorted(meshes) == [1, 2]
    vertices = [{tuple(p) for p in meshes[k]["vertices"]} for k in (1, 2)]
    shared = vertices[0] & vertices[1]
    assert len(shared) > 200
    # The interface lies on the cut (but where it meets the sphere, on the sphere), the rest
    # on the sphere.
    c = np.array([19.5 + 0.1, 19.5 - 0.2, 19.5 + 0.3])  # conftest's ball centre, (x, y, z)
    cut = np.array([p for p in shared if np.linalg.norm(np.array(p[:2]) - c[:2]) < r - 2])
    off = np.abs(cut[:, 2] - 15.5)
    assert len(cut) > 100 and off.mean() < 0.08 and off.max() < 0.3
    outer = np.array([p for p in vertices[0] | vertices[1] if p not in shared])
    assert np.abs(np.linalg.norm(outer - c, axis=1) - r).mean() < 0.1
    for k in (1, 2):
        v, f = meshes[k]["vertices"], meshes[k]["faces"]
        a, b, cc = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        assert np.einsum("ij,ij->i", a, np.cross(b, cc)).sum() > 0  # turned outwards
    with pytest.raises(ValueError, match="label 7"):
        tricast.label_meshes(labels, labels=[7])


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_a_scene_meshes_the_surface_it_draws(backend: str, request) -> None:
    if backend == "gpu":
        request.getfixturevalue("gpu")
    labels = np.where(ball(32, 10), 1 + (np.mgrid[:32, :32, :32][2] > 15), 0).astype(np.uint8)
    kw: dict = {"field": "gray", "backend": backend}

    def same(a: dict, b: dict) -> bool:
        return all(np.array_equal(a[k], b[k]) for k in ("vertices", "normals", "faces"))

    union = tricast.mesh(labels, labels="all", field="gray")
    scene = tricast.Scene(labels, labels="all", editable=True, **kw)
    assert same(scene.mesh(), union)
    # Translucent label 2: the field drawn holds label 1 only, the mesh both; hidden: label 1.
    assert same(tricast.Scene(labels, labels="all", opacity={2: 0.3}, **kw).mesh(), union)
    one = tricast.mesh(labels, labels=[1], field="gray", refine=0)
    assert not same(one, tricast.mesh(labels, labels="all", field="gray", refine=0))
    hidden = tricast.Scene(labels, labels="all", opacity={2: 0.0}, **kw)
    assert same(hidden.mesh(refine=0), one)
    # After an edit, the edited surface: a new label-2 box beside the ball.
    box = np.full((4, 4, 4), 2, dtype=np.uint8)
    scene.update_region((1, 1, 1), box)
    edited = labels.copy()
    edited[1:5, 1:5, 1:5] = 2
    assert same(scene.mesh(refine=0), tricast.mesh(edited, labels="all", field="gray", refine=0))
    with pytest.raises(ValueError, match="refine"):
        scene.mesh(refine=4)
    # Simplified: at most the count asked, its vertices among the full mesh's (on the surface).
    full = scene.mesh()
    fewer = scene.mesh(decimate=len(full["faces"]) // 4)
    assert len(full["faces"]) // 8 < len(fewer["faces"]) <= len(full["faces"]) // 4
    on_surface = {tuple(p) for p in full["vertices"]}
    assert all(tuple(p) in on_surface for p in fewer["vertices"])
    assert same(
        fewer, tricast.mesh(edited, labels="all", field="gray", decimate=len(full["faces"]) // 4)
    )
    with pytest.raises(ValueError, match="largest deviation"):
        scene.mesh(decimate=100, max_error=-1.0)
    # Clipped by the plane z <= 15.5 (world z is the last array axis here: x): capped.
    half = scene.mesh(clip=[(0.0, 0.0, 1.0, 15.5)], refine=0)
    assert same(
        half, tricast.mesh(edited, labels="all", field="gray", clip=[(0, 0, 1, 15.5)], refine=0)
    )
    z = half["vertices"][:, 2]
    assert z.max() <= 15.5 + 1e-9 and (np.abs(z - 15.5) < 1e-9).sum() > 50
    cap = np.abs(z - 15.5) < 1e-9
    assert np.allclose(half["normals"][cap & (np.abs(half["normals"][:, 2]) > 0.999)][:, 2], 1.0)
    with pytest.raises(ValueError, match="clipping plane"):
        scene.mesh(clip=[(0.0, 0.0, 0.0, 1.0)])


def test_meshes_are_written_as_the_mesh_command_writes_them(tmp_path: Path) -> None:
    m = tricast.mesh(ball(24, 6.3), field="gray", refine=0)
    v, n, f = m["vertices"], m["normals"], m["faces"]
    ply = tmp_path / "ball.ply"
    tricast.write_mesh(ply, m)
    data = ply.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    assert f"element vertex {len(v)}" in header and f"element face {len(f)}" in header
    xyz = np.frombuffer(data, dtype="<f4", count=6 * len(v), offset=end).reshape(-1, 6)
    assert np.allclose(xyz[:, :3], v, atol=1e-5) and np.allclose(xyz[:, 3:], n, atol=1e-6)
    faces = np.frombuffer(data, dtype=np.uint8, offset=end + 24 * len(v)).reshape(-1, 13)
    assert (faces[:, 0] == 3).all()
    assert np.array_equal(faces[:, 1:].copy().view("<i4"), f)
    stl = tmp_path / "ball.stl"
    tricast.write_mesh(stl, m)
    raw = stl.read_bytes()
    assert int.from_bytes(raw[80:84], "little") == len(f) and len(raw) == 84 + 50 * len(f)
    obj = tmp_path / "ball.obj"
    tricast.write_mesh(obj, m)
    lines = obj.read_text().splitlines()
    assert sum(line.startswith("v ") for line in lines) == len(v)
    assert sum(line.startswith("f ") for line in lines) == len(f)
    # Nothing replaced unless asked; nothing left behind by a refused or failed write.
    with pytest.raises(FileExistsError, match="overwrite"):
        tricast.write_mesh(ply, {**m, "faces": f[:10]})
    assert ply.read_bytes() == data
    tricast.write_mesh(ply, {**m, "faces": f[:10]}, overwrite=True)
    assert "element face 10\n" in ply.read_bytes()[:400].decode(errors="replace")
    with pytest.raises(ValueError, match="unknown mesh format"):
        tricast.write_mesh(tmp_path / "ball.vtk", m)
    with pytest.raises(ValueError, match="is not a vertex"):
        tricast.write_mesh(tmp_path / "bad.ply", {**m, "faces": f + len(v)})
    with pytest.raises(ValueError, match="normals for"):
        tricast.write_mesh(tmp_path / "bad.ply", {**m, "normals": n[:-1]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball.obj", "ball.ply", "ball.stl"]


def test_clipping_planes_cut_and_cap() -> None:
    # The ball cut through its centre (keep z <= centre): seen from above, the cap is a flat
    # disc facing up, nothing is drawn above the plane, and the CLI's G-buffer agrees.
    a = ball(30, 9)
    scene = tricast.Scene(a, backend="cpu")
    (lo, hi) = scene.bounds
    centre = [(lo[i] + hi[i]) / 2 for i in range(3)]
    eye = [centre[0], centre[1] + 0.01, centre[2] + 40.0]
    plane = (0.0, 0.0, 1.0, centre[2])
    g = scene.gbuffer(size=(60, 60), eye=eye, target=centre, clip=[plane])
    hits = g["hit"]
    assert hits.sum() > 500
    assert (g["position"][hits][:, 2] <= centre[2] + 1e-9).all()
    cap = np.abs(g["normal"][hits] - [0.0, 0.0, 1.0]).max(axis=1) < 1e-6
    assert cap.mean() > 0.9
    open_view = scene.gbuffer(size=(60, 60), eye=eye, target=centre)
    assert open_view["position"][open_view["hit"]][:, 2].max() > centre[2] + 8.0
    img = scene.render(size=(60, 60), eye=eye, target=centre, clip=[plane])
    assert img.shape == (60, 60, 4)
    for bad in ([(0.0, 0.0, 0.0, 1.0)], [(1.0, 0.0, 0.0)], [plane] * 7):
        with pytest.raises(ValueError):
            scene.render(size=(8, 8), clip=bad)


def test_a_translucent_label_shows_the_one_inside_it() -> None:
    # Label 1 a shell around label 2: with the shell at 0.3 the core shows through it.
    shell = ball(32, 11).astype(np.uint8)
    shell[ball(32, 5)] = 2
    red, blue = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    colours = {1: red, 2: blue}
    view = {"size": SIZE, "eye": (15.5, -45.0, 15.5), "target": (15.5, 15.5, 15.5), "fov": 30}
    kw: dict = {"backend": "cpu", "field": "gray", "colors": colours, **view}
    opaque = tricast.render(shell, labels=[1, 2], **kw)
    core = tricast.render(shell, labels=[2], **kw)
    scene = tricast.Scene(
        shell, labels=[1, 2], opacity={1: 0.3}, backend="cpu", field="gray", colors=colours
    )
    assert scene.translucent == {1: 0.3}
    img = scene.render(**view)
    g = tricast.Scene(shell, labels=[2], backend="cpu", field="gray").gbuffer(**view)
    inside = g["hit"]
    assert inside.sum() > 100
    # Where the core is behind the shell: 0.3 of the shell's red over 0.7 of the core's blue.
    want = 0.3 * opaque[inside][:, :3].astype(float) + 0.7 * core[inside][:, :3].astype(float)
    assert np.abs(img[inside][:, :3] - want).max() <= 2
    assert (img[inside][:, 2] > opaque[inside][:, 2]).all()
    hidden = tricast.render(shell, labels=[1, 2], opacity={1: 0}, **kw)
    assert np.array_equal(hidden, core)


def test_translucent_labels_agree_on_the_gpu(gpu: None) -> None:
    # The GPU draws the translucent labels in its own passes, the CPU reference composites them.
    shell = ball(32, 11).astype(np.uint8)
    shell[ball(32, 5)] = 2
    view = {"size": SIZE, "eye": (15.5, -45.0, 15.5), "target": (15.5, 15.5, 15.5), "fov": 30}
    for opacity in ({1: 0.3}, {1: 0.3, 2: 0.6}):
        cpu, dev = (
            tricast.Scene(shell, labels=[1, 2], opacity=opacity, backend=b, field="gray")
            for b in ("cpu", "gpu")
        )
        a, b = cpu.render(**view), dev.render(**view)
        drawn = (a[..., :3] != a[0, 0, :3]).any(axis=-1)
        assert drawn.sum() > 200, opacity
        differ = (np.abs(a[..., :3].astype(int) - b[..., :3].astype(int)) > 3).any(axis=-1)
        assert differ.mean() <= 0.01, (opacity, differ.sum())


def test_bricks_beyond_the_gpu_memory_budget_draw_the_same_frames(gpu: None) -> None:
    # The bunny's gray field has 14.9 MiB of bricks: with 4 MiB they go through a pool, tile by
    # tile, and the frames are the unlimited scene's, bit for bit.
    kw = {"field": "gray", "backend": "gpu"}
    vol = tricast.load(BUNNY)
    whole = tricast.Scene(vol, **kw)
    pooled = tricast.Scene(vol, gpu_memory=4, **kw)
    assert whole.pool_mib is None
    assert pooled.pool_mib is not None and 3.0 < pooled.pool_mib <= 4.0
    view = {"size": (96, 80)}
    for mode in ("full", "hit-interp"):
        a, b = whole.gbuffer(mode=mode, **view), pooled.gbuffer(mode=mode, **view)
        assert a["hit"].sum() > 1000
        for key in ("hit", "position", "normal"):
            assert np.array_equal(a[key], b[key]), (mode, key)
        assert np.array_equal(whole.render(mode=mode, **view), pooled.render(mode=mode, **view))
    with pytest.raises(RuntimeError, match="gpu-memory"):
        tricast.Scene(vol, gpu_memory=0, **kw)
