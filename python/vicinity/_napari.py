"""The napari plugin (manifest: ``napari.yaml``): a reader for every format ``vicinity.read``
opens, and a dock widget that computes the light volume of an image layer and shows an
isosurface of it as a Surface layer shaded by Ẽ.

napari's volume rendering takes no second per-voxel field, but a Surface layer takes a value
per vertex: the isosurface is meshed by marching cubes (scikit-image, which napari depends on)
and each vertex gets Ẽ by the renderer's own lookup (``vicinity.light_at``, the Rust function
the ray caster uses), so the mesh shows the light ``vicinity render`` shows. Moving the
isovalue re-meshes; the light volume, which serves every isosurface, is not recomputed.

Shading (the paper's Fig. 2, with napari's own lighting for the Phong terms):

- "Ẽ alone": the vertex values, unlit (``shading="none"``), gray from 0 to 1;
- "Phong": a uniform surface under napari's lighting (``shading="smooth"``);
- "vicinity": Ẽ under napari's lighting, which modulates its ambient and diffuse terms.
"""

import os
import threading

import numpy as np
from magicgui.widgets import (ComboBox, Container, FloatSlider, FloatSpinBox, Label, ProgressBar,
                              PushButton, RadioButtons)
from napari.layers import Image
from qtpy.QtCore import QTimer

import vicinity

#: What the reader opens: the names ``vicinity.read`` reads (and DICOM folders).
PATTERNS = ("*.nrrd", "*.nhdr", "*.nii", "*.nii.gz", "*.hdr", "*.mha", "*.mhd")

SHADINGS = ("Ẽ alone", "Phong", "vicinity")


def _is_dicom_folder(path):
    """Whether ``path`` is a folder with a DICOM file among its first entries (a file with the
    DICM magic at byte 128)."""
    try:
        names = sorted(os.listdir(path))[:64]
    except OSError:
        return False
    for name in names:
        try:
            with open(os.path.join(path, name), "rb") as f:
                if f.read(132)[128:132] == b"DICM":
                    return True
        except OSError:
            continue
    return False


def get_reader(path):
    """napari's reader hook: a function reading ``path``, or None when it is not ours."""
    if isinstance(path, (list, tuple)):
        if len(path) != 1:
            return None
        path = path[0]
    path = str(path)
    name = path.lower()
    if os.path.isdir(path):
        return read_layers if _is_dicom_folder(path) else None
    if any(name.endswith(p[1:]) for p in PATTERNS):
        return read_layers
    return None


def layer_placement(geometry):
    """napari layer keywords placing a [z, y, x] array where ``geometry`` puts it: ``scale``
    and ``translate`` (napari's world axes are the array's, in world units), or an ``affine``
    when the grid's axes are rotated. The world frame stays the file's (LPS unless ``space``
    says otherwise)."""
    spacing = np.asarray(geometry["spacing"], dtype=float)
    origin = np.asarray(geometry["origin"], dtype=float)
    direction = np.asarray(geometry["direction"], dtype=float)
    if np.allclose(direction, np.eye(3)):
        return {"scale": tuple(spacing[::-1]), "translate": tuple(origin[::-1])}
    # world = origin + Σ_a index_a · spacing_a · direction[a], in napari's [z, y, x] order.
    affine = np.eye(4)
    for row, world_axis in enumerate((2, 1, 0)):
        for col, index_axis in enumerate((2, 1, 0)):
            affine[row, col] = direction[index_axis][world_axis] * spacing[index_axis]
        affine[row, 3] = origin[world_axis]
    return {"affine": affine}


def read_layers(path):
    """The volume at ``path`` as one napari image layer, placed by its geometry."""
    if isinstance(path, (list, tuple)):
        path = path[0]
    volume, geometry = vicinity.read(path, axes="zyx")
    meta = {
        "name": os.path.basename(os.path.normpath(str(path))),
        "metadata": {"vicinity_geometry": geometry},
        **layer_placement(geometry),
    }
    return [(volume, meta, "image")]


def _spacing_of(layer):
    """(sx, sy, sz) of an image layer: its file's, when the reader opened it, else its scale."""
    geometry = layer.metadata.get("vicinity_geometry")
    if geometry is not None:
        return tuple(geometry["spacing"])
    scale = np.asarray(layer.scale, dtype=float)[-3:]
    return tuple(scale[::-1])


class Cancelled(Exception):
    """Raised from the progress callback to stop a run the user cancelled."""


class Widget(Container):
    """The dock widget (npe2 gives it the viewer): choose an image layer, compute its light
    volume on a worker thread (progress in the widget, the GUI responsive, Cancel stopping it at
    its next sweep), then show the isosurface at the slider's value as a Surface layer shaded
    by Ẽ."""

    def __init__(self, napari_viewer):
        super().__init__()
        viewer = napari_viewer
        self.viewer = viewer
        self.light = None  # (layer, light volume [z, y, x], spacing)
        self.surface = None
        self.lit = None  # Ẽ at the surface's vertices
        self.computations = 0
        self.worker = None
        self._progress = (0, 1)
        self._cancel = threading.Event()

        self.image = ComboBox(
            label="image",
            choices=lambda _: [l for l in viewer.layers if isinstance(l, Image) and l.ndim == 3],
        )
        self.radius = FloatSpinBox(label="radius (voxels)", value=30, min=1, max=1000)
        self.directions = ComboBox(label="directions", choices=[42, 162, 642, 2562], value=162)
        self.backend = ComboBox(label="backend", choices=["auto", "cpu", "gpu"], value="auto")
        self.compute_button = PushButton(text="Compute light")
        self.cancel_button = PushButton(text="Cancel", enabled=False)
        self.bar = ProgressBar(label="sweeps", value=0, min=0, max=1)
        self.status = Label(value="")
        self.iso = FloatSlider(label="isovalue", min=0, max=1, value=0.5, enabled=False)
        self.shading = RadioButtons(label="shading", choices=SHADINGS, value="vicinity")
        self.extend([
            self.image, self.radius, self.directions, self.backend, self.compute_button,
            self.cancel_button, self.bar, self.status, self.iso, self.shading,
        ])

        self.compute_button.changed.connect(self.compute)
        self.cancel_button.changed.connect(self.cancel)
        self.iso.changed.connect(lambda _: self.show_surface())
        self.shading.changed.connect(lambda _: self.shade())
        for event in (viewer.layers.events.inserted, viewer.layers.events.removed):
            event.connect(lambda _: self.image.reset_choices())
        # The image chosen follows the layer selected in the layer list.
        viewer.layers.selection.events.active.connect(lambda _: self._follow_selection())
        self.image.reset_choices()
        self._follow_selection()

        # The worker reports progress into a plain variable; the GUI reads it on a timer, so
        # nothing crosses threads but a tuple.
        self.timer = QTimer()
        self.timer.setInterval(50)
        self.timer.timeout.connect(self._show_progress)

    def _follow_selection(self):
        active = self.viewer.layers.selection.active
        if active is not None and active in self.image.choices:
            self.image.value = active

    # -- the light volume ------------------------------------------------------------------

    def compute(self, *_):
        """Starts computing the chosen layer's light volume on a worker thread."""
        from napari.qt.threading import create_worker

        layer = self.image.value
        if layer is None or self.worker is not None:
            return
        volume = np.asarray(layer.data)
        spacing = _spacing_of(layer)
        kwargs = dict(spacing=spacing, axes="zyx", radius=float(self.radius.value),
                      directions=int(self.directions.value), backend=self.backend.value)
        self._cancel.clear()
        self._progress = (0, 1)

        def report(done, total):
            self._progress = (done, total)
            if self._cancel.is_set():
                raise Cancelled()

        def run():
            # A failure is a result to show in the widget, not an exception for the event loop
            # (superqt raises a returned exception too, so it comes back wrapped).
            try:
                return vicinity.compute(volume, progress=report, **kwargs), None
            except Exception as e:  # noqa: BLE001 (every failure is shown, then dropped)
                return None, e

        def returned(result):
            light, error = result
            if error is not None:
                self._failed(error)
            else:
                self._computed(layer, volume, light, spacing)

        # The engine is opened here, on the GUI thread: its one adapter probe changes the
        # environment for a moment (see vicinity._quiet_open), and a fallback warning shows as
        # napari's notification.
        vicinity._quiet_open(kwargs["backend"])
        self.worker = create_worker(run)
        self.worker.returned.connect(returned)
        self.worker.finished.connect(self._finished)
        self.compute_button.enabled = False
        self.cancel_button.enabled = True
        self.status.value = f"computing the light of {layer.name}…"
        self.timer.start()
        self.worker.start()

    def cancel(self, *_):
        """Stops the running computation at its next sweep."""
        self._cancel.set()

    def _show_progress(self):
        done, total = self._progress
        self.bar.max = total
        self.bar.value = done

    def _computed(self, layer, volume, light, spacing):
        self.computations += 1
        self.light = (layer, volume, light, spacing)
        lo, hi = float(volume.min()), float(volume.max())
        self.iso.min, self.iso.max = lo, hi
        self.iso.enabled = hi > lo
        self.status.value = f"light of {layer.name}: Ẽ in [{light.min():.3f}, {light.max():.3f}]"
        # A first isovalue between the 1st and 99th percentiles' midpoint: a visible surface.
        start = float(np.mean(np.percentile(volume, [1, 99])))
        if self.iso.value == start:
            self.show_surface()
        else:
            self.iso.value = start  # its changed event meshes

    def _failed(self, error):
        self.status.value = "cancelled" if isinstance(error, Cancelled) else f"failed: {error}"

    def _finished(self):
        self.timer.stop()
        self._show_progress()
        self.worker = None
        self.compute_button.enabled = True
        self.cancel_button.enabled = False

    # -- the surface -----------------------------------------------------------------------

    def mesh(self, iso):
        """(vertices [z, y, x] in index units, faces, Ẽ per vertex) of the isosurface ``iso``."""
        from skimage.measure import marching_cubes

        _, volume, light, spacing = self.light
        values = volume.astype(np.float32, copy=False)
        vertices, faces, _, _ = marching_cubes(values, level=iso)
        lit = vicinity.light_at(volume, light, iso, vertices, spacing=spacing, axes="zyx")
        return vertices, faces, lit

    def show_surface(self):
        """Meshes the isosurface at the slider's value (the light is not recomputed)."""
        if self.light is None:
            return
        layer = self.light[0]
        iso = float(self.iso.value)
        # The slider spans the volume's range (set once the light was computed).
        if not self.iso.min < iso < self.iso.max:
            return
        vertices, faces, self.lit = self.mesh(iso)
        data = (vertices, faces, self._values())
        if self.surface is None or self.surface not in self.viewer.layers:
            self.surface = self.viewer.add_surface(
                data, name=f"{layer.name} vicinity", colormap="gray", affine=layer.affine,
                scale=layer.scale, translate=layer.translate,
            )
        else:
            self.surface.data = data
        self._style()

    def _values(self):
        """The vertex values of the chosen shading: Ẽ, or 1 for the uniform Phong surface."""
        if self.shading.value == "Phong":
            return np.ones(len(self.lit), np.float32)
        return self.lit

    def _style(self):
        self.surface.contrast_limits = (0.0, 1.0)
        self.surface.shading = "none" if self.shading.value == "Ẽ alone" else "smooth"

    def shade(self):
        """Applies the chosen shading to the surface (its mesh as it is)."""
        if self.surface is None:
            return
        vertices, faces, _ = self.surface.data
        self.surface.data = (vertices, faces, self._values())
        self._style()
