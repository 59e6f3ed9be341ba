"""Vicinity shading (A. J. Stewart, IEEE Visualization 2003) for numpy volumes.

``compute`` returns the light volume: for every voxel, the fraction of uniform "cloudy day" light
that reaches it past the occluders in its vicinity, as float32 in [0, 1].

Axis order. A C-ordered array is indexed ``volume[z, y, x]`` (numpy's usual order, and what
SimpleITK's ``GetArrayFromImage`` gives); a Fortran-ordered array ``volume[x, y, z]`` (what
nibabel's ``get_fdata`` gives). Either way x is the fastest axis in memory, and ``spacing`` is
always ``(sx, sy, sz)``, as SimpleITK's ``GetSpacing()`` and nibabel's ``header.get_zooms()`` give
it. Pass ``axes="zyx"`` or ``axes="xyz"`` to say which explicitly (any other array is copied).
The result has the input's shape and order.

Every numeric dtype is accepted: uint8/16/32, int8/16/32, float32 and float64 as they are; bool as
uint8; float16 as float32; int64/uint64 as float64 when every value converts exactly. NaN or
infinite samples are refused. Errors are ``ValueError`` (bad input or parameters),
``MemoryError`` (a run that would not fit), ``RuntimeError`` (no GPU, a GPU failure) and
``OSError`` (files), with the command line's messages.
"""

import re

import numpy as np

from . import _native

__all__ = ["compute", "compute_brick", "halo", "read", "write", "__version__"]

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


def _axes(array, axes):
    if axes is None:
        fortran = array.flags.f_contiguous and not array.flags.c_contiguous
        return "xyz" if fortran else "zyx"
    if axes not in ("zyx", "xyz"):
        raise ValueError(f"axes={axes!r}: expected 'zyx' or 'xyz'")
    return axes


def _flat(volume, axes):
    """(flat samples with x fastest, (nx, ny, nz), axes)."""
    array = np.asarray(volume)
    if array.ndim != 3:
        raise ValueError(f"a volume has 3 axes; this array has {array.ndim} (shape {array.shape})")
    axes = _axes(array, axes)
    zyx = array if axes == "zyx" else array.transpose(2, 1, 0)
    zyx = np.ascontiguousarray(_samples(zyx))
    nz, ny, nx = zyx.shape
    return zyx.reshape(-1), (nx, ny, nz), axes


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
    spacing=(1.0, 1.0, 1.0),
    radius=100,
    radius_mm=None,
    directions=642,
    occlusion="partial",
    step_heuristic=True,
    backend="auto",
    iso=None,
    progress=False,
    axes=None,
):
    """The light volume of ``volume`` (float32, the input's shape and order).

    ``radius`` is in voxel widths (the smallest spacing); ``radius_mm``, when given, is in the
    spacing's units instead. ``directions`` is an icosphere size (12, 42, 162, 642, 2562, 10242).
    ``occlusion`` is "partial" or "binary". ``backend`` is "auto" (a hardware GPU, else the CPU),
    "cpu" or "gpu". ``iso`` (a value or a list) computes only the voxels those isosurfaces can
    show; the others hold 1. The GIL is released while it runs.
    """
    flat, dims, axes = _flat(volume, axes)
    options = _options(radius, radius_mm, directions, occlusion, step_heuristic, backend, iso)
    light = _in_array_order(
        lambda: _native.compute(flat, dims, _spacing(spacing), options, bool(progress)), axes
    )
    return _shaped(light, dims, axes)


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
    axes="zyx",
):
    """The light of a brick's core, equal to the whole run's there.

    ``block`` is the brick grown by its ``halo`` (clipped to the array), ``offset`` the index of
    its first voxel in the whole array and ``whole`` the whole array's shape, ``core`` a tuple
    of slices (in ``block``'s indices) of the voxels wanted; all in ``axes`` order.
    """
    flat, dims, axes = _flat(block, axes)
    order = (2, 1, 0) if axes == "zyx" else (0, 1, 2)
    core = [core[a].indices(block.shape[a]) for a in range(3)]
    ranges = [[core[a][0], core[a][1] - 1] for a in order]
    options = _options(radius, radius_mm, directions, occlusion, step_heuristic, backend, iso)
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
    """(array, geometry) of a volume file or DICOM folder; geometry has spacing (sx, sy, sz),
    origin, axes (direction cosines of i, j, k) and space. ``frame`` (from 0) chooses the frame
    of a 4-D NIfTI, MetaImage or NRRD file; ``series`` the DICOM series of a folder that holds
    several (its SeriesInstanceUID, or the UID's start or end)."""
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int) or frame < 0):
        raise ValueError(f"read(frame=): {frame!r} is not a frame number (0, 1, …)")
    if series is not None and not isinstance(series, str):
        raise ValueError(f"read(series=): {series!r} is not a SeriesInstanceUID string")
    flat, dims, geometry = _native.read(str(path), frame, series)
    return _shaped(flat, dims, axes), geometry


def write(path, array, geometry=None, gzip=False, axes=None):
    """Writes ``array`` in the format the name of ``path`` gives (.nrrd, .nii, .nii.gz, .mha,
    .mhd), atomically; ``geometry`` as ``read`` returns it (or spacing only: {"spacing": ...})."""
    flat, dims, _ = _flat(array, axes)
    geometry = dict(geometry or {})
    _native.write(
        str(path),
        flat,
        dims,
        _spacing(geometry.get("spacing", (1.0, 1.0, 1.0))),
        tuple(float(x) for x in geometry.get("origin", (0.0, 0.0, 0.0))),
        [list(map(float, a)) for a in geometry.get("axes", np.eye(3))],
        geometry.get("space"),
        bool(gzip),
    )
