"""The Python package: the same light volume as the command line, every dtype and memory order,
errors as exceptions (never a crash), and Dask (bricks and direction shards, on a LocalCluster
of two worker processes) equal to the in-memory run."""

import os
import re
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import vicinity
import vicinity.dask

ROOT = pathlib.Path(__file__).resolve().parents[2]
HEADSQ = ROOT / "data" / "headsq.nrrd"
CTHEAD = ROOT.parent / "shared" / "data" / "cthead.nrrd"
BINARY = pathlib.Path(os.environ.get("VICINITY_BIN", ROOT / "target" / "release" / "vicinity"))


def test_compute_equals_the_command_line_on_headsq(tmp_path):
    assert BINARY.exists(), f"{BINARY}: build it (cargo build --release) or set VICINITY_BIN"
    out = tmp_path / "light.nrrd"
    subprocess.run(
        [BINARY, "compute", HEADSQ, "-o", out, "--directions", "42", "--backend", "cpu", "-q"],
        check=True,
    )
    cli, geometry = vicinity.read(out)
    head, head_geometry = vicinity.read(HEADSQ)
    assert geometry["spacing"] == head_geometry["spacing"]
    light = vicinity.compute(head, geometry=head_geometry, directions=42, backend="cpu")
    assert light.dtype == np.float32 and light.shape == head.shape
    assert np.array_equal(light.view(np.uint32), cli.view(np.uint32))


def _volume(seed=1, shape=(14, 17, 19)):
    rng = np.random.default_rng(seed)
    z, y, x = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    blob = 200 * np.exp(-((x - 9) ** 2 + (y - 8) ** 2 + (z - 7) ** 2) / 30.0)
    return (blob + rng.integers(0, 20, shape)).astype(np.int32)


def test_every_dtype_gives_the_light_of_its_values():
    v = _volume()
    want = vicinity.compute(v, directions=12, backend="cpu", axes="zyx")
    for dtype in ["u1", "i1", "u2", "i2", "u4", "i4", "f4", "f8", "i8", "u8", "f2"]:
        cast = np.clip(v, 0, 120).astype(dtype)
        reference = vicinity.compute(np.clip(v, 0, 120).astype("f8"), directions=12, backend="cpu", axes="zyx")
        got = vicinity.compute(cast, directions=12, backend="cpu", axes="zyx")
        assert np.array_equal(got, reference), dtype
    assert want.shape == v.shape
    flags = v > 100
    assert np.array_equal(
        vicinity.compute(flags, directions=12, backend="cpu", axes="zyx"),
        vicinity.compute(flags.astype(np.uint8), directions=12, backend="cpu", axes="zyx"),
    )


def test_c_arrays_are_zyx_and_fortran_arrays_xyz():
    v = _volume()
    spacing = (0.5, 1.0, 2.0)
    c = vicinity.compute(v, spacing=spacing, directions=42, backend="cpu", axes="zyx")
    # The same voxels indexed [x, y, z] with x fastest in memory (nibabel's layout).
    f = np.asfortranarray(v.transpose(2, 1, 0))
    assert f.flags.f_contiguous and not f.flags.c_contiguous
    got = vicinity.compute(f, spacing=spacing, directions=42, backend="cpu", axes="xyz")
    assert got.shape == f.shape
    assert np.array_equal(got, c.transpose(2, 1, 0))
    # Explicit axes, and a strided view (copied).
    assert np.array_equal(
        vicinity.compute(np.ascontiguousarray(f), spacing=spacing, directions=42, backend="cpu", axes="xyz"),
        got,
    )
    view = v[:, ::2, :]
    assert np.array_equal(
        vicinity.compute(view, spacing=spacing, directions=42, backend="cpu", axes="zyx"),
        vicinity.compute(np.ascontiguousarray(view), spacing=spacing, directions=42, backend="cpu", axes="zyx"),
    )


@pytest.mark.parametrize(
    "volume, kwargs, words",
    [
        (np.zeros((4, 4)), {}, "3 axes"),
        (np.full((4, 4, 4), np.nan, dtype=np.float32), {}, "NaN"),
        (np.zeros((4, 4, 4), dtype=np.complex64), {}, "unsupported sample type"),
        (np.zeros((4, 4, 4)), {"directions": 13}, "icosphere"),
        (np.zeros((4, 4, 4)), {"radius": -1}, "radius"),
        (np.zeros((4, 4, 4)), {"occlusion": "heavy"}, "heavy"),
        (np.zeros((4, 4, 4)), {"spacing": (1, 0, 1)}, "spacing"),
        (np.array([[[2**60 + 1, 1]]], dtype=np.int64), {}, "exactly"),
    ],
)
def test_bad_input_raises_a_value_error(volume, kwargs, words):
    kwargs.setdefault("backend", "cpu")
    with pytest.raises(ValueError, match=words):
        vicinity.compute(volume, **kwargs, axes="zyx")


def test_a_bad_input_never_crashes_the_interpreter():
    # In a child interpreter, so that a crash would show as its exit code.
    code = (
        "import numpy as np, vicinity\n"
        "for v in [np.zeros((0, 3, 3)), np.zeros((1, 1, 1)), np.full((3, 3, 3), np.inf)]:\n"
        "    try: vicinity.compute(v, backend='cpu', directions=12, axes='zyx')\n"
        "    except ValueError as e: print('refused:', e)\n"
        "try: vicinity.read('/nonexistent.nrrd')\n"
        "except OSError as e: print('refused:', e)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("refused:") == 3, done.stdout


def test_read_and_write_round_trip(tmp_path):
    head, geometry = vicinity.read(HEADSQ)
    for name in ["h.nrrd", "h.nii.gz", "h.mha"]:
        vicinity.write(tmp_path / name, head, geometry)
        back, g = vicinity.read(tmp_path / name)
        assert np.array_equal(back, head) and back.dtype == head.dtype, name
        assert np.allclose(g["spacing"], geometry["spacing"]) and np.allclose(g["origin"], geometry["origin"])
    with pytest.raises(ValueError, match="unknown output format"):
        vicinity.write(tmp_path / "h.txt", head, geometry)


def test_read_chooses_a_frame_and_a_series_naming_its_parameters(tmp_path):
    """issue 30, item 2: a 4-D file or a two-series folder could not be read from Python, and
    the error named ReadOptions.frame, which Python does not have."""
    # A 4-D NRRD (frames the slowest axis): frame k of the [z, y, x] array is 10 k + index.
    frames = np.arange(3 * 24, dtype=np.uint8).reshape(3, 2, 3, 4)  # [t, z, y, x]
    path = tmp_path / "t.nrrd"
    head = b"NRRD0004\ntype: uint8\ndimension: 4\nsizes: 4 3 2 3\nencoding: raw\n\n"
    path.write_bytes(head + frames.tobytes())
    with pytest.raises(ValueError, match=re.escape("choose one with read(frame=) K (0 to 2)")):
        vicinity.read(path)
    for k in range(3):
        got, _ = vicinity.read(path, frame=k)
        assert np.array_equal(got, frames[k]), k
    with pytest.raises(ValueError, match=re.escape("read(frame=) 3: the file holds 3 frames")):
        vicinity.read(path, frame=3)
    with pytest.raises(ValueError, match=re.escape("read(frame=)")):
        vicinity.read(path, frame=-1)
    # Two DICOM series of two slices each: the phantom's last two slices given another
    # SeriesInstanceUID.
    phantom = ROOT / "data" / "dicom-head-phantom"
    folder = tmp_path / "two"
    folder.mkdir()
    for name in ["I470", "I480", "I490", "I500"]:
        b = (phantom / name).read_bytes()
        if name in ("I490", "I500"):
            b = b.replace(b"23067202722091553970", b"23067202722091553971")
        (folder / name).write_bytes(b)
    with pytest.raises(ValueError, match=re.escape("choose one with read(series=) UID")):
        vicinity.read(folder)
    three, g = vicinity.read(folder, series="91553970")
    assert three.shape == (2, 512, 512) and np.allclose(g["spacing"], (0.451171875, 0.451171875, 1.0))
    other, _ = vicinity.read(folder, series="91553971")
    assert other.shape == (2, 512, 512)
    with pytest.raises(ValueError, match="no series 1.2.3"):
        vicinity.read(folder, series="1.2.3")


def test_written_files_take_the_mode_the_umask_gives(tmp_path):
    # In a child interpreter: the umask is the process's, and pytest's own must stay as it is.
    code = (
        "import os, stat, sys, vicinity\n"
        "head, geometry = vicinity.read(sys.argv[1])\n"
        "for mask in (0o022, 0o077, 0o002):\n"
        "    os.umask(mask)\n"
        "    for name in ['h.nrrd', 'h.mhd', 'h.raw']:\n"
        "        if name != 'h.raw':\n"
        "            vicinity.write(os.path.join(sys.argv[2], name), head, geometry)\n"
        "        mode = stat.S_IMODE(os.stat(os.path.join(sys.argv[2], name)).st_mode)\n"
        "        print(name, oct(mask), oct(mode), mode == 0o666 & ~mask)\n"
        "    for name in ['h.nrrd', 'h.mhd', 'h.raw']:\n"
        "        os.remove(os.path.join(sys.argv[2], name))\n"
    )
    done = subprocess.run([sys.executable, "-c", code, str(HEADSQ), str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("True") == 9, done.stdout


def _ct():
    """cthead from ../shared when present (256 × 256 × 113), else a volume of its size."""
    if CTHEAD.exists():
        volume, geometry = vicinity.read(CTHEAD)
        return volume, tuple(geometry["spacing"])
    return _volume(shape=(113, 256, 256)), (1.0, 1.0, 2.0)


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as c:
        with distributed.Client(c) as client:
            yield client


def test_dask_bricks_on_a_local_cluster_equal_the_in_memory_run(cluster):
    da = pytest.importorskip("dask.array")
    volume, spacing = _ct()
    kwargs = dict(spacing=spacing, radius=30, directions=42, backend="cpu")
    want = vicinity.compute(volume, **kwargs, axes="zyx")
    # Chunks smaller than the halo along y and x, and uneven.
    lazy = da.from_array(volume, chunks=(60, 100, 90))
    light = vicinity.dask.compute(lazy, **kwargs, axes="zyx")
    assert light.chunks == lazy.chunks
    got = light.compute()
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_dask_direction_shards_equal_the_in_memory_run(cluster):
    da = pytest.importorskip("dask.array")
    volume = _volume(shape=(30, 40, 50))
    kwargs = dict(spacing=(1.0, 1.0, 1.5), radius=20, directions=162, backend="cpu")
    want = vicinity.compute(volume, **kwargs, axes="zyx")
    got = vicinity.dask.compute(da.from_array(volume), shards=5, **kwargs, axes="zyx").compute()
    assert np.abs(got - want).max() <= 1e-6


def test_the_zarr_example_runs(tmp_path):
    zarr = pytest.importorskip("zarr")
    volume = _volume(shape=(24, 30, 36)).astype(np.int16)
    source = tmp_path / "in.zarr"
    z = zarr.open_array(str(source), mode="w", shape=volume.shape, chunks=(12, 15, 18), dtype="i2")
    z[:] = volume
    example = ROOT / "python" / "examples" / "zarr_light.py"
    out = tmp_path / "out.zarr"
    done = subprocess.run(
        [sys.executable, example, source, out, "--radius", "8", "--directions", "42", "--workers", "2"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    got = zarr.open_array(str(out), mode="r")[:]
    want = vicinity.compute(volume, radius=8, directions=42, backend="cpu", axes="zyx")
    assert np.array_equal(got, want)


def test_the_gil_is_released_while_computing():
    # Another Python thread keeps running during the call: with the GIL held it could not run
    # at all until the call returned.
    import threading

    volume = _volume(shape=(48, 64, 64))
    ticks, done = [0], threading.Event()

    def spin():
        while not done.is_set():
            ticks[0] += 1
            done.wait(0.001)

    thread = threading.Thread(target=spin)
    thread.start()
    vicinity.compute(volume, directions=162, backend="cpu", axes="zyx")
    during = ticks[0]
    done.set()
    thread.join()
    assert during > 5, f"the other thread ran {during} times during compute"


def test_an_interrupt_cancels_compute_at_its_next_sweep():
    # Ctrl-C (here simulated from another thread once the call is running) stops the run at its
    # next sweep and raises KeyboardInterrupt: progress ends short of the last sweep.
    # Without the cancel, the call would run all 321 sweeps and the interrupt would come after.
    import _thread
    import signal
    import threading

    volume = _volume(shape=(80, 128, 128))  # all 321 sweeps: about 4 s on a 2-core VM
    # Python's own Ctrl-C handler, as an interactive session has it (a process started in the
    # background inherits SIGINT ignored, and then an interrupt does nothing at all).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, _thread.interrupt_main)
    timer.start()
    heard = []
    try:
        with pytest.raises(KeyboardInterrupt):
            vicinity.compute(volume, directions=642, backend="cpu", axes="zyx",
                             progress=lambda done, total: heard.append((done, total)))
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert heard, "the run had started: some sweeps were reported"
    done, total = heard[-1]
    assert total == 321 and done < total, heard[-1]
    # The module still works after an interrupt.
    light = vicinity.compute(_volume(), directions=12, backend="cpu", axes="zyx")
    assert light.shape == _volume().shape


def test_dask_chunks_read_the_librarys_grown_box():
    # The box a chunk's task reads is the library's (Brick::around): the chunk grown by the
    # halo r / spacing per axis, clipped to the array.
    kwargs = dict(spacing=(0.5, 1.0, 2.0), radius=4, radius_mm=None, directions=42,
                  occlusion="partial", step_heuristic=True, backend="cpu", iso=None)
    hz, hy, hx = vicinity.halo((0.5, 1.0, 2.0), 4, axes="zyx")
    assert (hz, hy, hx) == (1, 2, 4)  # r = 4 smallest-spacing widths = 2 mm: 2/2, 2/1, 2/0.5
    lo, hi = vicinity._grown([3, 0, 10], [5, 6, 7], (20, 6, 19), kwargs)
    assert lo == [2, 0, 6] and hi == [9, 6, 19]
    with pytest.raises(ValueError, match="not a box"):
        vicinity._grown([3, 0, 10], [5, 6, 17], (20, 6, 19), kwargs)


def test_dask_chunks_smaller_than_the_halo_are_rechunked_first():
    # Chunks of 1 voxel with a halo of 3: the tasks would each read 7³ voxels for one. The
    # array is rechunked to chunks of at least the halo, and the light is still exact.
    import dask.array as da

    volume = _volume(seed=4, shape=(20, 17, 23))
    lazy = da.from_array(volume, chunks=1)
    light = vicinity.dask.compute(lazy, radius=3, directions=12, backend="cpu", axes="zyx")
    assert all(min(c[:-1] or c) >= 3 for c in light.chunks), light.chunks
    want = vicinity.compute(volume, radius=3, directions=12, backend="cpu", axes="zyx")
    got = light.compute(scheduler="threads")
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


@pytest.mark.parametrize("whole", [(2**28, 16, 16), (2**62, 16, 16), (2**40, 2**40, 2**40)])
def test_compute_brick_refuses_a_whole_grid_beyond_the_limits(whole):
    # A (2**28, 16, 16) grid took minutes and tens of GB building its line tables; a larger
    # one panicked across the FFI (PanicException, which `except Exception` misses).
    block = np.zeros((4, 4, 4), np.float32)
    with pytest.raises(ValueError, match="whole grid"):
        vicinity.compute_brick(block, (0, 0, 0), whole, (slice(0, 4),) * 3,
                               directions=12, backend="cpu", radius=2, axes="zyx")


@pytest.mark.parametrize("kwargs, words", [
    (dict(step_heuristic="no"), "step_heuristic='no'"),
    (dict(directions=-12), "directions=-12"),
    (dict(directions=12.5), "directions=12.5"),
])
def test_options_of_the_wrong_kind_raise_a_value_error(kwargs, words):
    # "no" was taken as True, and a negative direction count raised OverflowError.
    with pytest.raises(ValueError, match=re.escape(words)):
        vicinity.compute(_volume(), backend="cpu", **kwargs, axes="zyx")


@pytest.mark.parametrize("dtype", [">f4", ">f8", ">i2", ">u2"])
def test_big_endian_arrays_give_the_light_of_their_values(dtype):
    # A big-endian float array was refused as "not a float array".
    volume = _volume(seed=6)
    native = volume.astype(np.dtype(dtype).newbyteorder("="))
    want = vicinity.compute(native, radius=4, directions=12, backend="cpu", axes="zyx")
    got = vicinity.compute(native.astype(dtype), radius=4, directions=12, backend="cpu", axes="zyx")
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_the_version_is_the_packages():
    import importlib.metadata

    assert vicinity.__version__ == importlib.metadata.version("vicinity")


@pytest.mark.parametrize("module", ["vicinity", "vicinity.dask"])
def test_the_type_stubs_match_the_code(module):
    """Every public function of the stub has the code's parameters, in order, with its defaults
    (a stub that drifted would mislead every editor); the package ships py.typed."""
    import ast
    import importlib
    import inspect

    mod = importlib.import_module(module)
    stub_path = pathlib.Path(mod.__file__).with_suffix(".pyi")
    assert (pathlib.Path(vicinity.__file__).parent / "py.typed").exists()
    stub = ast.parse(stub_path.read_text())
    stubbed = [f for f in stub.body if isinstance(f, ast.FunctionDef)]  # overloads too
    public = {n for n, f in vars(mod).items()
              if inspect.isfunction(f) and not n.startswith("_") and f.__module__ == mod.__name__}
    assert {f.name for f in stubbed} == public, (sorted(f.name for f in stubbed), sorted(public))
    for f in stubbed:
        name = f.name
        params = inspect.signature(getattr(mod, name)).parameters
        args = f.args.args
        assert [a.arg for a in args] == list(params), name
        defaults = [ast.literal_eval(d) for d in f.args.defaults]
        code_defaults = [p.default for p in params.values() if p.default is not inspect.Parameter.empty]
        assert defaults == code_defaults, (name, defaults, code_defaults)


def test_a_non_finite_voxel_is_named_in_the_arrays_own_index_order():
    """issue 30, item 4: the error gave (x, y, z) to a user who indexes [z, y, x]."""
    c = np.zeros((4, 5, 6), dtype=np.float32)  # [z, y, x]
    c[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match=re.escape("non-finite value NaN at volume[z, y, x] = [1, 2, 3]")):
        vicinity.compute(c, directions=12, radius=2, backend="cpu", axes="zyx")
    f = np.asfortranarray(np.zeros((6, 5, 4), dtype=np.float32))  # [x, y, z]
    f[3, 2, 1] = np.inf
    with pytest.raises(ValueError, match=re.escape("non-finite value inf at volume[x, y, z] = [3, 2, 1]")):
        vicinity.compute(f, directions=12, radius=2, backend="cpu", axes="xyz")


def _cli_light(tmp_path, source, name):
    """The command line's light of the file ``source`` (12 directions, the CPU), as a file."""
    out = tmp_path / name
    subprocess.run([BINARY, "compute", source, "-o", out, "--directions", "12", "--backend", "cpu",
                    "-q"], check=True)
    return out


def test_a_bare_array_needs_its_axes_and_a_flipped_nibabel_array_is_still_xyz(tmp_path):
    """issue 30, item 1: a nibabel array after .copy(), np.ascontiguousarray or a flip is still
    [x, y, z] but was taken as [z, y, x]: same shape, wrong light, no word said."""
    nib = pytest.importorskip("nibabel")
    head, geometry = vicinity.read(HEADSQ)  # spacing (3.2, 3.2, 1.5): the axes matter
    nii = tmp_path / "head.nii"
    vicinity.write(nii, head, geometry)
    xyz = np.asanyarray(nib.load(nii).dataobj)
    assert xyz.shape == (64, 64, 93)
    zooms = nib.load(nii).header.get_zooms()
    # nibabel's reading, as the command line computes it from the file (read by nibabel).
    cli = np.asanyarray(nib.load(_cli_light(tmp_path, nii, "cli.nii")).dataobj)
    for name, array in [("copy", xyz.copy()), ("ascontiguousarray", np.ascontiguousarray(xyz)),
                        ("the array", xyz)]:
        with pytest.raises(ValueError, match=re.escape("compute(axes=) is needed for a bare array")):
            vicinity.compute(array, spacing=zooms, directions=12, backend="cpu")
        got = vicinity.compute(array, spacing=zooms, directions=12, backend="cpu", axes="xyz")
        assert np.array_equal(got.view(np.uint32), cli.view(np.uint32)), name
    # A flipped view: the light of the flipped volume is not the flip of the light, so the
    # oracle is the command line on the flipped volume, written and read back by nibabel.
    flipped = xyz[:, ::-1, :]
    flipped_nii = tmp_path / "flipped.nii"
    nib.save(nib.Nifti1Image(np.ascontiguousarray(flipped), np.diag([3.2, 3.2, 1.5, 1])), flipped_nii)
    want = np.asanyarray(nib.load(_cli_light(tmp_path, flipped_nii, "cli-flipped.nii")).dataobj)
    got = vicinity.compute(flipped, spacing=zooms, directions=12, backend="cpu", axes="xyz")
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    # Taking it as [z, y, x], as the layout guess did, is a different light: the guess mattered.
    wrong = vicinity.compute(np.ascontiguousarray(xyz), spacing=zooms, directions=12,
                             backend="cpu", axes="zyx")
    assert np.abs(wrong - cli).max() > 0.1
    with pytest.raises(ValueError, match=re.escape("vicinity.dask.compute(axes=) is needed")):
        import dask.array as da

        vicinity.dask.compute(da.from_array(xyz), spacing=zooms, directions=12)


def test_images_that_carry_geometry_give_the_command_lines_light_as_the_same_kind(tmp_path):
    """issue 30, item 1: a SimpleITK.Image or a nibabel image is taken with its own geometry
    and the light comes back as the same kind of image, placed where the input was; each
    library reads the command line's output of the same file as the oracle."""
    nib = pytest.importorskip("nibabel")
    sitk = pytest.importorskip("SimpleITK")
    head, geometry = vicinity.read(HEADSQ)
    geometry.update(origin=(10.0, -20.0, 5.0), codes={"qform": 2, "sform": 2})
    nii = tmp_path / "head.nii.gz"
    vicinity.write(nii, head, geometry)
    cli = _cli_light(tmp_path, nii, "cli.nii.gz")

    image = sitk.ReadImage(str(nii))
    light = vicinity.compute(image, directions=12, backend="cpu")
    assert isinstance(light, sitk.Image) and light.GetPixelID() == sitk.sitkFloat32
    assert light.GetSpacing() == image.GetSpacing() and light.GetOrigin() == image.GetOrigin()
    assert light.GetDirection() == image.GetDirection()
    want = sitk.GetArrayFromImage(sitk.ReadImage(str(cli)))
    assert np.array_equal(sitk.GetArrayFromImage(light).view(np.uint32), want.view(np.uint32))

    img = nib.load(nii)
    light = vicinity.compute(img, directions=12, backend="cpu")
    assert isinstance(light, type(img)) and light.get_data_dtype() == np.float32
    assert np.array_equal(light.affine, img.affine)
    saved = tmp_path / "nibabel-light.nii.gz"
    nib.save(light, saved)
    back = nib.load(saved)
    assert (int(back.header["qform_code"]), int(back.header["sform_code"])) == (2, 2)
    want = np.asanyarray(nib.load(cli).dataobj)
    assert np.array_equal(np.asanyarray(back.dataobj).view(np.uint32), want.view(np.uint32))

    # An image carries its geometry: a second one is refused, not silently preferred.
    with pytest.raises(ValueError, match=re.escape("compute(spacing=) with a SimpleITK")):
        vicinity.compute(image, spacing=(1, 1, 1), directions=12, backend="cpu")
    with pytest.raises(ValueError, match=re.escape("compute(axes=) with a nibabel")):
        vicinity.compute(img, axes="zyx", directions=12, backend="cpu")
    with pytest.raises(ValueError, match="3-D image of one component"):
        vicinity.compute(sitk.Image([4, 4], sitk.sitkFloat32), directions=12, backend="cpu")


def test_reads_geometry_names_its_axes_and_compute_takes_it(tmp_path):
    """issue 30, item 1: the geometry read() returns says which axis order its array has, and
    compute(geometry=) takes the order and the spacing from it, in either order."""
    cli, _ = vicinity.read(_cli_light(tmp_path, HEADSQ, "cli.nrrd"))
    for axes in ("zyx", "xyz"):
        head, geometry = vicinity.read(HEADSQ, axes=axes)
        assert geometry["axes"] == axes
        light = vicinity.compute(head, geometry=geometry, directions=12, backend="cpu")
        want = cli if axes == "zyx" else cli.transpose(2, 1, 0)
        assert np.array_equal(light.view(np.uint32), want.view(np.uint32)), axes
        # write takes the order from the geometry too.
        vicinity.write(tmp_path / f"{axes}.nrrd", light, geometry)
        back, _ = vicinity.read(tmp_path / f"{axes}.nrrd")
        assert np.array_equal(back, cli), axes
    head, geometry = vicinity.read(HEADSQ)
    with pytest.raises(ValueError, match="does not name its axes"):
        vicinity.compute(head, geometry={"spacing": (1, 1, 1)}, backend="cpu")
    with pytest.raises(ValueError, match=re.escape("compute(axes='xyz') but the geometry says")):
        vicinity.compute(head, geometry=geometry, axes="xyz", backend="cpu")
    with pytest.raises(ValueError, match=re.escape("'direction'")):
        vicinity.write(tmp_path / "old.nrrd", head, {"axes": np.eye(3)})
    with pytest.raises(ValueError, match=re.escape("write(axes=) is needed")):
        vicinity.write(tmp_path / "none.nrrd", head, {"spacing": (1, 1, 1)})


def test_nifti_codes_survive_read_and_write(tmp_path):
    """issue 30, item 3: read → write reset the sform/qform codes (2 → 1) where the command line
    keeps them; nibabel reads the codes of what we wrote."""
    nib = pytest.importorskip("nibabel")
    source = ROOT / "data" / "stroke-t1.nii.gz"
    header = nib.load(source).header
    codes = (int(header["qform_code"]), int(header["sform_code"]))
    assert codes == (2, 2)
    volume, geometry = vicinity.read(source)
    assert geometry["codes"] == {"qform": 2, "sform": 2}
    assert geometry["space"] == "right-anterior-superior"
    out = tmp_path / "copy.nii"
    vicinity.write(out, volume, geometry)
    written = nib.load(out)
    assert (int(written.header["qform_code"]), int(written.header["sform_code"])) == codes
    assert np.allclose(written.affine, nib.load(source).affine, atol=1e-4)
    assert np.array_equal(np.asanyarray(written.dataobj), np.asanyarray(nib.load(source).dataobj))
    # Geometry not from NIfTI says scanner (1, 1), as documented.
    head, g = vicinity.read(HEADSQ)
    assert g["codes"] is None
    vicinity.write(tmp_path / "head.nii", head, g)
    h = nib.load(tmp_path / "head.nii").header
    assert (int(h["qform_code"]), int(h["sform_code"])) == (1, 1)


def test_progress_goes_to_a_callback_or_through_python(capsys, monkeypatch):
    """issue 30, item 4: progress=True wrote \\r lines to fd 2 from Rust, which Jupyter never
    shows; it now goes through Python (a tqdm bar, else sys.stderr), or to a callable."""
    volume = _volume()
    heard = []
    want = vicinity.compute(volume, directions=42, backend="cpu", axes="zyx")
    got = vicinity.compute(volume, directions=42, backend="cpu", axes="zyx",
                           progress=lambda done, total: heard.append((done, total)))
    assert np.array_equal(got, want)
    assert heard == [(i, 21) for i in range(1, 22)]
    # capsys sees only what is written through sys.stderr, never fd 2 itself.
    pytest.importorskip("tqdm")
    vicinity.compute(volume, directions=42, backend="cpu", axes="zyx", progress=True)
    err = capsys.readouterr().err
    assert "vicinity" in err and "21/21" in err, err
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # as if tqdm were not installed
    vicinity.compute(volume, directions=42, backend="cpu", axes="zyx", progress=True)
    assert capsys.readouterr().err.endswith("vicinity: sweeps 21/21\n")
    with pytest.raises(ValueError, match="progress='yes'"):
        vicinity.compute(volume, directions=12, backend="cpu", axes="zyx", progress="yes")


def test_an_exception_in_the_progress_callback_stops_the_run():
    class Stop(Exception):
        pass

    heard = []

    def stop_at_three(done, total):
        heard.append(done)
        if done == 3:
            raise Stop()

    with pytest.raises(Stop):
        vicinity.compute(_volume(), directions=42, backend="cpu", axes="zyx", progress=stop_at_three)
    assert heard == [1, 2, 3]  # no sweep reported after the one that raised


def test_auto_warns_when_it_falls_back_to_the_cpu():
    """issue 30, item 4: backend="auto" without a GPU computed on the CPU without a word."""
    import warnings

    used, _ = vicinity._native.engine("auto")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vicinity.compute(_volume(), directions=12, backend="auto", axes="zyx")
    said = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    if used == "cpu":
        assert len(said) == 1 and "computing on the CPU" in said[0], said
        assert caught[0].filename == __file__  # pointing at the caller's line
    else:
        assert said == []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vicinity.compute(_volume(), directions=12, backend="cpu", axes="zyx")
    assert caught == []


def test_opening_the_gpu_prints_no_mesa_noise():
    """issue 30, item 4: each backend="auto" call printed Mesa's two "error: XDG_RUNTIME_DIR…"
    lines (libwayland's, while lavapipe lists adapters). Child interpreters without a session:
    the native probe alone is the control that shows this machine's drivers make the noise."""
    env = {k: v for k, v in os.environ.items() if k not in ("XDG_RUNTIME_DIR", "WAYLAND_DISPLAY")}

    def child(code):
        return subprocess.run([sys.executable, "-c", "import vicinity, os\n" + code],
                              capture_output=True, text=True, env=env, check=True)

    control = child("vicinity._native.engine('auto')")
    if "XDG_RUNTIME_DIR" not in control.stderr:
        pytest.skip("this machine's Vulkan drivers print nothing when probed")
    done = child(
        "import numpy as np, warnings\n"
        "warnings.simplefilter('ignore')\n"
        "vicinity.compute(np.zeros((4, 4, 4)), directions=12, radius=2, axes='zyx')\n"
        "print('WAYLAND_DISPLAY' in os.environ)\n"
    )
    assert "XDG_RUNTIME_DIR" not in done.stderr and "error" not in done.stderr, done.stderr
    assert done.stdout.strip() == "False"  # the probe's setting was taken away again


def test_light_at_is_the_renderers_lookup_in_the_arrays_own_order():
    """The lookup napari's surfaces are shaded with (the Rust renderer's): trilinear over the
    cell's corners at or above the isovalue, renormalised. One 2 × 2 × 2 cell, values 10 on the
    x = 1 face, Ẽ = 0.1 (corner + 1) with corner = x + 2y + 4z; closed forms in the comments."""
    z, y, x = np.meshgrid(np.arange(2), np.arange(2), np.arange(2), indexing="ij")
    volume = np.where(x == 1, 10.0, 0.0).astype(np.float32)  # [z, y, x]
    light = (0.1 * (x + 2 * y + 4 * z + 1)).astype(np.float32)
    points = [(0.5, 0.5, 0.5),   # the centre: the x = 1 corners' mean, 0.5
              (0.0, 0.0, 0.25),  # only corner 1 is material there: 0.2
              (0.0, 1.0, 1.0)]   # on corner 3: 0.4
    want = [0.5, 0.2, 0.4]
    got = vicinity.light_at(volume, light, 5.0, points, spacing=(2.0, 1.0, 1.0), axes="zyx")
    assert got.dtype == np.float32 and np.allclose(got, want, atol=1e-6), got
    xyz = vicinity.light_at(volume.transpose(2, 1, 0), light.transpose(2, 1, 0), 5.0,
                            [p[::-1] for p in points], spacing=(2.0, 1.0, 1.0), axes="xyz")
    assert np.array_equal(xyz, got)
    # Above every corner: all eight, trilinear (0.1 (1 + 1/4) at x = 1/4).
    assert np.allclose(vicinity.light_at(volume, light, 20.0, [points[1]], spacing=(2, 1, 1),
                                         axes="zyx"), [0.125], atol=1e-6)
    with pytest.raises(ValueError, match="N × 3"):
        vicinity.light_at(volume, light, 5.0, [1.0, 2.0], axes="zyx")
    with pytest.raises(ValueError, match=re.escape("light_at(axes=) is needed")):
        vicinity.light_at(volume, light, 5.0, points)


def test_an_itk_image_gives_the_command_lines_light_as_an_itk_image(tmp_path):
    """As for SimpleITK, with ITK's own Python wrapping (itk.imread); ITK reads the oracle."""
    itk = pytest.importorskip("itk")
    head, geometry = vicinity.read(HEADSQ)
    geometry.update(origin=(10.0, -20.0, 5.0))
    nii = tmp_path / "head.nii.gz"
    vicinity.write(nii, head, geometry)
    cli = _cli_light(tmp_path, nii, "cli.nii.gz")
    image = itk.imread(str(nii))
    light = vicinity.compute(image, directions=12, backend="cpu")
    assert type(light).__module__ == "itk.itkImagePython"
    assert tuple(light.GetSpacing()) == tuple(image.GetSpacing())
    assert tuple(light.GetOrigin()) == tuple(image.GetOrigin())
    assert np.array_equal(np.asarray(light.GetDirection()), np.asarray(image.GetDirection()))
    want = itk.array_from_image(itk.imread(str(cli)))
    assert np.array_equal(itk.array_from_image(light).view(np.uint32), want.view(np.uint32))
    with pytest.raises(ValueError, match=re.escape("compute(spacing=) with a itk.")):
        vicinity.compute(image, spacing=(1, 1, 1), directions=12, backend="cpu")
