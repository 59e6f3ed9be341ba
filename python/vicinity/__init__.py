"""Vicinity shading (A. J. Stewart, IEEE Visualization 2003) for numpy volumes.

``compute`` returns the light volume: for every voxel, the fraction of uniform "cloudy day" light
that reaches it past the occluders in its vicinity, as float32 in [0, 1].

What ``compute`` takes. The light depends on which array axis is x, y and z (the spacing is per
axis, and the direction set is not symmetric under swapping axes), and memory layout does not
say: a nibabel array after ``.copy()`` or a flip is C-ordered and still indexed [x, y, z]. So the
axis order is never guessed. Give ``compute`` one of

- an image that carries its geometry: a ``SimpleITK.Image``, an ``itk.Image`` or a nibabel
  spatial image (``nibabel.load(...)``); the light comes back as the same kind of image with the
  same geometry;
- an array with the geometry ``read`` returned with it (``geometry=``), which names its axes;
- an array with ``axes="zyx"`` (indexed ``volume[z, y, x]``: numpy's usual order and SimpleITK's
  ``GetArrayFromImage``) or ``axes="xyz"`` (``volume[x, y, z]``: nibabel's ``get_fdata``), and
  ``spacing`` as ``(sx, sy, sz)`` whatever the axes (as SimpleITK's ``GetSpacing()`` and nibabel's
  ``header.get_zooms()`` give it).

An array comes back as an array of the input's shape and axis order.

The geometry dict (``read`` returns it, ``write`` and ``compute`` take it):

- ``axes``: "zyx" or "xyz", the index order of the array it came with;
- ``spacing``: (sx, sy, sz), the distance between voxel centres along x, y, z (mm);
- ``origin``: the world position of voxel (0, 0, 0);
- ``direction``: three unit vectors, the world directions of increasing x, y and z index
  (``direction[0]`` is the x axis'; ITK's direction matrix has them as its columns);
- ``space``: the world frame, a NRRD space name. None or left out means
  left-posterior-superior (LPS), as DICOM and ITK use; an origin and direction taken from
  nibabel (RAS) need ``space="right-anterior-superior"``, or the image is written mirrored;
- ``codes``: {"qform": q, "sform": s}, the NIfTI codes of a NIfTI input (1 scanner, 2 aligned,
  3 Talairach, 4 MNI152, 5 template), written back to a NIfTI output; None: not from NIfTI
  (a NIfTI output then says scanner, 1 and 1).

Every numeric dtype is accepted: uint8/16/32, int8/16/32, float32 and float64 as they are; bool as
uint8; float16 as float32; int64/uint64 as float64 when every value converts exactly. NaN or
infinite samples are refused. Errors are ``ValueError`` (bad input or parameters),
``MemoryError`` (a run that would not fit), ``RuntimeError`` (no GPU, a GPU failure) and
``OSError`` (files), with the command line's messages. ``backend="auto"`` without a GPU computes
on the CPU and says so with a ``RuntimeWarning``.
"""

import os
import re
import sys
import warnings

import numpy as np

from . import _native

__all__ = ["compute", "compute_brick", "halo", "light_at", "read", "write", "__version__"]

__version__ = _native.__version__

_NATIVE = {np.dtype(t) for t in ("u1", "i1", "u2", "i2", "u4", "i4", "f4", "f8")}


def _options(radius, radius_mm, directions, occlusion, step_heuristic, backend, iso):
    if iso is not None:
        iso = [float(v) for v in np.atleast_1d(iso)]
    # bool("no") is True: only a real boolean says yes or no.
    if not isinstance(step_heuristic, (bool, np.bool_)):
        raise ValueError(f"step_heuristic={step_heuristic!r}: expected True or False")
    if isinstance(directions, (bool, np.bool_)) or int(directions) != directions or directions < 1:
        raise ValueError(
            f"directions={directions!r}: expected an icosphere size (12, 42, 162, 642, 2562, 10242)"
        )
    return {
        "radius": None if radius is None else float(radius),
        "radius_mm": None if radius_mm is None else float(radius_mm),
        "directions": int(directions),
        "occlusion": str(occlusion),
        "step_heuristic": bool(step_heuristic),
        "backend": str(backend),
        "iso": iso,
    }


def _samples(array):
    """The array with a sample type the engine reads, converting exactly or refusing."""
    if array.dtype in _NATIVE:
        return array
    # A big-endian array (as FITS and some DICOM tools give): the same values in native order.
    if not array.dtype.isnative and array.dtype.newbyteorder("=") in _NATIVE:
        return array.astype(array.dtype.newbyteorder("="))
    if array.dtype == np.bool_:
        return array.astype(np.uint8)
    if array.dtype == np.float16:
        return array.astype(np.float32)
    if array.dtype.kind in "iu":
        as_float = array.astype(np.float64)
        if not np.array_equal(as_float.astype(array.dtype), array):
            raise ValueError(
                f"{array.dtype} samples beyond 2**53 cannot be converted exactly; "
                "rescale them to a 32-bit type"
            )
        return as_float
    raise ValueError(
        f"unsupported sample type {array.dtype}: use an integer, float or bool array"
    )


def _axes(axes, call):
    if axes is None:
        raise ValueError(
            f"{call}(axes=) is needed for a bare array: say whether it is indexed "
            "volume[z, y, x] (axes='zyx': numpy's usual order, SimpleITK's GetArrayFromImage) or "
            "volume[x, y, z] (axes='xyz': nibabel's get_fdata); its memory layout does not tell "
            "(a copy or a flip of a nibabel array is C-ordered and still [x, y, z]). Or pass the "
            "SimpleITK or nibabel image itself, or the geometry read() returned with the array"
        )
    if axes not in ("zyx", "xyz"):
        raise ValueError(f"{call}(axes=): {axes!r}: expected 'zyx' or 'xyz'")
    return axes


def _flat(volume, axes, call):
    """(flat samples with x fastest, (nx, ny, nz), axes)."""
    array = np.asarray(volume)
    if array.ndim != 3:
        raise ValueError(f"a volume has 3 axes; this array has {array.ndim} (shape {array.shape})")
    axes = _axes(axes, call)
    zyx = array if axes == "zyx" else array.transpose(2, 1, 0)
    zyx = np.ascontiguousarray(_samples(zyx))
    nz, ny, nx = zyx.shape
    return zyx.reshape(-1), (nx, ny, nz), axes


def _itk_like(volume, kind, dimension, view, make):
    """An ITK image, from SimpleITK or ITK's own wrapping (the same API there): its [z, y, x]
    array view and spacing, and the light made an image of that kind with its information."""
    components = volume.GetNumberOfComponentsPerPixel()
    if dimension != 3 or components != 1:
        raise ValueError(
            f"a volume is a 3-D image of one component; this {kind} is {dimension}-D with "
            f"{components} components per pixel"
        )

    def wrap(light):
        image = make(light)
        image.CopyInformation(volume)
        return image

    return view(volume), tuple(volume.GetSpacing()), "zyx", wrap


def _image(volume):
    """(array, spacing, axes, wrap) of an image that carries its geometry (SimpleITK, ITK, nibabel),
    ``wrap`` making the light the same kind of image with the same geometry; None for anything
    else. Neither library is imported here: an image of one exists only once it was."""
    sitk = sys.modules.get("SimpleITK")
    if sitk is not None and isinstance(volume, sitk.Image):
        return _itk_like(volume, "SimpleITK.Image", volume.GetDimension(),
                         sitk.GetArrayViewFromImage, sitk.GetImageFromArray)
    itk = sys.modules.get("itk")
    if itk is not None and type(volume).__module__ == "itk.itkImagePython":
        return _itk_like(volume, "itk.Image", volume.GetImageDimension(),
                         itk.array_view_from_image, itk.image_from_array)
    nib = sys.modules.get("nibabel")
    if nib is not None and isinstance(volume, nib.spatialimages.SpatialImage):
        if len(volume.shape) != 3:
            raise ValueError(
                f"a volume has 3 axes; this nibabel image has shape {volume.shape} "
                "(take one frame: image.slicer[..., k])"
            )

        def to_nibabel(light):
            header = volume.header.copy()
            header.set_data_dtype(np.float32)
            if hasattr(header, "set_slope_inter"):
                header.set_slope_inter(None, None)  # the light is stored as it is
            return type(volume)(light, volume.affine, header)

        zooms = tuple(float(z) for z in volume.header.get_zooms()[:3])
        return np.asanyarray(volume.dataobj), zooms, "xyz", to_nibabel
    return None


def _source(volume, spacing, axes, geometry, call):
    """(array, spacing, axes, wrap) of what ``call`` was given: an image with its geometry, an
    array with ``read``'s geometry, or an array with ``axes=`` (and ``spacing=``)."""
    image = _image(volume)
    if image is not None:
        given = [n for n, v in (("spacing", spacing), ("axes", axes), ("geometry", geometry)) if v is not None]
        if given:
            raise ValueError(
                f"{call}({given[0]}=) with a {type(volume).__module__}.{type(volume).__name__}: "
                "the image carries its own geometry; leave it out"
            )
        return image
    if geometry is not None:
        if spacing is not None:
            raise ValueError(f"{call}(spacing=) and geometry=: the geometry has the spacing; give one")
        if "axes" not in geometry or geometry["axes"] not in ("zyx", "xyz"):
            raise ValueError(
                f"{call}(geometry=) does not name its axes ('zyx' or 'xyz' under \"axes\"; got "
                f"{geometry.get('axes')!r}): pass the geometry read() returned, or axes= and spacing="
            )
        if axes is not None and axes != geometry["axes"]:
            raise ValueError(
                f"{call}(axes={axes!r}) but the geometry says its array is {geometry['axes']!r}"
            )
        axes, spacing = geometry["axes"], geometry.get("spacing", (1.0, 1.0, 1.0))
    return volume, (1.0, 1.0, 1.0) if spacing is None else spacing, _axes(axes, call), None


_OPENED = set()  # the backends whose engine this process has opened


def _quiet_open(backend):
    """Opens the process's engine for ``backend`` without Mesa's noise, warning when ``auto``
    falls back to the CPU.

    Mesa's Vulkan drivers (lavapipe among them) connect to Wayland while listing adapters;
    without a session libwayland prints "error: XDG_RUNTIME_DIR is invalid or not set" twice,
    on runs that succeed. With no session to find (neither XDG_RUNTIME_DIR nor WAYLAND_DISPLAY
    set), an absolute WAYLAND_DISPLAY that does not exist makes the connection fail without a
    word: set for the one probe (the engine is opened once per process and backend; later calls
    leave the environment alone, as another thread may be reading it), then taken away again,
    so that nothing else (a Qt window, a child process) ever sees it."""
    probe = (
        backend not in _OPENED
        and "XDG_RUNTIME_DIR" not in os.environ
        and "WAYLAND_DISPLAY" not in os.environ
    )
    if probe:
        os.environ["WAYLAND_DISPLAY"] = "/nonexistent/vicinity-no-wayland-session"
    try:
        used, said = _native.engine(backend)
    finally:
        if probe:
            del os.environ["WAYLAND_DISPLAY"]
    _OPENED.add(backend)
    for words in said:
        warnings.warn(f"vicinity: {words}", RuntimeWarning, stacklevel=3)
    return used


class _Progress:
    """``progress=`` as the callable the run reports to after each sweep: the caller's own
    ``f(done, total)``; for True a ``tqdm.auto`` bar (a widget in Jupyter) when tqdm is
    installed, else a line on ``sys.stderr`` (which Jupyter shows in the cell); for False
    nothing."""

    def __init__(self, progress):
        self.bar = None
        if progress is None or progress is False:
            self.callback = None
        elif progress is True:
            self.callback = self._show
        elif callable(progress):
            self.callback = progress
        else:
            raise ValueError(f"progress={progress!r}: expected True, False or a callable f(done, total)")

    def _show(self, done, total):
        if self.bar is None:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                tqdm = None
            self.bar = tqdm(total=total, desc="vicinity", unit="sweep") if tqdm else False
        if self.bar is False:
            sys.stderr.write(f"\rvicinity: sweeps {done}/{total}" + ("\n" if done == total else ""))
            sys.stderr.flush()
        else:
            self.bar.update(done - self.bar.n)

    def __enter__(self):
        return self.callback

    def __exit__(self, *exc):
        if self.bar:
            self.bar.close()


_VOXEL = re.compile(r"at voxel \((\d+), (\d+), (\d+)\)")


def _in_array_order(call, axes):
    """Runs ``call``; a non-finite voxel its error names as (x, y, z) is named in the array's own
    index order instead (``volume[z, y, x] = [k, j, i]`` for a C-ordered array)."""
    try:
        return call()
    except ValueError as e:
        m = _VOXEL.search(str(e))
        if m is None:
            raise
        x, y, z = m.groups()
        where = f"volume[z, y, x] = [{z}, {y}, {x}]" if axes == "zyx" else f"volume[x, y, z] = [{x}, {y}, {z}]"
        raise ValueError(_VOXEL.sub(f"at {where}", str(e))) from None


def _shaped(flat, dims, axes):
    nx, ny, nz = dims
    zyx = flat.reshape(nz, ny, nx)
    return zyx if axes == "zyx" else zyx.transpose(2, 1, 0)


def _spacing(spacing):
    s = tuple(float(x) for x in spacing)
    if len(s) != 3:
        raise ValueError(f"spacing has three values (sx, sy, sz); got {spacing!r}")
    return s


def compute(
    volume,
    spacing=None,
    radius=100,
    radius_mm=None,
    directions=642,
    occlusion="partial",
    step_heuristic=True,
    backend="auto",
    iso=None,
    progress=False,
    axes=None,
    geometry=None,
):
    """The light volume of ``volume``: a ``SimpleITK.Image``, ``itk.Image`` or nibabel image for
    one (the same geometry), or a float32 array of the input's shape and axis order for an array, which needs
    ``axes=`` ("zyx" or "xyz") or ``geometry=`` (as ``read`` returns it) to say which axis is x.

    ``spacing`` is (sx, sy, sz), default 1 each. ``radius`` is in voxel widths (the smallest
    spacing); ``radius_mm``, when given, is in the spacing's units instead. ``directions`` is an
    icosphere size (12, 42, 162, 642, 2562, 10242). ``occlusion`` is "partial" or "binary".
    ``backend`` is "auto" (a hardware GPU, else the CPU with a ``RuntimeWarning``), "cpu" or
    "gpu". ``iso`` (a value or a list) computes only the voxels those isosurfaces can show; the
    others hold 1. ``progress`` is True (a tqdm bar when tqdm is installed, else a line on
    stderr) or a callable ``f(done, total)`` called after each sweep; an exception it raises,
    or Ctrl-C, stops the run at its next sweep and is raised. The GIL is released while it runs.
    """
    array, spacing, axes, wrap = _source(volume, spacing, axes, geometry, "compute")
    flat, dims, axes = _flat(array, axes, "compute")
    options = _options(radius, radius_mm, directions, occlusion, step_heuristic, backend, iso)
    _quiet_open(options["backend"])
    with _Progress(progress) as callback:
        light = _in_array_order(
            lambda: _native.compute(flat, dims, _spacing(spacing), options, callback), axes
        )
    light = _shaped(light, dims, axes)
    return light if wrap is None else wrap(light)


def light_at(volume, light, iso, points, spacing=None, axes=None, geometry=None):
    """Ẽ at ``points`` on the isosurface of ``iso`` of ``volume``, whose light volume is ``light``
    (as ``compute`` returned it), by the renderer's own lookup: trilinear over the corners of
    each point's cell that are at or above the isovalue, their weights renormalised (a corner
    below it measured its light against its own, lower value). ``points`` is N × 3, in the
    array's (fractional) index coordinates and axis order: what
    ``skimage.measure.marching_cubes(volume, iso)`` gives as vertices. The volume's axes and
    spacing are given as for ``compute``. Returns N float32 values."""
    array, spacing, axes, _ = _source(volume, spacing, axes, geometry, "light_at")
    flat, dims, axes = _flat(array, axes, "light_at")
    lit_image = _image(light)
    lit, _, _ = _flat(light if lit_image is None else lit_image[0], axes, "light_at")
    if lit.size != flat.size:
        raise ValueError(f"light_at: the light has {np.shape(light)} voxels but the volume {np.shape(array)}")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"light_at: points are N × 3, not {points.shape}")
    order = (2, 1, 0) if axes == "zyx" else (0, 1, 2)
    physical = points[:, order] * np.asarray(_spacing(spacing))
    return _native.light_at(flat, dims, _spacing(spacing), lit.astype(np.float32, copy=False), float(iso),
                            np.ascontiguousarray(physical, dtype=np.float32).reshape(-1))


def halo(spacing=(1.0, 1.0, 1.0), radius=100, radius_mm=None, axes="zyx"):
    """Voxels of halo a brick needs per array axis (in ``axes`` order) for these options."""
    hx, hy, hz = _native.halo(
        _spacing(spacing), _options(radius, radius_mm, 642, "partial", True, "cpu", None)
    )
    return (hz, hy, hx) if axes == "zyx" else (hx, hy, hz)


def _grown(lo, size, whole, kwargs):
    """The box (first and one-past-last index per [z, y, x] axis) a task reads to compute the
    chunk at ``lo`` of ``size`` in an array of shape ``whole``: the library's grown brick."""
    options = _options(**{k: v for k, v in kwargs.items() if k != "spacing"})
    core = [[lo[a], lo[a] + size[a] - 1] for a in (2, 1, 0)]
    grown = _native.grown(core, tuple(int(whole[a]) for a in (2, 1, 0)),
                          _spacing(kwargs["spacing"]), options)
    zyx = [grown[a] for a in (2, 1, 0)]
    return [g[0] for g in zyx], [g[1] + 1 for g in zyx]


def compute_brick(
    block,
    offset,
    whole,
    core,
    spacing=(1.0, 1.0, 1.0),
    radius=100,
    radius_mm=None,
    directions=642,
    occlusion="partial",
    step_heuristic=True,
    backend="auto",
    iso=None,
    axes=None,
):
    """The light of a brick's core, equal to the whole run's there.

    ``block`` is the brick grown by its ``halo`` (clipped to the array), ``offset`` the index of
    its first voxel in the whole array and ``whole`` the whole array's shape, ``core`` a tuple
    of slices (in ``block``'s indices) of the voxels wanted; all in ``axes`` order ("zyx" or
    "xyz", which must be given).
    """
    flat, dims, axes = _flat(block, axes, "compute_brick")
    order = (2, 1, 0) if axes == "zyx" else (0, 1, 2)
    core = [core[a].indices(block.shape[a]) for a in range(3)]
    ranges = [[core[a][0], core[a][1] - 1] for a in order]
    options = _options(radius, radius_mm, directions, occlusion, step_heuristic, backend, iso)
    _quiet_open(options["backend"])
    values = _in_array_order(
        lambda: _native.compute_brick(
            flat,
            dims,
            _spacing(spacing),
            tuple(int(offset[a]) for a in order),
            tuple(int(whole[a]) for a in order),
            ranges,
            options,
        ),
        axes,
    )
    size = tuple(r[1] + 1 - r[0] for r in ranges)
    return _shaped(values, size, axes)


def read(path, axes="zyx", frame=None, series=None):
    """(array, geometry) of a volume file or DICOM folder: the array indexed in ``axes`` order
    ("zyx": ``volume[z, y, x]``, or "xyz"), the geometry a dict (see the module's docs) whose
    ``axes`` says which. ``frame`` (from 0) chooses the frame of a 4-D NIfTI, MetaImage or NRRD
    file; ``series`` the DICOM series of a folder that holds several (its SeriesInstanceUID, or
    the UID's start or end)."""
    if axes not in ("zyx", "xyz"):
        raise ValueError(f"read(axes=): {axes!r}: expected 'zyx' or 'xyz'")
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int) or frame < 0):
        raise ValueError(f"read(frame=): {frame!r} is not a frame number (0, 1, …)")
    if series is not None and not isinstance(series, str):
        raise ValueError(f"read(series=): {series!r} is not a SeriesInstanceUID string")
    flat, dims, geometry = _native.read(str(path), frame, series)
    geometry["axes"] = axes
    return _shaped(flat, dims, axes), geometry


def write(path, array, geometry=None, gzip=False, axes=None):
    """Writes ``array`` in the format the name of ``path`` gives (.nrrd, .nii, .nii.gz, .mha,
    .mhd), atomically; ``geometry`` as ``read`` returns it, or a dict of some of its keys (left
    out: spacing 1, origin 0, the identity direction, LPS, no NIfTI codes). The array's axis
    order is the geometry's ``axes``, else ``axes=``."""
    geometry = dict(geometry or {})
    if "axes" in geometry and not isinstance(geometry["axes"], str):
        raise ValueError(
            "write(geometry=): 'axes' is the array's index order ('zyx' or 'xyz'); the world "
            "directions of the index axes are 'direction'"
        )
    order = geometry.get("axes")
    if axes is not None and order is not None and axes != order:
        raise ValueError(f"write(axes={axes!r}) but the geometry says its array is {order!r}")
    flat, dims, _ = _flat(array, axes or order, "write")
    codes = geometry.get("codes")
    if codes is not None:
        codes = (int(codes["qform"]), int(codes["sform"]))
    _native.write(
        str(path),
        flat,
        dims,
        _spacing(geometry.get("spacing", (1.0, 1.0, 1.0))),
        tuple(float(x) for x in geometry.get("origin", (0.0, 0.0, 0.0))),
        [list(map(float, a)) for a in geometry.get("direction", np.eye(3))],
        geometry.get("space"),
        codes,
        bool(gzip),
    )
