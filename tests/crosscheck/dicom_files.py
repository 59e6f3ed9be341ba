"""DICOM files nobody here wrote (issue 29), read by vicinity and by the readers users trust.

The test files pydicom, pydicom-data and nibabel ship (scanner CT and MR of many vendors and
syntaxes, enhanced multi-frame, UN sequences, MOSAIC, truncated and deflated files), a Legacy
Converted Enhanced CT highdicom makes from the phantom series (plain and RLE), and folders that
put stray files beside a good series. Each case is read by `vicinity convert` and by SimpleITK
(GDCM), Debian's dcm2niix and pydicom; where we read it, our volume is compared with every
reference that reads it in patient space (index axes matched up to order and sign, since readers
order a multi-frame file's frames differently): sizes, spacing, origin, direction and every
value. Where we refuse or skip it, the message must say why (one line, exit 2).

    check(rows, vicinity, work, data) -> the table rows (case, reference, result)
"""

import gzip
import json
import os
import shutil
import subprocess

import nibabel as nib
import numpy as np
import pydicom
import SimpleITK as sitk
from pydicom.data import get_testdata_file

FLIP = np.diag([-1.0, -1.0, 1.0])  # RAS <-> LPS


class Placed:
    """Values indexed [x, y, z] with each index axis's step (a column of `axes`, in mm, LPS)
    and the position of voxel 0."""

    def __init__(self, values, axes, origin):
        self.values = np.asarray(values, dtype=np.float64)
        self.axes = np.asarray(axes, dtype=np.float64)
        self.origin = np.asarray(origin, dtype=np.float64)


def from_itk(image):
    if image.GetDimension() != 3:
        return f"reads a {image.GetDimension()}-D image"
    if image.GetNumberOfComponentsPerPixel() != 1:
        return f"reads {image.GetNumberOfComponentsPerPixel()} samples a pixel (colour)"
    d = np.array(image.GetDirection()).reshape(3, 3) * np.array(image.GetSpacing())
    values = sitk.GetArrayFromImage(image).astype(np.float64).transpose(2, 1, 0)
    return Placed(values, d, image.GetOrigin())


def from_nibabel(img):
    a = img.affine
    values = np.asarray(img.get_fdata(dtype=np.float64))
    while values.ndim > 3 and values.shape[-1] == 1:
        values = values[..., 0]
    return Placed(values, FLIP @ a[:3, :3], FLIP @ a[:3, 3])


def aligned(ours, ref):
    """`ours` re-indexed as `ref` is (axes matched by direction, flipped where they point the
    other way), or a string saying why it cannot be."""
    if ours.values.ndim != 3 or ref.values.ndim != 3:
        return f"{ref.values.ndim}-D where we have 3-D"
    perm, flips = [], []
    for j in range(3):
        r = ref.axes[:, j]
        best = max(range(3), key=lambda i: abs(np.dot(ours.axes[:, i], r)))
        o = ours.axes[:, best]
        cos = np.dot(o, r) / (np.linalg.norm(o) * np.linalg.norm(r))
        if abs(cos) < 0.9999 or best in perm:
            return f"axis {j} {np.round(r, 4).tolist()} matches none of ours"
        perm.append(best)
        flips.append(cos < 0)
    values = ours.values.transpose(perm)
    origin = ours.origin.copy()
    axes = ours.axes[:, perm].copy()
    for j, flip in enumerate(flips):
        if flip:
            n = values.shape[j]
            values = np.flip(values, axis=j)
            origin = origin + axes[:, j] * (n - 1)
            axes[:, j] = -axes[:, j]
    return Placed(values, axes, origin)


def compare(ours, ref, value_tol=0.0):
    """None where `ref` places and values the volume as we do, else what differs."""
    a = aligned(ours, ref)
    if isinstance(a, str):
        return a
    if a.values.shape != ref.values.shape:
        return f"size {list(ref.values.shape)}, ours {list(a.values.shape)}"
    # A single slice's z step is each reader's convention (SpacingBetweenSlices, SliceThickness
    # or 1): its direction is compared, not its length.
    axes, ref_axes = a.axes.copy(), ref.axes.copy()
    for j in range(3):
        if a.values.shape[j] == 1:
            axes[:, j] /= np.linalg.norm(axes[:, j])
            ref_axes[:, j] /= np.linalg.norm(ref_axes[:, j])
    if not np.allclose(axes, ref_axes, rtol=0, atol=1e-4 * max(1.0, np.abs(ref.axes).max())):
        return f"steps {np.round(ref.axes, 5).tolist()}, ours {np.round(a.axes, 5).tolist()}"
    if not np.allclose(a.origin, ref.origin, rtol=0, atol=1e-3):
        return f"origin {np.round(ref.origin, 4).tolist()}, ours {np.round(a.origin, 4).tolist()}"
    worst = float(np.abs(a.values - ref.values).max()) if a.values.size else 0.0
    if worst > value_tol:
        return f"values differ by up to {worst}"
    return None


def itk(path):
    """SimpleITK's reading of a folder, through GDCM's series file names (its first series; a
    multi-frame file is read whole), or the one-line reason it refuses."""
    try:
        files = sorted(os.listdir(path))
        if len(files) == 1:
            # One file (a multi-frame one read whole): ImageFileReader; a single slice comes back
            # 2-D, and the series reader gives it its slice normal.
            image = sitk.ReadImage(os.path.join(path, files[0]))
            if image.GetDimension() == 3:
                return from_itk(image)
        if True:
            reader = sitk.ImageSeriesReader()
            names = reader.GetGDCMSeriesFileNames(path)
            if not names:
                return "finds no series"
            reader.SetFileNames(names)
            return from_itk(reader.Execute())
        return from_itk(sitk.ReadImage(path))
    except RuntimeError as e:
        lines = [l for l in str(e).strip().splitlines() if l.strip()]
        return "refuses: " + (lines[-1][:90] if lines else "error")


def dcm2niix(path, work):
    """dcm2niix's reading of the folder: its one NIfTI, or what it did instead."""
    if shutil.which("dcm2niix") is None:
        return "absent (apt-get install dcm2niix)"
    out = os.path.join(work, "dcm2niix")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(out)
    done = subprocess.run(["dcm2niix", "-o", out, "-f", "v%s", "-z", "n", "-b", "n", path],
                          capture_output=True, text=True)
    made = sorted(f for f in os.listdir(out) if f.endswith(".nii"))
    if not made:
        errs = [l for l in (done.stdout + done.stderr).splitlines() if "rror" in l or "nsupported" in l]
        return "writes nothing" + (f": {errs[0][:90]}" if errs else "")
    if len(made) > 1:
        return f"writes {len(made)} volumes"
    img = nib.load(os.path.join(out, made[0]))
    if img.ndim > 3 and img.shape[3] > 1:
        return f"writes a {img.ndim}-D {list(img.shape)} volume"
    return from_nibabel(img)


def pydicom_values(path):
    """One file's values as pydicom decodes them, rescaled, placed by its top-level attributes
    (a single slice: the z step 1, as ITK has it), or why not."""
    try:
        ds = pydicom.dcmread(path)
        a = ds.pixel_array.astype(np.float64)
    except Exception as e:  # pydicom raises many kinds
        return f"refuses: {str(e).splitlines()[0][:90]}"
    if a.ndim != 2 or "ImagePositionPatient" not in ds:
        return f"{a.ndim}-D array without a slice position"
    a = a * float(ds.get("RescaleSlope", 1)) + float(ds.get("RescaleIntercept", 0))
    iop = np.array(ds.ImageOrientationPatient, dtype=float)
    row, col = iop[:3], iop[3:]
    sy, sx = (float(v) for v in ds.PixelSpacing)
    axes = np.stack([row * sx, col * sy, np.cross(row, col)], axis=1)
    return Placed(a.T[:, :, None], axes, np.array(ds.ImagePositionPatient, dtype=float))


def vicinity_read(vicinity, folder, work):
    out = os.path.join(work, "ours.nrrd")
    if os.path.exists(out):
        os.remove(out)
    done = subprocess.run([vicinity, "convert", folder, "-o", out], capture_output=True, text=True)
    if done.returncode != 0:
        return done
    return from_itk(sitk.ReadImage(out))


def info_json(vicinity, folder):
    done = subprocess.run([vicinity, "info", folder, "--json", "-q"], capture_output=True, text=True)
    return json.loads(done.stdout) if done.returncode == 0 else None


# ------------------------------------------------------------------------------------- cases

def nib_data(name):
    return os.path.join(os.path.dirname(nib.__file__), "nicom", "tests", "data", name)


def folder_of(work, name, files):
    """A folder holding `files` (paths; a .gz is unpacked), as a user would point us at."""
    d = os.path.join(work, "in", name)
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    for f in files:
        base = os.path.basename(f)
        if base.endswith(".gz"):
            with gzip.open(f) as src, open(os.path.join(d, base[:-3]), "wb") as dst:
                dst.write(src.read())
        else:
            shutil.copy(f, os.path.join(d, base))
    return d


def phantom_slices(phantom):
    return [os.path.join(phantom, f) for f in ["I470", "I480", "I490", "I500"]]


def legacy_enhanced(work, phantom, rle):
    """A Legacy Converted Enhanced CT of the phantom's slices, made by highdicom (and compressed
    to RLE by pydicom, one fragment a frame)."""
    import highdicom
    from pydicom.uid import RLELossless
    slices = [pydicom.dcmread(f) for f in phantom_slices(phantom)]
    lce = highdicom.legacy.LegacyConvertedEnhancedCTImage(
        legacy_datasets=slices,
        series_instance_uid=highdicom.UID(),
        series_number=99,
        sop_instance_uid=highdicom.UID(),
        instance_number=1,
    )
    if rle:
        lce.compress(RLELossless)
    d = os.path.join(work, "in", "lce-ct-rle" if rle else "lce-ct")
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    lce.save_as(os.path.join(d, "LCE.dcm"), enforce_file_format=True)
    return d


def with_un_sequence(work, phantom):
    """The phantom series with a standard sequence sent as UN in every slice (its items in
    implicit VR, as a router that does not know it sends it)."""
    from pydicom.dataelem import RawDataElement
    from pydicom.filewriter import write_dataset
    from pydicom.filebase import DicomBytesIO
    d = os.path.join(work, "in", "un-sequence-series")
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    for path in phantom_slices(phantom):
        f = os.path.basename(path)
        ds = pydicom.dcmread(path)
        item = pydicom.Dataset()
        item.CodeValue, item.CodingSchemeDesignator, item.CodeMeaning = "T-D1100", "SRT", "Head"
        buf = DicomBytesIO()
        buf.is_little_endian, buf.is_implicit_VR = True, True
        write_dataset(buf, item)
        body = buf.getvalue()
        value = b"\xfe\xff\x00\xe0" + len(body).to_bytes(4, "little") + body
        # CTDIPhantomTypeCodeSequence, as pydicom-data's bad_sequence.dcm sends it; kept raw
        # (pydicom would otherwise turn the UN back into the dictionary's SQ).
        tag = 0x00189346
        ds[tag] = RawDataElement(pydicom.tag.Tag(tag), "UN", len(value), value, 0, False, True)
        pydicom.config.replace_un_with_known_vr = False
        try:
            ds.save_as(os.path.join(d, f))
        finally:
            pydicom.config.replace_un_with_known_vr = True
    return d


def rounded_orientation(work, phantom):
    """The phantom series turned oblique, its ImageOrientationPatient written to 3 decimals (a
    norm then off by 1.2e-3: ITK reads it, normalised)."""
    d = os.path.join(work, "in", "iop-3-decimals")
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    r, c = np.ones(3) / np.sqrt(3), np.array([-1.0, 1.0, 0.0]) / np.sqrt(2)
    n = np.cross(r, c)
    for k, path in enumerate(phantom_slices(phantom)):
        ds = pydicom.dcmread(path)
        ds.ImageOrientationPatient = [f"{v:.3f}" for v in [*r, *c]]
        ds.ImagePositionPatient = [f"{v:.6f}" for v in np.array([10.0, 20.0, 30.0]) + k * n]
        ds.save_as(os.path.join(d, os.path.basename(path)))
    return d


def cases(work, data):
    """(name, folder, expected): expected is "read" (checked against the references), "read
    beside strays" (checked against our reading of the series alone), or ("refused", words the
    error must hold)."""
    phantom = os.path.join(data, "dicom-head-phantom")
    t = get_testdata_file
    out = []

    def one(name, *files, expect="read"):
        out.append((name, folder_of(work, name, files), expect))

    for f in ["CT_small.dcm", "MR_small.dcm", "MR_small_implicit.dcm", "MR_small_bigendian.dcm",
              "MR_small_RLE.dcm", "MR_small_jp2klossless.dcm", "MR2_UNCI.dcm", "MR2_UNCR.dcm",
              "MR2_J2KR.dcm", "rtdose_1frame.dcm", "rtdose_rle_1frame.dcm", "bad_sequence.dcm",
              "explicit_VR-UN.dcm", "eCT_Supplemental.dcm"]:
        one(f, t(f))
    one("philips_mprage.dcm", nib_data("philips_mprage.dcm.gz"))
    one("decimal_rescale.dcm", nib_data("decimal_rescale.dcm"))
    one("MR_small_jpeg_ls_lossless.dcm", t("MR_small_jpeg_ls_lossless.dcm"),
        expect=("refused", ["not supported", "JPEG-LS"]))
    one("image_dfl.dcm", t("image_dfl.dcm"), expect=("refused", ["1.2.840.10008.1.2.1.99"]))
    one("MR_truncated.dcm", t("MR_truncated.dcm"), expect=("refused", ["truncated"]))
    one("emri_small.dcm", t("emri_small.dcm"), expect=("refused", ["without a position"]))
    one("UN_sequence.dcm", t("UN_sequence.dcm"), expect=("refused", ["without an image"]))
    one("examples_palette.dcm", t("examples_palette.dcm"), expect=("refused", ["colour images"]))
    one("liver.dcm (SEG)", t("liver.dcm"), expect=("refused", ["segmentations"]))
    one("MOSAIC 0.dcm 1.dcm", nib_data("0.dcm"), nib_data("1.dcm"),
        expect=("refused", ["MOSAIC", "dcm2niix"]))
    one("siemens_dwi_0.dcm (MOSAIC)", nib_data("siemens_dwi_0.dcm.gz"),
        expect=("refused", ["MOSAIC"]))
    # Stray files beside good series (issue 29, item 2): each must read as it does alone.
    # (SimpleITK reads the folder's first series, dcm2niix every one: checked against our reading
    # of CT_small alone.)
    one("CT_small + 4 unreadable", t("CT_small.dcm"), t("image_dfl.dcm"), t("MR_truncated.dcm"),
        t("rtplan_truncated.dcm"), t("SC_rgb_small_odd.dcm"), expect="read beside strays")
    one("phantom + deflated, truncated MR", *phantom_slices(phantom),
        t("image_dfl.dcm"), t("MR_truncated.dcm"))
    out.append(("LCE CT (highdicom)", legacy_enhanced(work, phantom, False), "read"))
    out.append(("LCE CT RLE (highdicom, pydicom)", legacy_enhanced(work, phantom, True), "read"))
    out.append(("phantom, UN sequence in every slice", with_un_sequence(work, phantom), "read"))
    out.append(("phantom oblique, orientation to 3 decimals", rounded_orientation(work, phantom),
                "read"))
    return out


def check(vicinity, work, data):
    """Runs every case; returns rows (case, reader, what it does, verdict) and the versions."""
    os.makedirs(work, exist_ok=True)
    rows = []
    if shutil.which("dcm2niix") is None and os.environ.get("CI"):
        rows.append(("(all)", "dcm2niix", "absent", "FAIL: CI must install dcm2niix"))
    ours_by_case = {}
    for name, folder, expect in cases(work, data):
        ours = vicinity_read(vicinity, folder, work)
        files = sorted(os.listdir(folder))
        single = os.path.join(folder, files[0]) if len(files) == 1 else None
        refs = {
            "SimpleITK": itk(folder),
            "dcm2niix": dcm2niix(folder, work),
        }
        if single:
            refs["pydicom"] = pydicom_values(single)
        if isinstance(ours, subprocess.CompletedProcess):
            msg = ours.stderr.strip().replace(folder, "…")
            if isinstance(expect, str):
                rows.append((name, "vicinity", f"refuses: {msg}", "FAIL: expected to read"))
            else:
                words = expect[1]
                ok = ours.returncode == 2 and "\n" not in msg and all(w in msg for w in words)
                rows.append((name, "vicinity", "refuses: " + msg.split(": ", 2)[-1][:110],
                             "ok" if ok else f"FAIL: not one line with {words}, exit 2"))
            for ref, got in refs.items():
                rows.append((name, ref, describe(got), "-"))
            continue
        ours_by_case[name] = ours
        if not isinstance(expect, str):
            rows.append((name, "vicinity", f"reads {list(ours.values.shape)}",
                         f"FAIL: expected a refusal with {expect[1]}"))
            continue
        rows.append((name, "vicinity", f"reads {list(ours.values.shape)}", "ok"))
        agreed = 0
        for ref, got in refs.items():
            if isinstance(got, str):
                rows.append((name, ref, got, "-"))
                continue
            # dcm2niix keeps the rescale as NIfTI's float32 scl_slope: its values are exact to
            # float32's 2^-24 of their range, no closer.
            tol = 2**-23 * float(np.abs(got.values).max()) if ref == "dcm2niix" else 0.0
            problem = compare(ours, got, tol)
            agreed += problem is None
            rows.append((name, ref, f"reads {list(got.values.shape)}",
                         "agrees" if problem is None else f"FAIL: {problem}"))
        if agreed == 0 and expect == "read":
            rows.append((name, "(any)", "no reference reads it", "FAIL: nothing to check against"))
    # A series beside stray files reads as it does alone, and `info` names each unreadable
    # file; the Legacy Converted Enhanced CT reads as the series it was made from.
    phantom = vicinity_read(vicinity, os.path.join(data, "dicom-head-phantom"), work)
    for name, alone, what in [
        ("CT_small + 4 unreadable", ours_by_case.get("CT_small.dcm"), "CT_small alone"),
        ("phantom + deflated, truncated MR", phantom, "the phantom series alone"),
        ("LCE CT (highdicom)", phantom, "the series it was made from"),
        ("LCE CT RLE (highdicom, pydicom)", phantom, "the series it was made from"),
    ]:
        got = ours_by_case.get(name)
        problem = "not read" if got is None or alone is None else compare(got, alone)
        rows.append((name, "vicinity", f"as {what}",
                     "agrees" if problem is None else f"FAIL: {problem}"))
    for name, unreadable in [("CT_small + 4 unreadable", 3), ("phantom + deflated, truncated MR", 2)]:
        listed = info_json(vicinity, os.path.join(work, "in", name))
        n = len(listed["unreadable"]) if listed else -1
        rows.append((name, "vicinity info", f"names {n} unreadable files",
                     "ok" if n == unreadable else f"FAIL: {unreadable} are unreadable"))
    return rows


def describe(got):
    return got if isinstance(got, str) else f"reads {list(got.values.shape)}"


def versions():
    v = []
    if shutil.which("dcm2niix"):
        d = subprocess.run(["dcm2niix", "-v"], capture_output=True, text=True)
        v = (d.stdout + d.stderr).strip().splitlines()
    return {"SimpleITK": sitk.Version_VersionString(), "pydicom": pydicom.__version__,
            "nibabel": nib.__version__, "dcm2niix": v[-1] if v else "?"}
