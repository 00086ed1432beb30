"""The napari dock widget: tricast's smooth surface of a Labels or Image layer, following napari's
3-D camera (see :mod:`tricast.napari_view` for the conversions).

The preprocessing runs on a Python thread (the library releases the GIL) and the widget polls it
with a Qt timer, so napari stays responsive and a build can be cancelled. Frames are drawn on the
GUI thread: ``coarse3`` while the camera moves, ``full`` once it has rested for ``REST_MS``.

A Labels layer's scene is editable: each paint stroke, fill or polygon (napari's ``paint``
event) brings the surface up to date within the bounding box of what changed (``Scene.
update_region``: the smooth field solved again near it), without building the scene again.
Undo and redo do not emit that event: build again after them.

"Add mesh layers" meshes the chosen layer's field on the same kind of thread and adds napari
Surface layers: one per label of a Labels layer (in the label's colour; labels that touch share
the vertices of their interface), one for an Image layer: from the scene shown when it was made
of the same data, field and threshold (no preprocessing), else from the layer's data; simplified
to the "mesh" box's count of triangles unless it says "all" (Image layers only).
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import numpy.typing as npt
from qtpy.QtCore import Qt, QTimer
from qtpy.QtGui import QImage, QPixmap
from qtpy.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QSizePolicy,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from . import CancelledError, Scene, label_meshes, mesh
from .napari_view import CameraView, camera_view, label_colours, layer_volume

if TYPE_CHECKING:
    import napari

#: How long the camera must rest before the full-quality frame (milliseconds).
REST_MS = 250
POLL_MS = 100


def paint_box(atoms: Any, shape: tuple[int, ...]) -> tuple[slice, ...] | None:
    """The bounding box (one slice per axis) of the voxels a napari ``paint`` event changed:
    its history atoms are masked edits with a ``slice_key`` or ``(indices, old, new)`` tuples
    of index arrays. ``None`` when nothing changed."""
    lo = [n for n in shape]
    hi = [0 for _ in shape]

    def grow(axis: int, start: int, stop: int) -> None:
        if stop > start:
            lo[axis] = min(lo[axis], start)
            hi[axis] = max(hi[axis], stop)

    for atom in atoms or []:
        key = getattr(atom, "slice_key", None)
        if key is not None:
            for axis, sl in enumerate(key):
                start, stop, _ = sl.indices(shape[axis])
                grow(axis, start, stop)
            continue
        indices = atom[0]
        for axis, idx in enumerate(indices):
            idx = np.asarray(idx)
            if idx.size:
                grow(axis, int(idx.min()), int(idx.max()) + 1)
    if any(stop <= start for start, stop in zip(lo, hi)):
        return None
    return tuple(slice(start, stop) for start, stop in zip(lo, hi))


def _rgba_pixmap(rgba: npt.NDArray[np.uint8]) -> QPixmap:
    h, w, _ = rgba.shape
    buffer = np.ascontiguousarray(rgba).tobytes()  # outlives the QImage, which borrows it
    image = QImage(buffer, w, h, 4 * w, QImage.Format.Format_RGBA8888)
    return QPixmap.fromImage(image.copy())


class SurfaceWidget(QWidget):
    """Smooth surface of the chosen layer, rendered by tricast from napari's camera."""

    def __init__(self, napari_viewer: napari.Viewer) -> None:
        super().__init__()
        self.viewer = napari_viewer
        self.scene: Scene | None = None
        self.last_image: npt.NDArray[np.uint8] | None = None
        self.error: str | None = None
        self._scene_layer: Any = None
        # The layer, its data and the (field, threshold) the scene was made of.
        self._scene_made: tuple[Any, Any, tuple[str, float | None]] | None = None
        # The layer the running job works on.
        self._job_layer: Any = None
        #: The Surface layers "Add mesh layers" made last, by label value (0: an Image layer).
        self.mesh_layers: dict[int, Any] = {}
        # The box of the paint strokes not yet applied to the scene.
        self._painted_box: tuple[slice, ...] | None = None
        self._job: threading.Thread | None = None
        self._job_result: dict[str, Any] = {}
        self._cancel = threading.Event()
        self._progress: tuple[str, int, int] = ("", 0, 0)

        self.layer_box = QComboBox()
        self.field_box = QComboBox()
        self.field_box.addItems(["smooth", "gray", "binary"])
        self.labels_edit = QLineEdit("all")
        self.labels_edit.setToolTip("Labels layers: 'all' or e.g. 3,17")
        self.threshold_spin = QDoubleSpinBox()
        self.threshold_spin.setRange(-1e12, 1e12)
        self.threshold_spin.setDecimals(4)
        self.threshold_spin.setToolTip("Image layers: inside is value > threshold")
        self.backend_box = QComboBox()
        self.backend_box.addItems(["gpu", "cpu"])
        self.normals_box = QComboBox()
        self.normals_box.addItems(["gradient", "image"])
        self.light_box = QComboBox()
        self.light_box.addItems(["headlight", "from above"])
        self.build_button = QPushButton("Show surface")
        self.mesh_button = QPushButton("Add mesh layers")
        self.mesh_button.setToolTip(
            "Surface layers of the field's zero set: one per label (labels that touch share "
            "their interface's vertices), one for an Image layer"
        )
        self.simplify_spin = QSpinBox()
        self.simplify_spin.setRange(0, 100_000_000)
        self.simplify_spin.setSingleStep(10_000)
        self.simplify_spin.setSpecialValueText("all")
        self.simplify_spin.setSuffix(" triangles")
        self.simplify_spin.setToolTip(
            "Image layers: simplify the mesh to at most this many triangles (meshoptimizer's "
            "edge collapses, at most 0.05 voxel off the surface); 'all' keeps every triangle. "
            "Meshes per label are not simplified: their shared interfaces would part"
        )
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.progress_bar = QProgressBar()
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.view = QLabel()
        self.view.setMinimumSize(200, 200)
        self.view.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.view.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.save_width = QSpinBox()
        self.save_height = QSpinBox()
        for spin, value in ((self.save_width, 1920), (self.save_height, 1080)):
            spin.setRange(1, 16384)
            spin.setValue(value)
        self.save_button = QPushButton("Save PNG…")

        form = QFormLayout()
        form.addRow("layer", self.layer_box)
        form.addRow("field", self.field_box)
        form.addRow("labels", self.labels_edit)
        form.addRow("threshold", self.threshold_spin)
        form.addRow("backend", self.backend_box)
        form.addRow("normals", self.normals_box)
        form.addRow("light", self.light_box)
        form.addRow("mesh", self.simplify_spin)
        buttons = QHBoxLayout()
        buttons.addWidget(self.build_button)
        buttons.addWidget(self.mesh_button)
        buttons.addWidget(self.cancel_button)
        save = QHBoxLayout()
        save.addWidget(self.save_width)
        save.addWidget(QLabel("x"))
        save.addWidget(self.save_height)
        save.addWidget(self.save_button)
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addWidget(self.progress_bar)
        layout.addWidget(self.status)
        layout.addWidget(self.view, stretch=1)
        layout.addLayout(save)

        self._rest_timer = QTimer(self)
        self._rest_timer.setSingleShot(True)
        self._rest_timer.timeout.connect(lambda: self.render_now(full=True))
        self._poll_timer = QTimer(self)
        self._poll_timer.timeout.connect(self._poll)

        self.build_button.clicked.connect(self.build)
        self.mesh_button.clicked.connect(self.add_meshes)
        self.cancel_button.clicked.connect(self._cancel.set)
        self.save_button.clicked.connect(self._ask_save)
        self.layer_box.currentIndexChanged.connect(self._layer_chosen)
        for box in (self.normals_box, self.light_box):
            box.currentIndexChanged.connect(lambda _: self.render_now(full=True))
        self.viewer.layers.events.inserted.connect(self._refresh_layers)
        self.viewer.layers.events.removed.connect(self._refresh_layers)
        self._camera().events.connect(self._camera_moved)
        self._refresh_layers()

    def _camera(self) -> Any:
        # napari 0.9 moved the camera to viewer.scene.camera; older releases have viewer.camera.
        scene = getattr(self.viewer, "scene", None)
        return (
            scene.camera if scene is not None and hasattr(scene, "camera") else self.viewer.camera
        )

    # Layers -------------------------------------------------------------------------------

    def _layers(self) -> list[Any]:
        from napari.layers import Image, Labels

        return [lay for lay in self.viewer.layers if isinstance(lay, (Labels, Image))]

    def _refresh_layers(self, *_: object) -> None:
        current = self.layer_box.currentText()
        self.layer_box.blockSignals(True)
        self.layer_box.clear()
        names = [lay.name for lay in self._layers()]
        self.layer_box.addItems(names)
        if current in names:
            self.layer_box.setCurrentText(current)
        self.layer_box.blockSignals(False)
        self._layer_chosen()

    def _layer(self) -> Any:
        name = self.layer_box.currentText()
        return next((lay for lay in self._layers() if lay.name == name), None)

    def _layer_chosen(self, *_: object) -> None:
        from napari.layers import Labels

        layer = self._layer()
        is_labels = isinstance(layer, Labels)
        self.labels_edit.setEnabled(is_labels)
        self.threshold_spin.setEnabled(layer is not None and not is_labels)
        self.simplify_spin.setEnabled(layer is not None and not is_labels)
        if layer is not None and not is_labels:
            lo, hi = (float(v) for v in layer.contrast_limits)
            self.threshold_spin.setValue((lo + hi) / 2)

    # Preprocessing --------------------------------------------------------------------------

    def _scene_args(self, layer: Any) -> dict[str, Any]:
        from napari.layers import Labels

        args: dict[str, Any] = {
            "field": self.field_box.currentText(),
            "backend": self.backend_box.currentText(),
        }
        if isinstance(layer, Labels):
            text = self.labels_edit.text().strip() or "all"
            if text.lower() == "all":
                wanted = [int(v) for v in np.unique(np.asarray(layer.data)) if v != 0]
                args["labels"] = "all"
            else:
                try:
                    wanted = [int(v) for v in text.split(",")]
                except ValueError:
                    raise ValueError(f"labels: expected 'all' or e.g. 3,17, not {text!r}") from None
                args["labels"] = wanted
            args["colors"] = label_colours(layer, wanted)
            args["editable"] = True  # paint strokes update the surface
        else:
            args["threshold"] = float(self.threshold_spin.value())
        return args

    def _prepared(self) -> tuple[Any, Any, dict[str, Any]] | None:
        """The chosen layer, its volume and the scene's arguments; ``None`` (with the reason in
        the status line) when there is nothing to do."""
        if self._job is not None:
            return None
        layer = self._layer()
        if layer is None:
            self._set_status("no Labels or Image layer to show")
            return None
        try:
            volume = layer_volume(layer.data, layer.scale, layer.translate)
            args = self._scene_args(layer)
        except ValueError as e:
            self._set_status(str(e), error=True)
            return None
        return layer, volume, args

    def _run(self, layer: Any, make: Callable[[], dict[str, Any]]) -> None:
        """Run ``make`` on a thread; its answer lands in ``_job_result`` for :meth:`_poll`."""
        self._cancel.clear()
        self._job_result = {}
        self._progress = ("starting", 0, 0)
        started = time.perf_counter()

        def work() -> None:
            try:
                self._job_result.update(make())
            except CancelledError:
                self._job_result["error"] = "cancelled"
            except (ValueError, OSError, MemoryError, RuntimeError) as e:
                self._job_result["error"] = str(e)
            self._job_result["seconds"] = time.perf_counter() - started

        self._job_layer = layer
        self._job = threading.Thread(target=work, name="tricast-job", daemon=True)
        self._job.start()
        self.build_button.setEnabled(False)
        self.mesh_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self._poll_timer.start(POLL_MS)

    def build(self) -> None:
        """Preprocess the chosen layer on a thread; the frame follows when it is ready."""
        prepared = self._prepared()
        if prepared is None:
            return
        layer, volume, args = prepared
        made = (layer, layer.data, (args["field"], args.get("threshold")))
        self._run(
            layer,
            lambda: {
                "scene": Scene(volume, progress=self._report, cancel=self._cancel, **args),
                "made": made,
            },
        )

    def add_meshes(self) -> None:
        """Mesh the chosen layer's field on a thread; Surface layers follow when they are ready
        (one per label of a Labels layer, in its colour; one for an Image layer)."""
        prepared = self._prepared()
        if prepared is None:
            return
        layer, volume, args = prepared
        field, labels = args["field"], args.get("labels")
        hooks: dict[str, Any] = {"progress": self._report, "cancel": self._cancel}
        if labels is None and self.simplify_spin.value() > 0:
            hooks["decimate"] = self.simplify_spin.value()

        made = self._scene_made
        scene = self.scene
        if (
            scene is not None
            and made is not None
            and made[0] is layer
            and made[1] is layer.data
            and made[2] == (field, args.get("threshold"))
        ):
            shown = scene  # the surface on screen: meshed from its field, not preprocessed again
        else:
            shown = None

        def make() -> dict[str, Any]:
            if labels is not None:
                meshes = label_meshes(volume, labels=labels, field=field, **hooks)
                return {"meshes": meshes, "colors": args["colors"]}
            if shown is not None:
                return {"meshes": {0: shown.mesh(**hooks)}}
            return {"meshes": {0: mesh(volume, field=field, threshold=args["threshold"], **hooks)}}

        self._run(layer, make)

    def _report(self, stage: str, done: int, total: int) -> None:
        self._progress = (stage, done, total)

    def wait(self, timeout: float = 60.0) -> None:
        """Block until the current build has finished (for scripts and tests)."""
        if self._job is not None:
            self._job.join(timeout)
        self._poll()

    def _poll(self) -> None:
        stage, done, total = self._progress
        self.progress_bar.setMaximum(max(total, 1))
        self.progress_bar.setValue(min(done, max(total, 1)))
        self.progress_bar.setFormat(f"{stage} %p%" if total else stage)
        if self._job is None or self._job.is_alive():
            return
        self._job = None
        self._poll_timer.stop()
        self.build_button.setEnabled(True)
        self.mesh_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        if "error" in self._job_result:
            self._set_status(self._job_result["error"], error=True)
            return
        if "meshes" in self._job_result:
            self._add_surfaces(self._job_layer, self._job_result)
            return
        self._scene_layer = self._job_layer
        self.scene = self._job_result["scene"]
        self._scene_made = self._job_result["made"]
        colormap = getattr(getattr(self._scene_layer, "events", None), "colormap", None)
        if colormap is not None and self.scene.colors:
            colormap.connect(self._recolour)
        paint = getattr(getattr(self._scene_layer, "events", None), "paint", None)
        if paint is not None:
            paint.connect(self._painted)
        self._set_status(
            f"{self.scene.field} field of {self._scene_layer.name} in "
            f"{self._job_result['seconds']:.1f} s on {self.scene.renderer}"
        )
        self.render_now(full=True)

    def _add_surfaces(self, layer: Any, result: dict[str, Any]) -> None:
        """napari Surface layers of ``result``'s meshes, in napari's world ``(z, y, x)``: the
        meshes are in the volume's world ``(x, y, z)``, which the layer's scale and translate
        made (:func:`layer_volume`). Reversing the axes mirrors the mesh, so each triangle's
        corners are reversed too: counter-clockwise seen from outside, as napari shades them."""
        colors: dict[int, tuple[float, float, float]] = result.get("colors", {})
        self.mesh_layers = {}
        triangles = 0
        for value, m in sorted(result["meshes"].items()):
            vertices = np.ascontiguousarray(m["vertices"][:, ::-1])
            rgb = colors.get(value, (0.85, 0.82, 0.75))
            name = f"{layer.name} label {value}" if colors else f"{layer.name} surface"
            self.mesh_layers[value] = self.viewer.add_surface(
                (vertices, np.ascontiguousarray(m["faces"][:, ::-1])),
                vertex_colors=np.tile([*rgb, 1.0], (len(vertices), 1)),
                shading="smooth",
                name=name,
            )
            triangles += len(m["faces"])
        self._set_status(
            f"{len(self.mesh_layers)} mesh layer(s) of {layer.name}, {triangles} triangles, in "
            f"{result['seconds']:.1f} s"
        )

    def _painted(self, event: Any) -> None:
        """A paint stroke on the Labels layer: its box is kept, and the surface brought up to
        date once napari has written the stroke (it emits the event just before)."""
        layer = self._scene_layer
        if self.scene is None or layer is None or event.source is not layer:
            return
        shape = tuple(np.shape(layer.data))
        box = paint_box(getattr(event, "value", None), shape)
        if box is None:
            return
        if self._painted_box is not None:
            box = tuple(
                slice(min(a.start, b.start), max(a.stop, b.stop))
                for a, b in zip(self._painted_box, box)
            )
        scheduled = self._painted_box is not None
        self._painted_box = box
        if not scheduled:
            QTimer.singleShot(0, self._apply_paint)

    def _apply_paint(self) -> None:
        box, self._painted_box = self._painted_box, None
        layer = self._scene_layer
        if box is None or self.scene is None or layer is None:
            return
        started = time.perf_counter()
        try:
            self.scene.update_region(tuple(s.start for s in box), np.asarray(layer.data[box]))
        except ValueError as e:
            self._set_status(str(e), error=True)
            return
        if self.scene.colors:
            # A label new to the scene takes the layer's colour.
            self.scene.set_colors(label_colours(layer, list(self.scene.colors)))
        self.render_now(full=True)
        self._set_status(f"painted: surface updated in {time.perf_counter() - started:.2f} s")

    def _recolour(self, *_: object) -> None:
        """The Labels layer's colours changed: recolour the surface (nothing is preprocessed)."""
        if self.scene is None or not self.scene.colors:
            return
        self.scene.set_colors(label_colours(self._scene_layer, list(self.scene.colors)))
        self.render_now(full=True)

    def _set_status(self, text: str, error: bool = False) -> None:
        self.error = text if error else None
        self.status.setText(text)
        self.status.setStyleSheet("color: #e06060" if error else "")

    # Frames ---------------------------------------------------------------------------------

    def current_view(self, size: tuple[int, int]) -> CameraView:
        """napari's camera now, as a tricast camera for an image of ``size`` (width, height)."""
        from napari.utils.camera_orientations import Handedness

        cam = self._camera()
        canvas = tuple(int(v) for v in self.viewer.canvas.size)
        return camera_view(
            cam.center[-3:],
            cam.view_direction,
            cam.up_direction,
            cam.zoom,
            cam.perspective,
            (canvas[0], canvas[1]),
            size,
            right_handed=cam.handedness == Handedness.RIGHT,
        )

    def _light(self, view: CameraView) -> tuple[float, float, float] | None:
        if self.light_box.currentText() == "headlight":
            return None
        back = np.subtract(view.eye, view.target)
        d = np.asarray(view.up) / np.linalg.norm(view.up) + 0.6 * back / np.linalg.norm(back)
        return (float(d[0]), float(d[1]), float(d[2]))

    def frame(self, size: tuple[int, int], full: bool = True) -> npt.NDArray[np.uint8]:
        """The surface from napari's current camera, ``size`` = (width, height)."""
        if self.scene is None:
            raise RuntimeError("no surface yet: press 'Show surface' (or call build())")
        view = self.current_view(size)
        rgba = self.scene.render(
            size=size,
            mode="full" if full else "coarse3",
            normals=self.normals_box.currentText(),
            light=self._light(view),
            **view.render_args(),
        )
        return rgba[:, ::-1] if view.mirror else rgba

    def render_now(self, full: bool = True) -> None:
        if self.scene is None:
            return
        size = (max(self.view.width(), 16), max(self.view.height(), 16))
        try:
            self.last_image = self.frame(size, full=full)
        except (ValueError, RuntimeError) as e:
            self._set_status(str(e), error=True)
            return
        self.view.setPixmap(_rgba_pixmap(self.last_image))

    def _camera_moved(self, *_: object) -> None:
        if self.scene is None:
            return
        self.render_now(full=False)
        self._rest_timer.start(REST_MS)

    # Saving ---------------------------------------------------------------------------------

    def save_png(self, path: str | os.PathLike[str], size: tuple[int, int]) -> None:
        """Write the current view at ``size`` (width, height) to a PNG, replacing it atomically."""
        rgba = self.frame(size, full=True)
        h, w, _ = rgba.shape
        buffer = np.ascontiguousarray(rgba).tobytes()
        image = QImage(buffer, w, h, 4 * w, QImage.Format.Format_RGBA8888)
        target = os.fspath(path)
        fd, tmp = tempfile.mkstemp(suffix=".png", dir=os.path.dirname(target) or ".")
        os.close(fd)
        try:
            if not image.save(tmp, "PNG"):
                raise OSError(f"{target}: cannot write the PNG")
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)

    def _ask_save(self) -> None:
        if self.scene is None:
            self._set_status("no surface to save yet", error=True)
            return
        path, _ = QFileDialog.getSaveFileName(self, "Save view", "tricast.png", "PNG (*.png)")
        if path:
            try:
                self.save_png(path, (self.save_width.value(), self.save_height.value()))
                self._set_status(f"wrote {path}")
            except OSError as e:
                self._set_status(str(e), error=True)
