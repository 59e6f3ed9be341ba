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
    light = vicinity.compute(head, spacing=head_geometry["spacing"], directions=42, backend="cpu")
    assert light.dtype == np.float32 and light.shape == head.shape
    assert np.array_equal(light.view(np.uint32), cli.view(np.uint32))


def _volume(seed=1, shape=(14, 17, 19)):
    rng = np.random.default_rng(seed)
    z, y, x = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    blob = 200 * np.exp(-((x - 9) ** 2 + (y - 8) ** 2 + (z - 7) ** 2) / 30.0)
    return (blob + rng.integers(0, 20, shape)).astype(np.int32)


def test_every_dtype_gives_the_light_of_its_values():
    v = _volume()
    want = vicinity.compute(v, directions=12, backend="cpu")
    for dtype in ["u1", "i1", "u2", "i2", "u4", "i4", "f4", "f8", "i8", "u8", "f2"]:
        cast = np.clip(v, 0, 120).astype(dtype)
        reference = vicinity.compute(np.clip(v, 0, 120).astype("f8"), directions=12, backend="cpu")
        got = vicinity.compute(cast, directions=12, backend="cpu")
        assert np.array_equal(got, reference), dtype
    assert want.shape == v.shape
    flags = v > 100
    assert np.array_equal(
        vicinity.compute(flags, directions=12, backend="cpu"),
        vicinity.compute(flags.astype(np.uint8), directions=12, backend="cpu"),
    )


def test_c_arrays_are_zyx_and_fortran_arrays_xyz():
    v = _volume()
    spacing = (0.5, 1.0, 2.0)
    c = vicinity.compute(v, spacing=spacing, directions=42, backend="cpu")
    # The same voxels indexed [x, y, z] with x fastest in memory (nibabel's layout).
    f = np.asfortranarray(v.transpose(2, 1, 0))
    assert f.flags.f_contiguous and not f.flags.c_contiguous
    got = vicinity.compute(f, spacing=spacing, directions=42, backend="cpu")
    assert got.shape == f.shape
    assert np.array_equal(got, c.transpose(2, 1, 0))
    # Explicit axes, and a strided view (copied).
    assert np.array_equal(
        vicinity.compute(np.ascontiguousarray(f), spacing=spacing, directions=42, backend="cpu", axes="xyz"),
        got,
    )
    view = v[:, ::2, :]
    assert np.array_equal(
        vicinity.compute(view, spacing=spacing, directions=42, backend="cpu"),
        vicinity.compute(np.ascontiguousarray(view), spacing=spacing, directions=42, backend="cpu"),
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
        vicinity.compute(volume, **kwargs)


def test_a_bad_input_never_crashes_the_interpreter():
    # In a child interpreter, so that a crash would show as its exit code.
    code = (
        "import numpy as np, vicinity\n"
        "for v in [np.zeros((0, 3, 3)), np.zeros((1, 1, 1)), np.full((3, 3, 3), np.inf)]:\n"
        "    try: vicinity.compute(v, backend='cpu', directions=12)\n"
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
    want = vicinity.compute(volume, **kwargs)
    # Chunks smaller than the halo along y and x, and uneven.
    lazy = da.from_array(volume, chunks=(60, 100, 90))
    light = vicinity.dask.compute(lazy, **kwargs)
    assert light.chunks == lazy.chunks
    got = light.compute()
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_dask_direction_shards_equal_the_in_memory_run(cluster):
    da = pytest.importorskip("dask.array")
    volume = _volume(shape=(30, 40, 50))
    kwargs = dict(spacing=(1.0, 1.0, 1.5), radius=20, directions=162, backend="cpu")
    want = vicinity.compute(volume, **kwargs)
    got = vicinity.dask.compute(da.from_array(volume), shards=5, **kwargs).compute()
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
    want = vicinity.compute(volume, radius=8, directions=42, backend="cpu")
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
    vicinity.compute(volume, directions=162, backend="cpu")
    during = ticks[0]
    done.set()
    thread.join()
    assert during > 5, f"the other thread ran {during} times during compute"


def test_an_interrupt_cancels_compute_at_its_next_sweep(capfd):
    # Ctrl-C (here simulated from another thread once the call is running) stops the run at its
    # next sweep and raises KeyboardInterrupt: the progress line ends short of the last sweep.
    # Without the cancel, the call would run all 321 sweeps and the interrupt would come after.
    import _thread
    import re
    import signal
    import threading

    volume = _volume(shape=(80, 128, 128))  # all 321 sweeps: about 4 s on a 2-core VM
    # Python's own Ctrl-C handler, as an interactive session has it (a process started in the
    # background inherits SIGINT ignored, and then an interrupt does nothing at all).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            vicinity.compute(volume, directions=642, backend="cpu", progress=True)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    heard = re.findall(r"sweeps (\d+)/(\d+)", capfd.readouterr().err)
    assert heard, "the run had started: some sweeps were reported"
    done, total = map(int, heard[-1])
    assert total == 321 and done < total, heard[-1]
    # The module still works after an interrupt.
    light = vicinity.compute(_volume(), directions=12, backend="cpu")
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
    light = vicinity.dask.compute(lazy, radius=3, directions=12, backend="cpu")
    assert all(min(c[:-1] or c) >= 3 for c in light.chunks), light.chunks
    want = vicinity.compute(volume, radius=3, directions=12, backend="cpu")
    got = light.compute(scheduler="threads")
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


@pytest.mark.parametrize("whole", [(2**28, 16, 16), (2**62, 16, 16), (2**40, 2**40, 2**40)])
def test_compute_brick_refuses_a_whole_grid_beyond_the_limits(whole):
    # A (2**28, 16, 16) grid took minutes and tens of GB building its line tables; a larger
    # one panicked across the FFI (PanicException, which `except Exception` misses).
    block = np.zeros((4, 4, 4), np.float32)
    with pytest.raises(ValueError, match="whole grid"):
        vicinity.compute_brick(block, (0, 0, 0), whole, (slice(0, 4),) * 3,
                               directions=12, backend="cpu", radius=2)


@pytest.mark.parametrize("kwargs, words", [
    (dict(step_heuristic="no"), "step_heuristic='no'"),
    (dict(directions=-12), "directions=-12"),
    (dict(directions=12.5), "directions=12.5"),
])
def test_options_of_the_wrong_kind_raise_a_value_error(kwargs, words):
    # "no" was taken as True, and a negative direction count raised OverflowError.
    with pytest.raises(ValueError, match=re.escape(words)):
        vicinity.compute(_volume(), backend="cpu", **kwargs)


@pytest.mark.parametrize("dtype", [">f4", ">f8", ">i2", ">u2"])
def test_big_endian_arrays_give_the_light_of_their_values(dtype):
    # A big-endian float array was refused as "not a float array".
    volume = _volume(seed=6)
    native = volume.astype(np.dtype(dtype).newbyteorder("="))
    want = vicinity.compute(native, radius=4, directions=12, backend="cpu")
    got = vicinity.compute(native.astype(dtype), radius=4, directions=12, backend="cpu")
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
    stubbed = {f.name: f for f in stub.body if isinstance(f, ast.FunctionDef)}
    public = {n for n, f in vars(mod).items()
              if inspect.isfunction(f) and not n.startswith("_") and f.__module__ == mod.__name__}
    assert set(stubbed) == public, (sorted(stubbed), sorted(public))
    for name, f in stubbed.items():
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
        vicinity.compute(c, directions=12, radius=2, backend="cpu")
    f = np.asfortranarray(np.zeros((6, 5, 4), dtype=np.float32))  # [x, y, z]
    f[3, 2, 1] = np.inf
    with pytest.raises(ValueError, match=re.escape("non-finite value inf at volume[x, y, z] = [3, 2, 1]")):
        vicinity.compute(f, directions=12, radius=2, backend="cpu")
