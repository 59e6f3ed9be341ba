"""The README's napari screenshot: headsq opened with the plugin, its light computed in the dock
widget, and the skin isosurface shown with vicinity shading beside the widget.

    xvfb-run -a -s "-screen 0 1600x1000x24" python python/examples/napari_screenshot.py OUT.png
"""

import pathlib
import sys

import napari
from qtpy.QtWidgets import QApplication

from vicinity import _napari

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main(out):
    viewer = napari.Viewer(show=True)
    viewer.window.resize(1400, 800)
    [layer] = viewer.open(str(ROOT / "data" / "headsq.nrrd"), plugin="vicinity")
    widget = _napari.Widget(viewer)
    viewer.window.add_dock_widget(widget, name="Vicinity shading")
    widget.image.value = layer
    widget.directions.value = 642
    widget.radius.value = 30
    widget.compute()
    while widget.surface is None:
        QApplication.processEvents()
        if widget.worker is None and widget.surface is None:
            sys.exit(f"no surface: {widget.status.value}")
    layer.visible = False
    widget.iso.value = 600.0
    viewer.dims.ndisplay = 3
    viewer.reset_view()
    viewer.scene.camera.angles = (-30, 0, 80)  # the face, upright, turned a little and from above
    for _ in range(20):
        QApplication.processEvents()
    viewer.screenshot(out, canvas_only=False, flash=False)
    print(f"{out}: {widget.status.value}")


if __name__ == "__main__":
    main(sys.argv[1])
