//! Outputs that land where ITK (3D Slicer, ParaView, SimpleITK) places the input, for headers
//! whose meaning the formats leave to the reader: a NRRD without `space`, NIfTI's choice between
//! qform and sform, its units, codes and scaling, NRRD `axis mins`, and output names the readers
//! open by name. Each expected value is derived here from ITK's rules (`itkNiftiImageIO`,
//! `itkNrrdImageIO`, teem's `nrrdOriginCalculate`); `tests/crosscheck` checks the same cases
//! against SimpleITK, nibabel and pynrrd themselves.

use std::path::Path;

use vicinity::io;
use vicinity::{Geometry, Samples, Volume};

/// A NIfTI-1 header field to set: byte offset and little-endian bytes.
enum F {
    I16(usize, i16),
    F32(usize, f32),
    U8(usize, u8),
}

const QFORM_CODE: usize = 252;
const SFORM_CODE: usize = 254;
const PIXDIM: usize = 76;
const QUATERN: usize = 256;
const QOFFSET: usize = 268;
const SROW: usize = 280;
const SCL_SLOPE: usize = 112;
const SCL_INTER: usize = 116;
const XYZT_UNITS: usize = 123;

/// A single-file NIfTI-1 of 2×3×4 int16 samples 0..24, pixdim (0.5, 0.75, 2), with `fields`.
fn nifti(fields: &[F]) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let mut put = |at: usize, b: &[u8]| h[at..at + b.len()].copy_from_slice(b);
    put(0, &348i32.to_le_bytes());
    for (i, d) in [3i16, 2, 3, 4, 1, 1, 1, 1].iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    put(70, &4i16.to_le_bytes());
    put(72, &16i16.to_le_bytes());
    for (i, p) in [1.0f32, 0.5, 0.75, 2.0].iter().enumerate() {
        put(PIXDIM + 4 * i, &p.to_le_bytes());
    }
    put(108, &352f32.to_le_bytes());
    put(344, b"n+1\0");
    for f in fields {
        match *f {
            F::I16(at, v) => put(at, &v.to_le_bytes()),
            F::F32(at, v) => put(at, &v.to_le_bytes()),
            F::U8(at, v) => put(at, &[v]),
        }
    }
    for i in 0..24i16 {
        h.extend_from_slice(&i.to_le_bytes());
    }
    h
}

/// The sform rows as fields.
fn srow(rows: [[f32; 4]; 3]) -> Vec<F> {
    let mut out = Vec::new();
    for (r, row) in rows.iter().enumerate() {
        for (c, &x) in row.iter().enumerate() {
            out.push(F::F32(SROW + 16 * r + 4 * c, x));
        }
    }
    out
}

/// A qform: a quarter turn about z (quaternion d = sin 45°) at offset (1, 2, 3).
fn qform_quarter_turn(code: i16) -> Vec<F> {
    vec![
        F::I16(QFORM_CODE, code),
        F::F32(QUATERN + 8, std::f32::consts::FRAC_1_SQRT_2),
        F::F32(QOFFSET, 1.0),
        F::F32(QOFFSET + 4, 2.0),
        F::F32(QOFFSET + 8, 3.0),
    ]
}

/// An sform: the identity scaled by pixdim at (10, 20, 30).
fn sform_identity(code: i16) -> Vec<F> {
    let mut f = srow([
        [0.5, 0.0, 0.0, 10.0],
        [0.0, 0.75, 0.0, 20.0],
        [0.0, 0.0, 2.0, 30.0],
    ]);
    f.push(F::I16(SFORM_CODE, code));
    f
}

fn read_nifti(dir: &Path, name: &str, fields: &[F]) -> vicinity::Result<Volume> {
    let p = dir.join(name);
    std::fs::write(&p, nifti(fields)).unwrap();
    io::read(&p)
}

/// The NIfTI-1 header fields a written file holds: (qform code, sform code, srow, pixdim).
fn written_header(path: &Path) -> (i16, i16, [[f32; 4]; 3], [f32; 4]) {
    let b = std::fs::read(path).unwrap();
    let i16_at = |at: usize| i16::from_le_bytes([b[at], b[at + 1]]);
    let f32_at = |at: usize| f32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let rows = std::array::from_fn(|r| std::array::from_fn(|c| f32_at(SROW + 16 * r + 4 * c)));
    let pixdim = std::array::from_fn(|i| f32_at(PIXDIM + 4 * i));
    (i16_at(QFORM_CODE), i16_at(SFORM_CODE), rows, pixdim)
}

fn assert_close(a: [f64; 3], b: [f64; 3], what: &str) {
    for i in 0..3 {
        assert!((a[i] - b[i]).abs() < 1e-6, "{what}: {a:?} vs {b:?}");
    }
}

/// Case 1: a NRRD with no `space` (ITK: LPS) written as NIfTI (RAS) has x and y negated in its
/// sform; before, it was written as if the NRRD were RAS, so ITK saw it mirrored.
#[test]
fn a_nrrd_without_space_is_lps_in_a_nifti() {
    let dir = tempfile::tempdir().unwrap();
    for (name, space_line) in [
        ("none", "space dimension: 3\n"),
        ("scanner", "space: scanner-xyz\n"),
    ] {
        let nrrd = dir.path().join(format!("{name}.nrrd"));
        let header = format!(
            "NRRD0005\ntype: uint8\ndimension: 3\n{space_line}sizes: 2 3 4\nspace directions: (2,0,0) (0,3,0) (0,0,4)\nspace origin: (1,2,3)\nencoding: raw\n\n"
        );
        let mut bytes = header.into_bytes();
        bytes.extend(0..24u8);
        std::fs::write(&nrrd, bytes).unwrap();
        let v = io::read(&nrrd).unwrap();
        let nii = dir.path().join(format!("{name}.nii"));
        io::write(&nii, &v, false).unwrap();
        let (_, sform_code, rows, _) = written_header(&nii);
        assert_eq!(sform_code, 1);
        assert_eq!(
            rows,
            [
                [-2.0, 0.0, 0.0, -1.0],
                [0.0, -3.0, 0.0, -2.0],
                [0.0, 0.0, 4.0, 3.0]
            ],
            "{name}"
        );
        // Back from the NIfTI: the same place in LPS.
        let back = io::geometry_in(&io::read(&nii).unwrap().geometry, "LPS");
        assert_close(back.origin, [1.0, 2.0, 3.0], name);
        assert_close(back.axes[0], [1.0, 0.0, 0.0], name);
    }
}

/// Case 1 (NIfTI in, NIfTI out): a NIfTI with neither qform nor sform is ITK's identity in LPS
/// at the origin, and is written back with neither, so every reader places both alike.
#[test]
fn a_nifti_without_transform_is_written_without_one() {
    let dir = tempfile::tempdir().unwrap();
    let v = read_nifti(dir.path(), "m1.nii", &[]).unwrap();
    let g = &v.geometry;
    assert_eq!(g.spacing, [0.5, 0.75, 2.0]);
    assert_eq!(g.origin, [0.0; 3]);
    assert_eq!(g.axes, Geometry::default().axes);
    assert_eq!(g.space.as_deref(), Some("left-posterior-superior"));
    assert_eq!(g.nifti_codes, Some([0, 0]));
    let out = dir.path().join("out.nii");
    io::write(&out, &v, false).unwrap();
    let (q, s, rows, pixdim) = written_header(&out);
    assert_eq!((q, s), (0, 0));
    assert_eq!(rows, [[0.0; 4]; 3]);
    assert_eq!(&pixdim[1..], &[0.5, 0.75, 2.0]);
}

/// Case 5: a sheared sform is passed over for the qform (ITK), and refused without one.
#[test]
fn a_sheared_sform_gives_way_to_the_qform() {
    let dir = tempfile::tempdir().unwrap();
    let mut fields = srow([
        [0.5, 0.3, 0.0, 10.0],
        [0.0, 0.75, 0.0, 20.0],
        [0.0, 0.0, 2.0, 30.0],
    ]);
    fields.push(F::I16(SFORM_CODE, 1));
    let e = read_nifti(dir.path(), "shear.nii", &fields).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("shear.nii") && text.contains("sheared") && !text.contains('\n'),
        "{text}"
    );
    fields.extend(qform_quarter_turn(1));
    let g = read_nifti(dir.path(), "shear-q.nii", &fields)
        .unwrap()
        .geometry;
    // The qform's quarter turn about z: i along +y, j along −x (RAS), at (1, 2, 3).
    assert_close(g.axes[0], [0.0, 1.0, 0.0], "i");
    assert_close(g.axes[1], [-1.0, 0.0, 0.0], "j");
    assert_close(g.origin, [1.0, 2.0, 3.0], "origin");
    assert_eq!(g.spacing, [0.5, 0.75, 2.0]);
}

/// Which form ITK uses when both are set: the sform when its code is scanner (1) or there is no
/// qform; the qform when the sform names another space and the two differ.
#[test]
fn the_form_chosen_is_itks() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(i16, i16, [f64; 3]); 4] = [
        (1, 1, [10.0, 20.0, 30.0]),
        (1, 4, [1.0, 2.0, 3.0]),
        (0, 4, [10.0, 20.0, 30.0]),
        (2, 0, [1.0, 2.0, 3.0]),
    ];
    for (q, s, origin) in cases {
        let mut fields = if q > 0 { qform_quarter_turn(q) } else { vec![] };
        if s > 0 {
            fields.extend(sform_identity(s));
        }
        let g = read_nifti(dir.path(), "forms.nii", &fields)
            .unwrap()
            .geometry;
        assert_close(g.origin, origin, &format!("qform {q} sform {s}"));
        assert_eq!(g.nifti_codes, Some([q, s]));
    }
}

/// Case 8: the qform and sform codes (MNI152 = 4, aligned = 2) survive a NIfTI round trip.
#[test]
fn xform_codes_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    for (q, s) in [(1, 4), (2, 0), (0, 2), (1, 1)] {
        let mut fields = if q > 0 { qform_quarter_turn(q) } else { vec![] };
        if s > 0 {
            fields.extend(sform_identity(s));
        }
        let v = read_nifti(dir.path(), "codes.nii", &fields).unwrap();
        let out = dir.path().join("codes-out.nii");
        io::write(&out, &v, false).unwrap();
        let (wq, ws, _, _) = written_header(&out);
        assert_eq!((wq, ws), (q, s), "codes {q} {s}");
        let back = io::read(&out).unwrap().geometry;
        assert_close(back.origin, v.geometry.origin, "origin");
        // Into another format and back, the codes are not carried: scanner again.
        let nrrd = dir.path().join("codes.nrrd");
        io::write(&nrrd, &v, false).unwrap();
        assert_eq!(io::read(&nrrd).unwrap().geometry.nifti_codes, None);
    }
}

/// Case 6: lengths in metres or microns (xyzt_units) are converted to mm, spacing and origin.
#[test]
fn nifti_units_become_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    for (code, scale) in [
        (0u8, 1.0),
        (1, 1000.0),
        (2, 1.0),
        (3, 0.001),
        (3 | 8, 0.001),
    ] {
        let mut fields = sform_identity(1);
        fields.push(F::U8(XYZT_UNITS, code));
        let g = read_nifti(dir.path(), "units.nii", &fields)
            .unwrap()
            .geometry;
        assert_close(
            g.spacing,
            [0.5 * scale, 0.75 * scale, 2.0 * scale],
            &format!("units {code}"),
        );
        assert_close(
            g.origin,
            [10.0 * scale, 20.0 * scale, 30.0 * scale],
            "origin",
        );
    }
}

/// Case 7: a scl_slope that is 0 or not finite means no scaling (nifti1_io, nibabel); a slope
/// with an intercept that is not finite scales without it.
#[test]
fn a_slope_that_is_not_finite_means_no_scaling() {
    let dir = tempfile::tempdir().unwrap();
    let raw: Vec<f64> = (0..24).map(f64::from).collect();
    for slope in [f32::NAN, f32::INFINITY, 0.0] {
        let v = read_nifti(
            dir.path(),
            "nan.nii",
            &[F::F32(SCL_SLOPE, slope), F::F32(SCL_INTER, 5.0)],
        )
        .unwrap();
        assert!(matches!(v.samples(), Samples::I16(_)), "slope {slope}");
        assert_eq!(v.samples().to_f64(), raw, "slope {slope}");
    }
    let v = read_nifti(
        dir.path(),
        "inter.nii",
        &[F::F32(SCL_SLOPE, 2.0), F::F32(SCL_INTER, f32::NAN)],
    )
    .unwrap();
    let doubled: Vec<f64> = raw.iter().map(|x| 2.0 * x).collect();
    assert_eq!(v.samples().to_f64(), doubled);
}

/// Case 10: a NRRD's `axis mins` place it where teem and ITK do: half a spacing past the min
/// for cell-centred samples (the default), at the min for node-centred ones.
#[test]
fn nrrd_axis_mins_give_the_origin() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "spacings: 2 3 4\naxis mins: 10 20 30\n",
            [11.0, 21.5, 32.0],
            [2.0, 3.0, 4.0],
        ),
        (
            "spacings: 2 3 4\naxis mins: 10 20 30\ncenters: node cell node\n",
            [10.0, 21.5, 30.0],
            [2.0, 3.0, 4.0],
        ),
        // Without spacings the maxs give the step for the origin (ITK keeps spacing 1).
        (
            "axis mins: 10 20 30\naxis maxs: 14 26 38\n",
            [11.0, 21.0, 31.0],
            [1.0, 1.0, 1.0],
        ),
        ("axis mins: 10 20 30\n", [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),
    ];
    for (fields, origin, spacing) in cases {
        let p = dir.path().join("mins.nrrd");
        let mut bytes =
            format!("NRRD0005\ntype: uint8\ndimension: 3\nsizes: 2 3 4\nencoding: raw\n{fields}\n")
                .into_bytes();
        bytes.extend(0..24u8);
        std::fs::write(&p, bytes).unwrap();
        let g = io::read(&p).unwrap().geometry;
        assert_close(g.origin, origin, fields);
        assert_close(g.spacing, spacing, fields);
    }
}

/// Case 4: every output name opens by that name: no gzip-wrapped `.nrrd.gz`, no gzip under
/// `.nii`; a `.nii.gz` is whole-file gzip.
#[test]
fn output_names_open_as_what_they_hold() {
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::from_samples([2, 2, 2], Samples::U8(vec![1; 8])).unwrap();
    let e = io::write(&dir.path().join("x.nrrd.gz"), &v, false).unwrap_err();
    assert!(e.to_string().contains("--gzip"), "{e}");
    let e = io::write(&dir.path().join("x.nii"), &v, true).unwrap_err();
    assert!(e.to_string().contains(".nii.gz"), "{e}");
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
    let gz = dir.path().join("x.nii.gz");
    io::write(&gz, &v, false).unwrap();
    assert_eq!(&std::fs::read(&gz).unwrap()[..2], &[0x1f, 0x8b]);
    let nrrd = dir.path().join("x.nrrd");
    io::write(&nrrd, &v, true).unwrap();
    let text = std::fs::read(&nrrd).unwrap();
    assert!(text.starts_with(b"NRRD") && text.windows(14).any(|w| w == b"encoding: gzip"));
}

/// Case 5 (any format): sheared axes are never written; the run is refused before it starts.
#[test]
fn sheared_axes_are_not_written() {
    let dir = tempfile::tempdir().unwrap();
    let mut v = Volume::from_samples([2, 2, 2], Samples::U8(vec![1; 8])).unwrap();
    let (c, s) = (0.8f64, 0.6f64);
    v.geometry.axes[1] = [s, c, 0.0];
    for name in ["s.nrrd", "s.nii", "s.mha"] {
        let e = io::write(&dir.path().join(name), &v, false).unwrap_err();
        assert!(e.to_string().contains("not orthogonal"), "{name}: {e}");
    }
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
}
