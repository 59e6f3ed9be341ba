#!/usr/bin/env python3
"""Cross-checks vicinity's readers and writers against the readers our users open results with.

For every input (the bundled volumes, the DICOM series, and edge cases made here with nibabel,
pynrrd and SimpleITK) and every output format vicinity writes, the output is read back with
SimpleITK (the ITK that 3D Slicer and ParaView users see), nibabel (NIfTI) and pynrrd (NRRD),
and compared with the input as those libraries read it: size, spacing, origin, direction and
every value. Names vicinity must refuse are checked to be refused. The DICOM test files pydicom,
pydicom-data and nibabel ship are read by vicinity, SimpleITK, dcm2niix and pydicom and compared
(dicom_files.py).

    crosscheck.py VICINITY WORK_DIR DATA_DIR [SHARED_DATA_DIR]

DATA_DIR is the project's data/ (the volumes committed with it); SHARED_DATA_DIR, where present,
adds the benchmark-only CT head and the whole 48-slice DICOM series.

Prints the table (input x output x reader) and exits 1 if any row fails.
"""

import gzip
import os
import subprocess
import sys

import nibabel as nib
import pydicom
import nrrd
import numpy as np
import SimpleITK as sitk

import dicom_files

sitk.ProcessObject_SetGlobalWarningDisplay(False)

VICINITY, WORK, DATA = sys.argv[1:4]
SHARED = sys.argv[4] if len(sys.argv) > 4 else None
os.makedirs(WORK, exist_ok=True)

# Output formats: file name, extra flags.
OUTPUTS = [
    ("o.nrrd", []),
    ("o-gzip.nrrd", ["--gzip"]),
    ("o.nii", []),
    ("o.nii.gz", []),
    ("o.mha", []),
    ("o-gzip.mhd", ["--gzip"]),
]

# ITK's world frame is LPS; NIfTI's is RAS: x and y change sign.
FLIP = np.diag([-1.0, -1.0, 1.0])

rows = []  # (input, output, reader, "ok" or the failure)


def run(args):
    return subprocess.run([VICINITY] + args, capture_output=True, text=True)


def itk_read(path):
    if os.path.isdir(path):
        reader = sitk.ImageSeriesReader()
        reader.SetFileNames(reader.GetGDCMSeriesFileNames(path))
        return reader.Execute()
    return sitk.ReadImage(path)


def itk_place(image):
    """Spacing, origin and direction (columns = index axes) in LPS, from an ITK image."""
    direction = np.array(image.GetDirection()).reshape(3, 3)
    return np.array(image.GetSpacing()), np.array(image.GetOrigin()), direction


def itk_values(image):
    """Samples as float64, x fastest in memory order: index [z, y, x]."""
    return sitk.GetArrayFromImage(image).astype(np.float64)


def compare_place(want, got, tol_mm):
    """Where two placements differ (None when they agree): float32 headers round to 24 bits."""
    (s0, o0, d0), (s1, o1, d1) = want, got
    if not np.allclose(s0, s1, rtol=2e-6, atol=0):
        return f"spacing {np.round(s1, 6).tolist()} != {np.round(s0, 6).tolist()}"
    if not np.allclose(d0, d1, rtol=0, atol=2e-6):
        return f"direction {np.round(d1, 5).ravel().tolist()} != {np.round(d0, 5).ravel().tolist()}"
    if not np.allclose(o0, o1, rtol=1e-6, atol=tol_mm):
        return f"origin {np.round(o1, 4).tolist()} != {np.round(o0, 4).tolist()}"
    return None


def record(name, output, reader, problem):
    rows.append((name, output, reader, "ok" if problem is None else problem))


def nib_place_lps(img):
    """nibabel's affine as LPS spacing, origin and direction."""
    a = img.affine
    lin = FLIP @ a[:3, :3]
    spacing = np.linalg.norm(lin, axis=0)
    return spacing, FLIP @ a[:3, 3], lin / spacing


def nrrd_place_lps(header):
    """pynrrd's header as LPS spacing, origin and direction (no space: LPS, as ITK)."""
    space = header.get("space", "left-posterior-superior")
    signs = {
        "right-anterior-superior": [-1, -1, 1],
        "RAS": [-1, -1, 1],
        "left-anterior-superior": [1, -1, 1],
        "LAS": [1, -1, 1],
    }.get(space, [1, 1, 1])
    lin = np.diag(signs) @ np.array(header["space directions"], dtype=float).T
    spacing = np.linalg.norm(lin, axis=0)
    origin = np.diag(signs) @ np.array(header.get("space origin", [0, 0, 0]), dtype=float)
    return spacing, origin, lin / spacing


def check_input(name, path, extra=(), value_tol=0.0):
    """Converts `path` to every output format and compares each with the input (values exactly,
    or within `value_tol` where the input is lossy-compressed and decoders may differ)."""
    want_img = itk_read(path)
    want = itk_place(want_img)
    want_values = itk_values(want_img)
    # Float32 geometry (NIfTI-1) keeps 24 bits: 1e-4 mm at 100s of mm.
    tol = 1e-4 + 2e-7 * np.abs(want[1]).max()
    nib_in = None
    if str(path).endswith((".nii", ".nii.gz")):
        header = nib.load(path).header
        if header["qform_code"] == 0 and header["sform_code"] == 0:
            nib_in = nib.load(path)
    for out_name, flags in OUTPUTS:
        out = os.path.join(WORK, f"{name}-{out_name}")
        done = run(["convert", str(path), "-o", out] + list(extra) + flags)
        if done.returncode != 0:
            record(name, out_name, "vicinity", f"convert failed: {done.stderr.strip()}")
            continue
        try:
            got_img = sitk.ReadImage(out)
        except RuntimeError as e:
            record(name, out_name, "SimpleITK", f"cannot read: {str(e).strip().splitlines()[-1]}")
            continue
        problem = None
        if got_img.GetSize() != want_img.GetSize():
            problem = f"size {got_img.GetSize()} != {want_img.GetSize()}"
        problem = problem or compare_place(want, itk_place(got_img), tol)
        if problem is None:
            worst = np.abs(itk_values(got_img) - want_values).max()
            if worst > value_tol:
                problem = f"values differ by up to {worst}"
        record(name, out_name, "SimpleITK", problem)
        if value_tol > 0:
            continue  # the other readers read our file as SimpleITK does (checked elsewhere)
        if out_name.endswith((".nii", ".nii.gz")):
            check_nibabel(name, out_name, out, want, want_values, nib_in, tol)
        if out_name.endswith(".nrrd"):
            check_pynrrd(name, out_name, out, want, want_values, tol)


def check_nibabel(name, out_name, out, want, want_values, nib_in, tol):
    if out_name.endswith(".gz"):
        with open(out, "rb") as f:
            if f.read(2) != b"\x1f\x8b":
                record(name, out_name, "nibabel", "a .nii.gz that is not gzip")
                return
    img = nib.load(out)
    got = nib_place_lps(img)
    # nibabel places a NIfTI with neither qform nor sform its own way (Analyze's centred
    # affine): the output must then match the input as nibabel reads it. Elsewhere nibabel
    # agrees with ITK on what we write, though not always on the input (it ignores xyzt_units
    # and uses a sheared sform as it is).
    if nib_in is not None:
        want = nib_place_lps(nib_in)
    problem = compare_place(want, got, tol)
    if problem is None:
        # nibabel's array is indexed [x, y, z].
        values = np.asarray(img.dataobj, dtype=np.float64).transpose(2, 1, 0)
        if not np.array_equal(values, want_values):
            problem = "values differ"
    record(name, out_name, "nibabel", problem)


def check_pynrrd(name, out_name, out, want, want_values, tol):
    data, header = nrrd.read(out)
    problem = compare_place(want, nrrd_place_lps(header), tol)
    if problem is None and not np.array_equal(
        data.astype(np.float64).transpose(2, 1, 0), want_values
    ):
        problem = "values differ"
    record(name, out_name, "pynrrd", problem)


def check_light(name, path):
    """A computed light volume carries the input's placement in every format, and the same
    values in each."""
    want = itk_place(itk_read(path))
    tol = 1e-4 + 2e-7 * np.abs(want[1]).max()
    first = None
    for out_name in ["light.nrrd", "light.nii.gz", "light.mha"]:
        out = os.path.join(WORK, f"{name}-{out_name}")
        done = run(["compute", str(path), "-o", out, "--directions", "12", "--radius", "4",
                    "-q", "--backend", "cpu"])
        if done.returncode != 0:
            record(name, out_name, "vicinity", f"compute failed: {done.stderr.strip()}")
            continue
        img = sitk.ReadImage(out)
        problem = compare_place(want, itk_place(img), tol)
        values = itk_values(img)
        if problem is None and first is not None and not np.array_equal(values, first):
            problem = "light values differ between formats"
        first = values if first is None else first
        record(name, out_name, "SimpleITK", problem)


def check_compressed(kind, source, value_tol):
    """A compressed series, read by us, equals the uncompressed one as SimpleITK reads it."""
    out = os.path.join(WORK, f"dicom-{kind}-vs-uncompressed.nrrd")
    done = run(["convert", os.path.join(DATA, "dicom-compressed", kind), "-o", out])
    if done.returncode != 0:
        record(f"dicom-{kind}", "vs uncompressed", "vicinity", done.stderr.strip())
        return
    want = itk_values(itk_read(os.path.join(DATA, "dicom-compressed", source)))
    worst = np.abs(itk_values(sitk.ReadImage(out)) - want).max()
    record(f"dicom-{kind}", f"vs {source} (SimpleITK)", "SimpleITK",
           None if worst <= value_tol else f"differs by up to {worst}")


def check_replaced_pair(first, second):
    """A .mhd written over an earlier pair commits with one rename: its data file takes a free
    name (o.1.raw beside o.raw) and the old one is removed. SimpleITK follows ElementDataFile to
    the new data file and reads the second volume, as the first before it."""
    out = os.path.join(WORK, "replaced.mhd")
    for label, path, data in [("first", first, "replaced.raw"), ("second", second, "replaced.1.raw")]:
        done = run(["convert", path, "-o", out])
        if done.returncode != 0:
            record("replaced pair", label, "vicinity", f"convert failed: {done.stderr.strip()}")
            return
        want = itk_read(path)
        got = sitk.ReadImage(out)
        problem = None
        with open(out) as f:
            if f"ElementDataFile = {data}\n" not in f.read():
                problem = f"the header does not name {data}"
        if problem is None and got.GetSize() != want.GetSize():
            problem = f"size {got.GetSize()} != {want.GetSize()}"
        if problem is None and not np.array_equal(itk_values(got), itk_values(want)):
            problem = "values differ"
        if problem is None and label == "second" and os.path.exists(os.path.join(WORK, "replaced.raw")):
            problem = "the old data file was not removed"
        record("replaced pair", f"{label} {data}", "SimpleITK", problem)


def check_nrrd_frames():
    """A 4-D NRRD (pynrrd writes it): time the slowest axis, or a list axis first. Our frame 2,
    read back with SimpleITK, equals frame 2 as pynrrd reads the input, placed by its spatial
    axes; a list axis first is also SimpleITK's vector image, whose component 2 must agree
    (ITK refuses the time axis beside a 3-D space: "number of domain axes (4)")."""
    rng = np.random.default_rng(3)
    a = rng.integers(-1000, 3000, size=(5, 6, 7, 3)).astype(np.int16)  # [x, y, z, t]
    nan = [np.nan] * 3
    dirs = [[0.5, 0, 0], [0, 0.75, 0], [0, 0, 2.0]]
    cases = {
        "nrrd-4d-time": (a, {"kinds": ["domain"] * 3 + ["time"],
                             "space directions": np.array(dirs + [nan])}),
        "nrrd-4d-list-first": (np.moveaxis(a, 3, 0).copy(),
                               {"kinds": ["list"] + ["domain"] * 3,
                                "space directions": np.array([nan] + dirs)}),
    }
    for name, (data, header) in cases.items():
        header.update({"space": "left-posterior-superior", "space origin": [10.0, -20.0, 30.0]})
        path = made(name + ".nrrd")
        nrrd.write(path, data, header)
        out = os.path.join(WORK, name + "-frame2.nrrd")
        done = run(["convert", path, "-o", out, "--frame", "2"])
        if done.returncode != 0:
            record(name, "--frame 2", "vicinity", f"convert failed: {done.stderr.strip()}")
            continue
        got = sitk.ReadImage(out)
        values, h = nrrd.read(path)
        frame_axis = 3 if name.endswith("time") else 0
        want_values = np.take(values, 2, axis=frame_axis).astype(np.float64).transpose(2, 1, 0)
        lin = np.array([d for d in h["space directions"] if not np.isnan(d).any()]).T
        want = (np.linalg.norm(lin, axis=0), np.array(h["space origin"]),
                lin / np.linalg.norm(lin, axis=0))
        problem = compare_place(want, itk_place(got), 1e-4)
        if problem is None and not np.array_equal(itk_values(got), want_values):
            problem = "values differ"
        record(name, "--frame 2", "pynrrd", problem)
        if frame_axis == 0:
            img = sitk.ReadImage(path)
            problem = compare_place(itk_place(img), itk_place(got), 1e-4)
            component = sitk.GetArrayFromImage(img)[..., 2].astype(np.float64)
            if problem is None and not np.array_equal(itk_values(got), component):
                problem = "values differ"
            record(name, "--frame 2", "SimpleITK", problem)


def check_refused(name, args, why):
    done = run(args)
    ok = done.returncode == 2 and done.stderr.count("\n") == 1
    record(name, " ".join(args[3:]), "vicinity", None if ok else
           f"not refused with one line and exit 2 ({why}): rc {done.returncode} {done.stderr!r}")


# ---------------------------------------------------------------- edge cases made here

def made(name):
    return os.path.join(WORK, "in-" + name)


def make_inputs():
    rng = np.random.default_rng(7)
    a = rng.integers(-1000, 3000, size=(5, 6, 7)).astype(np.int16)  # [x, y, z]
    cases = {}

    def nrrd_case(key, header):
        p = made(key + ".nrrd")
        nrrd.write(p, a, header)
        cases[key] = p

    nrrd_case("nrrd-no-space", {"spacings": [0.5, 0.75, 2.0]})
    nrrd_case("nrrd-space-dimension", {"space dimension": 3,
                                       "space directions": np.diag([0.5, 0.75, 2.0]),
                                       "space origin": [10.0, -20.0, 30.0]})
    nrrd_case("nrrd-scanner-xyz", {"space": "scanner-xyz",
                                   "space directions": np.diag([0.5, 0.75, 2.0]),
                                   "space origin": [10.0, -20.0, 30.0]})
    c, s = 0.6, 0.8
    nrrd_case("nrrd-ras-oblique", {"space": "right-anterior-superior",
                                   "space directions": np.array([[0.5 * c, 0.5 * s, 0],
                                                                 [-0.75 * s, 0.75 * c, 0],
                                                                 [0, 0, 2.0]]),
                                   "space origin": [10.0, -20.0, 30.0]})
    nrrd_case("nrrd-axis-mins", {"spacings": [0.5, 0.75, 2.0], "axis mins": [10.0, -20.0, 30.0]})
    nrrd_case("nrrd-axis-mins-node", {"spacings": [0.5, 0.75, 2.0],
                                      "axis mins": [10.0, -20.0, 30.0],
                                      "centers": ["node", "node", "node"]})

    aff = np.array([[0.5 * c, -0.75 * s, 0, 10.0],
                    [0.5 * s, 0.75 * c, 0, -20.0],
                    [0, 0, 2.0, 30.0],
                    [0, 0, 0, 1]])

    def nifti_case(key, build):
        img = nib.Nifti1Image(a, None)
        build(img)
        p = made(key + ".nii")
        nib.save(img, p)
        cases[key] = p

    def method1(img):
        img.header["pixdim"][1:4] = [0.5, 0.75, 2.0]
        img.header.set_qform(None, code=0)
        img.header.set_sform(None, code=0)

    nifti_case("nifti-no-transform", method1)
    nifti_case("nifti-qform-only", lambda i: (i.set_qform(aff, code=2), i.set_sform(None, code=0)))
    nifti_case("nifti-mni-sform", lambda i: (i.set_qform(aff, code=1), i.set_sform(aff, code=4)))
    sheared = aff.copy()
    sheared[0, 1] += 0.3
    nifti_case("nifti-sheared-sform", lambda i: (i.set_qform(aff, code=1),
                                                 i.set_sform(sheared, code=1)))

    # Refused (no orthonormal placement at all): not among the inputs converted.
    img = nib.Nifti1Image(a, None)
    img.set_qform(None, code=0)
    img.set_sform(sheared, code=1)
    nib.save(img, made("nifti-sheared-no-qform.nii"))

    def units(u):
        def build(img):
            img.set_sform(aff, code=1)
            img.set_qform(aff, code=1)
            img.header.set_xyzt_units(u)
        return build

    nifti_case("nifti-microns", units("micron"))
    nifti_case("nifti-metres", units("meter"))

    def nan_slope(img):
        img.set_sform(aff, code=1)
        img.header.set_zooms((0.5, 0.75, 2.0))
        img.header["scl_slope"] = np.nan
        img.header["scl_inter"] = 0
    nifti_case("nifti-nan-slope", nan_slope)

    # A DICOM series two of whose slices lack the 128-byte preamble and "DICM" (each starts
    # with its file meta group), as some exports write them.
    series = made("dicom-no-preamble")
    os.makedirs(series, exist_ok=True)
    for f in ["I470", "I480", "I490", "I500"]:
        with open(os.path.join(DATA, "dicom-head-phantom", f), "rb") as src:
            b = src.read()
        with open(os.path.join(series, f), "wb") as out:
            out.write(b[132:] if f in ("I480", "I490") else b)
    cases["dicom-no-preamble"] = series

    # The phantom series rewritten with pydicom as scanners also send it (issue 29): MONOCHROME1
    # (the lowest value white: ITK inverts it within BitsStored), unsigned 12-bit and signed
    # 16-bit, and 32-bit unsigned pixels in an OW PixelData.
    def rewritten(name, change):
        folder = made(name)
        os.makedirs(folder, exist_ok=True)
        for f in ["I470", "I480", "I490", "I500"]:
            ds = pydicom.dcmread(os.path.join(DATA, "dicom-head-phantom", f))
            change(ds, ds.pixel_array.astype(np.int64))
            ds.save_as(os.path.join(folder, f))
        cases[name] = folder

    def monochrome1(ds, _):
        ds.PhotometricInterpretation = "MONOCHROME1"

    def monochrome1_signed(ds, a):
        ds.PhotometricInterpretation = "MONOCHROME1"
        ds.PixelRepresentation, ds.BitsStored, ds.HighBit, ds.RescaleIntercept = 1, 16, 15, 0
        ds.PixelData = (a - 1024).astype(np.int16).tobytes()

    def u32(ds, a):
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 32, 32, 31, 0
        ds.PixelData = (a * 40 + 70000).astype(np.uint32).tobytes()
        ds["PixelData"].VR = "OW"

    # A single slice: its z spacing is SpacingBetweenSlices as ITK reads it, else 1 (ITK ignores
    # SliceThickness there; we took it).
    def single(name, change):
        folder = made(name)
        os.makedirs(folder, exist_ok=True)
        ds = pydicom.dcmread(os.path.join(DATA, "dicom-head-phantom", "I470"))
        change(ds)
        ds.save_as(os.path.join(folder, "I470"))
        cases[name] = folder

    def spacing_between(ds):
        ds.SliceThickness, ds.SpacingBetweenSlices = "1.0", "2.5"

    def thickness_only(ds):
        ds.SliceThickness = "1.7"
        del ds.SpacingBetweenSlices

    single("dicom-1-slice-spacing-between", spacing_between)
    single("dicom-1-slice-thickness-only", thickness_only)
    rewritten("dicom-monochrome1", monochrome1)
    rewritten("dicom-monochrome1-signed", monochrome1_signed)
    rewritten("dicom-u32", u32)

    # MetaImage with an oblique direction, written by SimpleITK.
    image = sitk.GetImageFromArray(a.transpose(2, 1, 0).copy())
    image.SetSpacing([0.5, 0.75, 2.0])
    image.SetOrigin([10.0, -20.0, 30.0])
    image.SetDirection([c, -s, 0, s, c, 0, 0, 0, 1])
    cases["mha-oblique"] = made("oblique.mha")
    sitk.WriteImage(image, cases["mha-oblique"])
    return cases


def main():
    inputs = {
        "headsq": os.path.join(DATA, "headsq.nrrd"),
        "tooth": os.path.join(DATA, "tooth", "tooth.nhdr"),
        "engine": os.path.join(DATA, "engine.nii.gz"),
        "bonsai": os.path.join(DATA, "bonsai.nii.gz"),
        "stroke-t1": os.path.join(DATA, "stroke-t1.nii.gz"),
        "stent": os.path.join(DATA, "stent.nrrd"),
        "lidc2-chest": os.path.join(DATA, "lidc2-chest.nrrd"),
        "dicom-4-slices": os.path.join(DATA, "dicom-head-phantom"),
    }
    if SHARED:
        inputs["cthead"] = os.path.join(SHARED, "cthead.nrrd")
        inputs["dicom-48-slices"] = os.path.join(SHARED, "dicom-head-phantom")
    missing = [k for k, p in inputs.items() if not os.path.exists(p)]
    for k in missing:
        print(f"skipped {k}: {inputs[k]} is absent")
        del inputs[k]
    inputs.update(make_inputs())
    for name, path in inputs.items():
        check_input(name, path)
    # Compressed DICOM (data/dicom-compressed, made by make_compressed.py with GDCM): read as
    # SimpleITK reads it, and as the uncompressed series. JPEG baseline is lossy: conforming
    # decoders may differ by one level (the IDCT's rounding).
    for kind, source, tol in [("rle", "native", 0), ("jpeg-lossless", "native", 0),
                              ("jpeg2000", "native", 0), ("jpeg-baseline", "native8", 1)]:
        check_input(f"dicom-{kind}", os.path.join(DATA, "dicom-compressed", kind), value_tol=tol)
        check_compressed(kind, source, tol)
    for name in ["headsq", "engine", "nrrd-no-space", "nifti-no-transform", "mha-oblique"]:
        if name in inputs:
            check_light(name, inputs[name])
    check_replaced_pair(inputs["headsq"], inputs["stent"])
    check_nrrd_frames()
    src = inputs["nrrd-no-space"]
    check_refused("names", [VICINITY, "convert", src, "-o", os.path.join(WORK, "x.nrrd.gz")],
                  "a gzip-wrapped NRRD opens nowhere")
    check_refused("names", [VICINITY, "convert", src, "-o", os.path.join(WORK, "x.nii"), "--gzip"],
                  "gzip under .nii")
    check_refused("names", [VICINITY, "convert", made("nifti-sheared-no-qform.nii"),
                            "-o", os.path.join(WORK, "x.nrrd")], "a sheared sform without a qform")
    check_refused("names", [VICINITY, "convert", os.path.join(DATA, "dicom-compressed", "jpeg-ls"),
                            "-o", os.path.join(WORK, "x.nrrd")], "JPEG-LS is not decoded")
    # A bzip2 NRRD (pynrrd writes it; ITK's NrrdIO refuses it too) and an Analyze 7.5 pair
    # (nibabel writes it; no placement) are refused with what to do.
    nrrd.write(made("bzip2.nrrd"), np.zeros((3, 4, 5), np.int16), {"encoding": "bzip2"})
    check_refused("names", [VICINITY, "info", made("bzip2.nrrd")], "bzip2 NRRD")
    nib.save(nib.AnalyzeImage(np.zeros((3, 4, 5), np.int16), np.eye(4)), made("analyze.hdr"))
    check_refused("names", [VICINITY, "info", made("analyze.hdr")], "Analyze 7.5")
    # A .nii.gz is whole-file gzip (gunzip -t).
    with gzip.open(os.path.join(WORK, "headsq-o.nii.gz")) as f:
        f.read()

    # DICOM files nobody here wrote: every reader's reading, and ours checked against them.
    dicom_rows = dicom_files.check(VICINITY, os.path.join(WORK, "dicom-files"), DATA)
    print("DICOM files, as each reader reads them (" +
          ", ".join(f"{k} {v}" for k, v in dicom_files.versions().items()) + "):")
    print("| file | reader | reads or refuses | result |")
    print("|---|---|---|---|")
    for case, reader, does, verdict in dicom_rows:
        print(f"| {case} | {reader} | {does} | {verdict} |")
        rows.append((case, "DICOM file", reader, "ok" if not verdict.startswith("FAIL") else verdict))
    print()

    width = max(len(r[0]) for r in rows)
    print(f"| {'input':<{width}} | output | reader | result |")
    print(f"|{'-' * (width + 2)}|---|---|---|")
    for r in rows:
        print(f"| {r[0]:<{width}} | {r[1]} | {r[2]} | {r[3]} |")
    failed = [r for r in rows if r[3] != "ok"]
    print(f"{len(rows) - len(failed)} of {len(rows)} rows line up; {len(failed)} fail")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
