"""The napari plugin: its manifest, the camera conversion, and the dock widget in a headless viewer
(Qt on Xvfb: run under `xvfb-run -a`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import ball

import tricast
from tricast.napari_view import ORTHOGRAPHIC_FOV, camera_view, layer_volume

napari = pytest.importorskip("napari")


def two_labels() -> np.ndarray:
    """A big label 1 at high x and a small label 2 at low x and high y, indexed [z, y, x]."""
    data = np.zeros((40, 40, 56), dtype=np.uint8)
    big = np.zeros(data.shape, bool)
    big[:, :, 16:] = ball(40, 11, (19.5, 17.2, 19.7))
    data[big] = 1
    data[:, :, :40][ball(40, 6, (19.5, 29.3, 10.2))] = 2
    return data


def test_the_manifest_names_the_widget() -> None:
    from npe2 import PluginManifest

    manifest = PluginManifest.from_distribution("tricast")
    assert manifest.name == "tricast"
    (widget,) = manifest.contributions.widgets or []
    (command,) = [c for c in manifest.contributions.commands or [] if c.id == widget.command]
    assert command.python_name == "tricast._napari_widget:SurfaceWidget"


def test_camera_view_converts_axes_and_distance() -> None:
    v = camera_view(
        center=(5.0, 6.0, 7.0),
        view_direction=(-1.0, 0.0, 0.0),
        up_direction=(0.0, -1.0, 0.0),
        zoom=10.0,
        perspective=30.0,
        canvas_size=(400, 600),
        image_size=(300, 200),
    )
    assert v.target == (7.0, 6.0, 5.0)
    assert v.up == (0.0, -1.0, 0.0)
    # 400 px / 10 px per unit = 40 units across the smaller side, here the image's height.
    assert v.eye[2] - 5.0 == pytest.approx(40 / (2 * math.tan(math.radians(15))))
    assert v.eye[:2] == (7.0, 6.0) and v.mirror
    ortho = camera_view((0, 0, 0), (0, 0, 1), (0, -1, 0), 1.0, 0.0, (100, 100), (100, 100))
    assert ortho.fov == ORTHOGRAPHIC_FOV and ortho.eye[0] < -1000


def test_layer_volume_takes_scale_and_translate() -> None:
    v = layer_volume(np.ones((2, 3, 4), np.uint8), scale=(2.0, 0.5, 0.25), translate=(1, 2, 3))
    assert v.dims == (4, 3, 2)
    np.testing.assert_allclose(
        v.affine,
        [[0.25, 0, 0, 3], [0, 0.5, 0, 2], [0, 0, 2.0, 1], [0, 0, 0, 1]],
    )
    with pytest.raises(ValueError, match="3-D"):
        layer_volume(np.ones((2, 3)))


def centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean(), rows.mean()])


def dominant(img: np.ndarray, channel: int) -> np.ndarray:
    rgb = img[..., :3].astype(int)
    others = [c for c in range(3) if c != channel]
    return (rgb[..., channel] > 60) & (rgb[..., channel] > 1.6 * rgb[..., others].max(axis=-1))


def show(viewer, qtbot, backend: str = "cpu"):
    """A widget on `viewer`'s Labels layer with its (default: smooth) field built on `backend`."""
    from tricast._napari_widget import SurfaceWidget

    widget = SurfaceWidget(viewer)
    qtbot.addWidget(widget)
    widget.backend_box.setCurrentText(backend)
    widget.build()
    widget.wait(60)
    assert widget.error is None, widget.error
    return widget


@pytest.fixture
def shown(make_napari_viewer, qtbot):
    from napari.utils.colormaps import DirectLabelColormap

    viewer = make_napari_viewer(show=True)  # napari draws nothing into a hidden canvas
    layer = viewer.add_labels(two_labels(), scale=(1.0, 1.0, 1.0), name="two")
    layer.colormap = DirectLabelColormap(
        color_dict={None: (0, 0, 0, 0), 0: (0, 0, 0, 0), 1: (1, 0, 0, 1), 2: (0, 0, 1, 1)}
    )
    viewer.dims.ndisplay = 3
    return viewer, show(viewer, qtbot)


def test_the_widget_shows_the_labels_in_their_colours(shown) -> None:
    _, widget = shown
    img = widget.frame((120, 100))
    assert img.shape == (100, 120, 4)
    red, blue = dominant(img, 0), dominant(img, 2)
    assert red.mean() > 0.05 and blue.mean() > 0.005, (red.mean(), blue.mean())
    assert red.sum() > 3 * blue.sum()  # the big label is the red one


@pytest.mark.parametrize("angles", [(0, 0, 90), (0, 0, 0), (30, -40, 70), (-20, 60, 150)])
def test_turning_napari_s_camera_turns_the_picture(shown, angles) -> None:
    viewer, widget = shown
    layer = viewer.layers["two"]
    camera = widget._camera()
    camera.angles = angles
    camera.perspective = 20
    shot = viewer.screenshot(canvas_only=True)  # napari's own rendering of the layer
    size = (shot.shape[1] // 4, shot.shape[0] // 4)  # the same view, at a quarter of the size
    ours = widget.frame(size)
    # The same camera given to tricast directly, mirrored as napari draws (right-handed order).
    view = widget.current_view(size)
    direct = tricast.Scene(
        layer_volume(layer.data, layer.scale, layer.translate),
        labels="all",
        field="smooth",
        backend="cpu",
        colors={1: (1, 0, 0), 2: (0, 0, 1)},
    ).render(size=size, **view.render_args())
    assert np.array_equal(ours, direct[:, ::-1])
    # Each label where napari draws it: centroids within 5 % of the image's width.
    for channel in (0, 2):
        ours_c = centroid(dominant(ours, channel)) / size[0]
        theirs_c = centroid(dominant(shot, channel)) / shot.shape[1]
        assert np.linalg.norm(ours_c - theirs_c) < 0.05, (angles, channel, ours_c, theirs_c)


def test_a_new_layer_colormap_recolours_without_a_rebuild(shown) -> None:
    from napari.utils.colormaps import DirectLabelColormap

    viewer, widget = shown
    scene = widget.scene
    viewer.layers["two"].colormap = DirectLabelColormap(
        color_dict={None: (0, 0, 0, 0), 0: (0, 0, 0, 0), 1: (0, 1, 0, 1), 2: (0, 0, 1, 1)}
    )
    assert widget.scene is scene  # not preprocessed again
    assert scene.colors[1] == (0.0, 1.0, 0.0)
    img = widget.frame((120, 100))
    assert dominant(img, 1).mean() > 0.05 and dominant(img, 0).mean() == 0


def test_the_gpu_widget_agrees_with_the_cpu_one(shown, qtbot, gpu) -> None:
    viewer, widget = shown
    on_gpu = show(viewer, qtbot, "gpu")
    assert on_gpu.scene is not None and on_gpu.scene.backend == "gpu"
    a, b = widget.frame((96, 80)), on_gpu.frame((96, 80))
    close = np.abs(a[..., :3].astype(int) - b[..., :3].astype(int)).max(axis=-1) <= 2
    assert close.mean() * 100 >= tricast.COMPARE_THRESHOLDS["min_colour_agreement"]


def test_saving_a_view_at_any_size(shown, tmp_path: Path) -> None:
    from qtpy.QtGui import QImage

    _, widget = shown
    out = tmp_path / "view.png"
    out.write_bytes(b"old")
    widget.save_png(out, (333, 111))
    image = QImage(str(out))
    assert (image.width(), image.height()) == (333, 111)
    assert [p.name for p in tmp_path.iterdir()] == ["view.png"]


def test_an_image_layer_is_thresholded_with_its_scale(make_napari_viewer, qtbot) -> None:
    from tricast._napari_widget import SurfaceWidget

    viewer = make_napari_viewer(show=True)
    z, y, x = np.mgrid[:24, :32, :32]
    # A gray ball, 2 units per voxel along z: round in the world.
    intensity = 100.0 - np.sqrt((x - 15.5) ** 2 + (y - 15.5) ** 2 + (2 * (z - 11.5)) ** 2)
    layer = viewer.add_image(intensity.astype(np.float32), scale=(2.0, 1.0, 1.0), name="gray")
    layer.contrast_limits = (80.0, 100.0)
    viewer.dims.ndisplay = 3
    widget = SurfaceWidget(viewer)
    qtbot.addWidget(widget)
    widget.layer_box.setCurrentText("gray")
    assert widget.threshold_spin.isEnabled() and not widget.labels_edit.isEnabled()
    assert widget.threshold_spin.value() == pytest.approx(90.0)  # the contrast limits' middle
    widget.backend_box.setCurrentText("cpu")
    widget.build()
    widget.wait(60)
    assert widget.error is None, widget.error
    assert widget.scene is not None
    lo, hi = widget.scene.bounds
    # Radius 10 (value > 90) in world units on every axis, z included thanks to the scale:
    # voxel centres 19 apart along x and y, 9 voxels of 2 along z.
    for a in range(3):
        assert hi[a] - lo[a] == pytest.approx(19.0, abs=1.1), (a, lo, hi)
    img = widget.frame((64, 64))
    assert (img[..., :3].max(axis=-1) > 60).mean() > 0.2
    # Its mesh layer comes from the scene's field, without preprocessing the layer again.
    stages: list[str] = []
    report = widget._report
    widget._report = lambda stage, done, total: (stages.append(stage), report(stage, done, total))
    widget.add_meshes()
    widget.wait(60)
    assert widget.error is None, widget.error
    assert set(stages) <= {"meshing"}, stages
    surface = widget.mesh_layers[0]
    assert np.array_equal(surface.data[0], widget.scene.mesh()["vertices"][:, ::-1])
    # Simplified on request, to at most the triangles asked for.
    full = len(surface.data[1])
    widget.simplify_spin.setValue(full // 4)
    widget.add_meshes()
    widget.wait(60)
    assert widget.error is None, widget.error
    assert full // 8 < len(widget.mesh_layers[0].data[1]) <= full // 4
    widget.simplify_spin.setValue(0)
    # A new threshold is another surface: preprocessed from the layer.
    widget.threshold_spin.setValue(95.0)
    widget.add_meshes()
    widget.wait(60)
    assert len(widget.mesh_layers[0].data[0]) < len(surface.data[0])


def test_paint_boxes_bound_what_changed() -> None:
    from tricast._napari_widget import paint_box

    class Masked:
        slice_key = (slice(2, 5), slice(None), slice(7, 9))

    legacy = ((np.array([1, 3]), np.array([4, 6]), np.array([0, 2])), np.zeros(2), 1)
    assert paint_box([Masked()], (10, 8, 12)) == (slice(2, 5), slice(0, 8), slice(7, 9))
    assert paint_box([legacy], (10, 8, 12)) == (slice(1, 4), slice(4, 7), slice(0, 3))
    assert paint_box([Masked(), legacy], (10, 8, 12)) == (
        slice(1, 5),
        slice(0, 8),
        slice(0, 9),
    )
    assert paint_box([], (10, 8, 12)) is None


def test_a_paint_stroke_updates_the_surface_without_a_rebuild(shown, qtbot) -> None:
    viewer, widget = shown
    layer = viewer.layers["two"]
    scene = widget.scene
    before = widget.frame((120, 100))
    # A 3-D brush of label 2 on the big label's far side, as a user paints it.
    layer.n_edit_dimensions = 3
    layer.brush_size = 9
    layer.paint((30, 12, 40), 2)
    qtbot.waitUntil(lambda: widget.status.text().startswith("painted"), timeout=30000)
    assert widget.error is None, widget.error
    assert widget.scene is scene  # updated, not built again
    after = widget.frame((120, 100))
    assert not np.array_equal(after, before)
    # The same as a scene made from the painted labels (the smooth field: within a few levels
    # where a window's values meet the kept ones).
    view = widget.current_view((120, 100))
    fresh = tricast.Scene(
        layer_volume(layer.data, layer.scale, layer.translate),
        labels="all",
        field="smooth",
        backend="cpu",
        colors={1: (1, 0, 0), 2: (0, 0, 1)},
    ).render(size=(120, 100), **view.render_args())[:, ::-1]
    d = np.abs(after[..., :3].astype(int) - fresh[..., :3].astype(int)).max(axis=-1)
    close = d <= 8
    assert close.mean() > 0.99, close.mean()  # measured: 99.8 %


def test_mesh_layers_one_per_label_in_napari_s_world(make_napari_viewer, qtbot) -> None:
    from napari.layers import Surface

    from tricast._napari_widget import SurfaceWidget
    from tricast.napari_view import label_colours

    viewer = make_napari_viewer(show=True)
    data = two_labels()
    layer = viewer.add_labels(data, scale=(2.0, 1.0, 1.0), translate=(5.0, 0.0, 0.0), name="two")
    widget = SurfaceWidget(viewer)
    qtbot.addWidget(widget)
    widget.add_meshes()
    widget.wait(60)
    assert widget.error is None, widget.error
    assert sorted(widget.mesh_layers) == [1, 2]
    assert [lay.name for lay in viewer.layers if isinstance(lay, Surface)] == [
        "two label 1",
        "two label 2",
    ]
    assert widget.scene is None  # meshing builds no scene
    colours = label_colours(layer, [1, 2])
    for value, surface in widget.mesh_layers.items():
        vertices, faces = surface.data[0], surface.data[1]
        # Closed: every edge is shared by two triangles.
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert (counts == 2).all(), value
        # In napari's world (z, y, x): the label's voxel centres scaled and translated, the
        # surface within a voxel of them.
        step = np.array([2.0, 1.0, 1.0])
        centres = np.argwhere(data == value) * step + np.array([5.0, 0.0, 0.0])
        assert (vertices.min(0) >= centres.min(0) - step).all(), value
        assert (vertices.max(0) <= centres.max(0) + step).all(), value
        # The enclosed volume is the voxels' (2 world units each) within 2 %, and positive:
        # the triangles turn counter-clockwise seen from outside in napari's axes too.
        v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
        enclosed = np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0
        assert enclosed == pytest.approx(2.0 * (data == value).sum(), rel=0.02), value
        np.testing.assert_allclose(surface.vertex_colors[:, :3], [colours[value]] * len(vertices))


def test_a_surface_layer_saves_as_the_mesh_it_was_made_from(
    make_napari_viewer, qtbot, tmp_path
) -> None:
    from tricast._napari_widget import SurfaceWidget

    viewer = make_napari_viewer(show=True)
    data = two_labels()
    viewer.add_labels(data, scale=(2.0, 1.0, 1.0), translate=(5.0, 0.0, 0.0), name="two")
    widget = SurfaceWidget(viewer)
    qtbot.addWidget(widget)
    widget.add_meshes()
    widget.wait(60)
    assert widget.error is None, widget.error
    surface = widget.mesh_layers[2]
    # Saved through napari's writer machinery, picking tricast's writer by extension.
    out = tmp_path / "label2.ply"
    assert surface.save(str(out), plugin="tricast") == [str(out)]
    raw = out.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    vertices = surface.data[0]
    assert f"element vertex {len(vertices)}".encode() in raw[:end]
    rows = np.frombuffer(raw, dtype="<f4", count=6 * len(vertices), offset=end).reshape(-1, 6)
    # The file is in world x, y, z: the label's own mesh, as tricast.label_meshes made it.
    meshes = tricast.label_meshes(layer_volume(data, (2.0, 1.0, 1.0), (5.0, 0.0, 0.0)))
    np.testing.assert_allclose(rows[:, :3], meshes[2]["vertices"], atol=1e-4)
    written = np.frombuffer(raw, dtype=np.uint8, offset=end + 24 * len(vertices)).reshape(-1, 13)
    np.testing.assert_array_equal(written[:, 1:].copy().view("<i4"), meshes[2]["faces"])
    # Normals from the triangles: close to the field's gradient normals, unit, outward.
    normals = rows[:, 3:].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    agree = (normals * meshes[2]["normals"]).sum(axis=1)
    assert np.median(agree) > 0.99 and (agree > 0.5).all()
    # STL and OBJ too; a rotated layer is refused with a one-line error.
    for ext in ("stl", "obj"):
        assert surface.save(str(tmp_path / f"label2.{ext}"), plugin="tricast")
    from tricast._napari_writer import surface_mesh

    with pytest.raises(ValueError, match="rotate"):
        surface_mesh(surface.data, {"rotate": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]})
