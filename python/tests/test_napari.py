"""The napari plugin (vicinity/_napari.py, manifest vicinity/napari.yaml): its manifest is
valid, the reader places layers as nibabel places the file, and the dock widget computes the
light volume off the GUI thread (cancellable), shows an isosurface shaded by the renderer's
lookup, re-meshes without recomputing, and puts the light volume's dark regions on screen.

napari's ``make_napari_viewer`` needs a display: run under ``xvfb-run`` (CI does); without
napari these tests are skipped, and CI fails if they are (tests/python.rs)."""

import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

napari = pytest.importorskip("napari")
pytest.importorskip("pytestqt")

import vicinity  # noqa: E402
from vicinity import _napari  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
HEADSQ = ROOT / "data" / "headsq.nrrd"
STROKE = ROOT / "data" / "stroke-t1.nii.gz"
SHOTS = pathlib.Path(os.environ.get("VICINITY_SCREENSHOTS", ROOT / "target" / "test-artifacts"))


def test_the_manifest_is_valid():
    npe2 = shutil.which("npe2", path=os.path.dirname(sys.executable)) or "npe2"
    done = subprocess.run([npe2, "validate", "vicinity"], capture_output=True, text=True)
    assert done.returncode == 0 and "valid" in done.stdout, done.stdout + done.stderr


def test_the_reader_takes_what_vicinity_reads_and_nothing_else(tmp_path):
    for path in [HEADSQ, STROKE, str(HEADSQ), [str(HEADSQ)], ROOT / "data" / "dicom-head-phantom"]:
        assert _napari.get_reader(path) is _napari.read_layers, path
    (tmp_path / "notes.txt").write_text("not a volume")
    assert _napari.get_reader(tmp_path / "notes.txt") is None
    assert _napari.get_reader(tmp_path) is None  # a folder without DICOM files
    assert _napari.get_reader([str(HEADSQ), str(STROKE)]) is None


def test_the_reader_places_layers_where_nibabel_places_the_file():
    """headsq (axis-aligned): scale and translate; stroke-t1 (an oblique NIfTI): an affine that
    maps each [k, j, i] index where nibabel's affine maps (i, j, k), in the file's RAS frame."""
    nib = pytest.importorskip("nibabel")
    [(data, meta, kind)] = _napari.read_layers(HEADSQ)
    volume, geometry = vicinity.read(HEADSQ)
    assert kind == "image" and np.array_equal(data, volume)
    assert meta["scale"] == (1.5, 3.2, 3.2) and meta["translate"] == (0.0, 0.0, 0.0)

    [(data, meta, _)] = _napari.read_layers(STROKE)
    A = nib.load(STROKE).affine
    assert data.shape == nib.load(STROKE).shape[::-1]
    rng = np.random.default_rng(3)
    for ijk in [(0, 0, 0), (123, 159, 139), *rng.integers(0, 120, (5, 3))]:
        world_xyz = A @ [*ijk, 1.0]
        ours_zyx = meta["affine"] @ [ijk[2], ijk[1], ijk[0], 1.0]
        assert np.allclose(ours_zyx[:3][::-1], world_xyz[:3], atol=1e-3), ijk


def test_the_viewer_opens_a_file_with_the_plugin(make_napari_viewer):
    viewer = make_napari_viewer()
    layers = viewer.open(str(HEADSQ), plugin="vicinity")
    assert len(layers) == 1 and layers[0].data.shape == (93, 64, 64)
    assert tuple(layers[0].scale) == (1.5, 3.2, 3.2)


def test_the_widget_takes_the_selected_image_layer(make_napari_viewer):
    viewer = make_napari_viewer()
    first = viewer.add_image(np.zeros((4, 5, 6), np.float32), name="first")
    second = viewer.add_image(np.ones((4, 5, 6), np.float32), name="second")
    viewer.add_points([[1, 1, 1]], name="points")  # not an image: never offered
    widget = _napari.Widget(viewer)
    assert list(widget.image.choices) == [first, second]
    viewer.layers.selection.active = first
    assert widget.image.value is first
    viewer.layers.selection.active = second
    assert widget.image.value is second


def _widget(viewer, layer, **settings):
    widget = _napari.Widget(viewer)
    viewer.window.add_dock_widget(widget)
    widget.image.value = layer
    widget.backend.value = "cpu"
    for name, value in settings.items():
        getattr(widget, name).value = value
    return widget


def test_the_widget_computes_the_light_and_shades_the_isosurface_by_it(make_napari_viewer, qtbot):
    viewer = make_napari_viewer()
    [layer] = viewer.open(str(HEADSQ), plugin="vicinity")
    widget = _widget(viewer, layer, radius=10, directions=42)
    ticks = []
    from qtpy.QtCore import QTimer

    # The GUI thread keeps running while the light is computed on the worker thread.
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(widget.worker is not None))
    timer.start(5)
    widget.compute()
    qtbot.waitUntil(lambda: widget.surface is not None, timeout=120_000)
    timer.stop()
    assert any(ticks), "the event loop ran while the light was being computed"

    volume, geometry = vicinity.read(HEADSQ)
    want = vicinity.compute(volume, geometry=geometry, radius=10, directions=42, backend="cpu")
    _, _, light, _ = widget.light
    assert np.array_equal(light.view(np.uint32), want.view(np.uint32))
    assert widget.bar.value == widget.bar.max == 21

    # The surface: marching cubes at the slider's value, each vertex's Ẽ the renderer's lookup.
    surface = widget.surface
    vertices, faces, values = surface.data
    iso = widget.iso.value
    lit = vicinity.light_at(volume, want, iso, vertices, geometry=geometry)
    assert np.array_equal(values, lit) and surface.shading == "smooth"
    assert tuple(surface.scale) == tuple(layer.scale)
    assert 0 < values.min() < 0.5 < values.max() <= 1

    widget.shading.value = "Ẽ alone"
    assert surface.shading == "none" and np.array_equal(surface.data[2], lit)
    widget.shading.value = "Phong"
    assert surface.shading == "smooth" and np.all(surface.data[2] == 1)
    widget.shading.value = "vicinity"

    # Another isovalue: a new mesh, the same light (not recomputed).
    widget.iso.value = iso + 0.25 * (widget.iso.max - iso)
    moved, _, moved_values = surface.data
    assert moved.shape != vertices.shape
    assert widget.computations == 1
    assert np.array_equal(
        moved_values, vicinity.light_at(volume, want, widget.iso.value, moved, geometry=geometry)
    )


def test_cancel_stops_the_computation_at_its_next_sweep(make_napari_viewer, qtbot):
    viewer = make_napari_viewer()
    rng = np.random.default_rng(5)
    layer = viewer.add_image(rng.random((80, 96, 96)).astype(np.float32), name="noise")
    widget = _widget(viewer, layer, radius=30, directions=642)
    widget.compute()
    qtbot.waitUntil(lambda: widget._progress[0] >= 1, timeout=60_000)
    widget.cancel_button.clicked()
    qtbot.waitUntil(lambda: widget.worker is None, timeout=60_000)
    done, total = widget._progress
    assert widget.status.value == "cancelled" and widget.light is None and widget.surface is None
    assert total == 321 and done < total
    assert widget.compute_button.enabled and not widget.cancel_button.enabled


def _pitted_cube():
    """A 48³ volume: a cube of 1000 over [8, 40)³ with a 6 × 6 pit 12 deep in the middle of each
    z face. The pit's floor sees little of the sky; the faces around it most of their half."""
    volume = np.zeros((48, 48, 48), np.float32)
    volume[8:40, 8:40, 8:40] = 1000
    volume[28:40, 21:27, 21:27] = 0
    volume[8:20, 21:27, 21:27] = 0
    return volume


def test_a_screenshot_shows_the_light_volumes_dark_regions(make_napari_viewer, qtbot):
    """Seen from a z face, unlit (Ẽ alone, gray from 0 to 1), the pit's floor is as dark on
    screen as Ẽ there and the face around it as bright as Ẽ there: each pixel within the range
    of the Ẽ of the vertices around the point it shows (napari interpolates over triangles)."""
    viewer = make_napari_viewer(show=True)
    volume = _pitted_cube()
    layer = viewer.add_image(volume, name="pitted")
    widget = _widget(viewer, layer, radius=16, directions=162)
    widget.compute()
    qtbot.waitUntil(lambda: widget.surface is not None, timeout=120_000)
    widget.iso.value = 500.0
    widget.shading.value = "Ẽ alone"
    viewer.layers["pitted"].visible = False
    viewer.dims.ndisplay = 3
    viewer.reset_view()
    view = np.asarray(viewer.camera.view_direction)
    assert np.allclose(np.abs(view), (1, 0, 0)), view  # looking along z, at a pitted face
    shot = viewer.screenshot(canvas_only=True, flash=False)
    SHOTS.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    Image.fromarray(shot).save(SHOTS / "napari-pitted-cube.png")
    gray = shot[..., :3].astype(float).mean(axis=2)
    h, w = gray.shape

    vertices, _, values = widget.surface.data
    face_z = 39.5 if view[0] < 0 else 8 - 0.5
    floor_z = 27.5 if view[0] < 0 else 20 - 0.5

    def around(points, z, radius):
        near = np.zeros(len(vertices), bool)
        for y, x in points:
            near |= (np.abs(vertices[:, 0] - z) < 0.25) & (
                np.hypot(vertices[:, 1] - y, vertices[:, 2] - x) < radius)
        assert near.any()
        return 255 * values[near].min() - 2, 255 * values[near].max() + 2

    # The pit's floor, at the centre of the view.
    lo, hi = around([(23.5, 23.5)], floor_z, 2.0)
    centre = gray[h // 2 - 2:h // 2 + 3, w // 2 - 2:w // 2 + 3]
    assert lo <= centre.min() and centre.max() <= hi, (centre, lo, hi)
    # The face 8 voxels off-centre along the screen's x: one of four points, by symmetry.
    zoom = viewer.camera.zoom
    off = [(23.5 + 8, 23.5), (23.5 - 8, 23.5), (23.5, 23.5 + 8), (23.5, 23.5 - 8)]
    lo_face, hi_face = around(off, face_z, 1.5)
    side = gray[h // 2, int(round(w / 2 + 8 * zoom))]
    assert lo_face <= side <= hi_face, (side, lo_face, hi_face)
    assert hi < lo_face, "the floor is darker than the face around it"
