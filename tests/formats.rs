//! Writers and the MetaImage reader: every type through every format and back; the same volume
//! as NRRD, NIfTI and MetaImage giving identical samples, geometry and light volumes; 4-D frames;
//! malformed MetaImage files refused with the file named; byte-level mutations never panic.

mod common;

use std::path::{Path, PathBuf};

use common::{all_types, Rng};
use vicinity::io::{self, geometry_in, ReadOptions};
use vicinity::{Error, Geometry, Params, Radius, Samples, Volume};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

/// Geometry whose every number is exact in float32 (NIfTI-1 stores float32): a quarter turn about
/// z, with the third axis flipped (a left-handed grid, qfac = −1), in DICOM's LPS frame.
fn exact_geometry() -> Geometry {
    Geometry {
        spacing: [0.5, 1.25, 3.0],
        origin: [-10.5, 20.25, 3.0],
        axes: [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
        space: Some("left-posterior-superior".into()),
        nifti_codes: None,
    }
}

/// Geometry with a general rotation (0.6, 0.8): exact in f64, not in float32.
fn rotated_geometry() -> Geometry {
    let (c, s) = (0.6f64, 0.8f64);
    Geometry {
        spacing: [0.7, 1.1, 2.3],
        origin: [-10.1, 20.3, 3.7],
        axes: [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]],
        space: Some("right-anterior-superior".into()),
        nifti_codes: None,
    }
}

/// Compares geometry in the RAS frame; `tol` 0 asks for equality.
fn assert_same_place(a: &Geometry, b: &Geometry, tol: f64, what: &str) {
    let (a, b) = (
        geometry_in(a, "right-anterior-superior"),
        geometry_in(b, "right-anterior-superior"),
    );
    let close = |x: f64, y: f64| (x - y).abs() <= tol * x.abs().max(1.0);
    for i in 0..3 {
        assert!(
            close(a.spacing[i], b.spacing[i]),
            "{what}: spacing {a:?} vs {b:?}"
        );
        assert!(
            close(a.origin[i], b.origin[i]),
            "{what}: origin {a:?} vs {b:?}"
        );
        for j in 0..3 {
            assert!(
                close(a.axes[i][j], b.axes[i][j]),
                "{what}: axes {a:?} vs {b:?}"
            );
        }
    }
}

const OUTPUTS: [&str; 7] = [
    "v.nrrd", "v-z.nrrd", "v.nii", "v.nii.gz", "v.mha", "v.mhd", "v-z.mha",
];

fn write_as(dir: &Path, name: &str, v: &Volume) -> PathBuf {
    let p = dir.join(name);
    // "-z" names ask for compression where the extension cannot (NRRD's gzip encoding,
    // MetaImage's zlib).
    io::write(&p, v, name.contains("-z")).unwrap();
    p
}

#[test]
fn every_type_through_every_format_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [5, 3, 4];
    for samples in all_types(60) {
        let v = Volume::new(dims, samples, exact_geometry()).unwrap();
        for name in OUTPUTS {
            let p = write_as(dir.path(), name, &v);
            let back = io::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
            let what = format!("{name} {:?}", v.samples().scalar_type());
            assert_eq!(back.dims(), dims, "{what}");
            assert_eq!(back.samples(), v.samples(), "{what}");
            assert_same_place(&back.geometry, &v.geometry, 0.0, &what);
        }
    }
}

#[test]
fn general_geometry_keeps_float32_precision_in_nifti_and_full_precision_elsewhere() {
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::new([4, 3, 2], all_types(24).remove(3), rotated_geometry()).unwrap();
    for name in OUTPUTS {
        let back = io::read(&write_as(dir.path(), name, &v)).unwrap();
        // Float32 has 24 bits: a relative 2^-23 per number, a few of them per derived value.
        // NRRD and MetaImage print shortest round-trip decimals of f64; NRRD's axes come back
        // from spacing × direction products, within a few units in the last place.
        let tol = if name.contains(".nii") { 4e-7 } else { 1e-15 };
        assert_same_place(&back.geometry, &v.geometry, tol, name);
        assert_eq!(back.samples(), v.samples(), "{name}");
    }
}

#[test]
fn nifti_qform_alone_places_the_volume_like_the_sform() {
    // The writer stores both; a reader that only has the qform must land in the same place.
    let dir = tempfile::tempdir().unwrap();
    for g in [exact_geometry(), rotated_geometry()] {
        let v = Volume::new([3, 3, 3], Samples::U8(vec![1; 27]), g.clone()).unwrap();
        let p = dir.path().join("q.nii");
        io::write(&p, &v, false).unwrap();
        let mut bytes = std::fs::read(&p).unwrap();
        assert_eq!(
            i16::from_le_bytes([bytes[252], bytes[253]]),
            1,
            "qform_code"
        );
        bytes[254..256].copy_from_slice(&0i16.to_le_bytes()); // sform_code = 0
        std::fs::write(&p, &bytes).unwrap();
        let back = io::read(&p).unwrap();
        assert_same_place(&back.geometry, &g, 4e-7, "qform");
    }
}

#[test]
fn one_volume_in_three_formats_gives_identical_light_volumes() {
    // The real CT head, placed with float32-exact geometry, written as NRRD, NIfTI and MetaImage:
    // read back, every copy has the original samples and geometry, and the same light volume.
    let dir = tempfile::tempdir().unwrap();
    let mut head = io::read(&data("headsq.nrrd")).unwrap();
    head.geometry = Geometry {
        spacing: [3.25, 3.25, 1.5],
        ..exact_geometry()
    };
    let params = Params {
        directions: 42,
        radius: Radius::Voxels(12.0),
        backend: vicinity::Backend::Cpu,
        ..Params::default()
    };
    let reference = vicinity::compute(&head, &params).unwrap();
    for name in ["h.nrrd", "h.nii.gz", "h.mha", "h-z.mhd"] {
        let back = io::read(&write_as(dir.path(), name, &head)).unwrap();
        assert_eq!(back.samples(), head.samples(), "{name}");
        assert_same_place(&back.geometry, &head.geometry, 0.0, name);
        let light = vicinity::compute(&back, &params).unwrap();
        assert_eq!(light.values, reference.values, "{name}");
        // The light volume itself goes out and comes back in each format, geometry included.
        let out = dir.path().join(format!("light-{name}"));
        io::write(&out, &light.clone().into_volume().unwrap(), false).unwrap();
        let read = io::read(&out).unwrap();
        assert_eq!(
            read.samples(),
            &Samples::F32(reference.values.clone()),
            "{name}"
        );
        assert_same_place(&read.geometry, &head.geometry, 0.0, name);
    }
}

/// A MetaImage header followed by `data` (LOCAL), with `extra` lines before ElementDataFile.
fn mha(ndims: usize, sizes: &str, ty: &str, extra: &str, data: &[u8]) -> Vec<u8> {
    [
        format!("ObjectType = Image\nNDims = {ndims}\nDimSize = {sizes}\nElementType = {ty}\n{extra}ElementDataFile = LOCAL\n").into_bytes(),
        data.to_vec(),
    ]
    .concat()
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

#[test]
fn metaimage_fields_as_itk_writes_them() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.mha");
    let values: Vec<u16> = (0..24).map(|k| k * 1000 + 7).collect();
    let be: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    // Big-endian, CRLF line ends, a general direction matrix (axis i along (0.6, 0.8, 0)).
    let header = "ObjectType = Image\r\nNDims = 3\r\nBinaryData = True\r\nBinaryDataByteOrderMSB = True\r\nCompressedData = False\r\nTransformMatrix = 0.6 0.8 0 -0.8 0.6 0 0 0 1\r\nOffset = 1.5 -2 30\r\nElementSpacing = 0.5 0.75 2\r\nDimSize = 4 3 2\r\nElementType = MET_USHORT\r\nElementDataFile = LOCAL\r\n";
    std::fs::write(&p, [header.as_bytes(), &be].concat()).unwrap();
    let v = io::read(&p).unwrap();
    assert_eq!(v.dims(), [4, 3, 2]);
    assert_eq!(v.samples(), &Samples::U16(values.clone()));
    assert_eq!(v.geometry.spacing, [0.5, 0.75, 2.0]);
    assert_eq!(v.geometry.origin, [1.5, -2.0, 30.0]);
    assert_eq!(v.geometry.axes[0], [0.6, 0.8, 0.0]);
    assert_eq!(v.geometry.axes[1], [-0.8, 0.6, 0.0]);
    assert_eq!(v.geometry.space.as_deref(), Some("left-posterior-superior"));
    // Detached data beside a .mhd, zlib-compressed, and HeaderSize skipping a prefix.
    let le: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.path().join("d.zraw"), zlib(&le)).unwrap();
    let h = "NDims = 3\nDimSize = 4 3 2\nElementType = MET_USHORT\nCompressedData = True\nElementDataFile = d.zraw\n";
    std::fs::write(dir.path().join("d.mhd"), h).unwrap();
    assert_eq!(
        io::read(&dir.path().join("d.mhd")).unwrap().samples(),
        &Samples::U16(values.clone())
    );
    std::fs::write(dir.path().join("s.raw"), [&[9u8; 10][..], &le].concat()).unwrap();
    let h = "NDims = 3\nDimSize = 4 3 2\nElementType = MET_USHORT\nHeaderSize = 10\nElementDataFile = s.raw\n";
    std::fs::write(dir.path().join("s.mhd"), h).unwrap();
    assert_eq!(
        io::read(&dir.path().join("s.mhd")).unwrap().samples(),
        &Samples::U16(values.clone())
    );
    let h = "NDims = 3\nDimSize = 4 3 2\nElementType = MET_USHORT\nHeaderSize = -1\nElementDataFile = s.raw\n";
    std::fs::write(dir.path().join("t.mhd"), h).unwrap();
    assert_eq!(
        io::read(&dir.path().join("t.mhd")).unwrap().samples(),
        &Samples::U16(values)
    );
}

#[test]
fn four_d_series_need_a_frame_and_give_the_chosen_one() {
    let dir = tempfile::tempdir().unwrap();
    let frame = |k: u8| -> Vec<u8> { (0..8).map(|i| k * 10 + i).collect() };
    let all: Vec<u8> = (0..3).flat_map(frame).collect();
    // MetaImage, plain and compressed; NIfTI built from a 3-frame header.
    let plain = dir.path().join("f.mha");
    std::fs::write(&plain, mha(4, "2 2 2 3", "MET_UCHAR", "", &all)).unwrap();
    let packed = dir.path().join("fz.mha");
    std::fs::write(
        &packed,
        mha(
            4,
            "2 2 2 3",
            "MET_UCHAR",
            "CompressedData = True\n",
            &zlib(&all),
        ),
    )
    .unwrap();
    let one = Volume::from_samples([2, 2, 2], Samples::U8(frame(0))).unwrap();
    let nii = dir.path().join("f.nii");
    io::write(&nii, &one, false).unwrap();
    let mut b = std::fs::read(&nii).unwrap();
    b[40..42].copy_from_slice(&4i16.to_le_bytes());
    b[48..50].copy_from_slice(&3i16.to_le_bytes());
    b.truncate(352);
    b.extend_from_slice(&all);
    std::fs::write(&nii, &b).unwrap();
    // NRRD (issue 29: 4-D was refused): frames the slowest axis, no kinds; and a "list" axis
    // first (each voxel's three values together, as DWI gradients are stored) under a space
    // direction "none".
    let nrrd4 = dir.path().join("f.nrrd");
    let head = "NRRD0004\ntype: uint8\ndimension: 4\nsizes: 2 2 2 3\nencoding: raw\n\n";
    std::fs::write(&nrrd4, [head.as_bytes(), &all].concat()).unwrap();
    let listed = dir.path().join("list.nrrd");
    let head = "NRRD0005\ntype: uint8\ndimension: 4\nsizes: 3 2 2 2\nkinds: list domain domain \
                domain\nspace: left-posterior-superior\nspace directions: none (1,0,0) (0,1,0) \
                (0,0,1)\nencoding: raw\n\n";
    let interleaved: Vec<u8> = (0..8)
        .flat_map(|i| (0..3).map(move |k| frame(k)[i]))
        .collect();
    std::fs::write(&listed, [head.as_bytes(), &interleaved].concat()).unwrap();
    for p in [&plain, &packed, &nii, &nrrd4, &listed] {
        let err = io::read(p).unwrap_err().to_string();
        assert!(
            err.contains("3 frames") && err.contains("ReadOptions.frame"),
            "{err}"
        );
        for k in 0..3u8 {
            let opts = ReadOptions {
                frame: Some(k as usize),
                ..ReadOptions::default()
            };
            let v = io::read_with(p, &opts).unwrap();
            assert_eq!(v.samples(), &Samples::U8(frame(k)), "{p:?} frame {k}");
        }
        let opts = ReadOptions {
            frame: Some(3),
            ..ReadOptions::default()
        };
        let err = io::read_with(p, &opts).unwrap_err().to_string();
        assert!(
            err.contains("ReadOptions.frame 3") && err.contains("0 to 2"),
            "{err}"
        );
    }
    // A 3-D file takes --frame 0 and refuses --frame 1, NRRD as NIfTI (it refused --frame).
    let flat = dir.path().join("flat.nii");
    io::write(&flat, &one, false).unwrap();
    let with = |k| ReadOptions {
        frame: Some(k),
        ..ReadOptions::default()
    };
    assert!(io::read_with(&flat, &with(0)).is_ok());
    assert!(io::read_with(&flat, &with(1)).is_err());
    assert!(io::read_with(&data("headsq.nrrd"), &with(0)).is_ok());
    let err = io::read_with(&data("headsq.nrrd"), &with(1)).unwrap_err();
    assert!(err.to_string().contains("holds 1 frame (0 to 0)"), "{err}");
}

fn expect_format_error(p: &Path, bytes: &[u8], needle: &str, what: &str) {
    std::fs::write(p, bytes).unwrap();
    match io::read(p) {
        Err(Error::Format { path, message }) => {
            assert!(
                message.contains(needle),
                "{what}: {message:?} lacks {needle:?}"
            );
            assert!(path.starts_with(p.parent().unwrap()), "{what}: {path:?}");
        }
        Err(Error::Io { path, .. }) => assert!(needle == "io", "{what}: io error on {path:?}"),
        other => panic!("{what}: {other:?}"),
    }
}

#[test]
fn malformed_metaimage_is_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mha");
    let data = [1u8; 24];
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "truncated",
            mha(3, "2 3 4", "MET_UCHAR", "", &data[..20]),
            "truncated",
        ),
        (
            "sizes too few",
            mha(3, "2 3", "MET_UCHAR", "", &data),
            "DimSize",
        ),
        (
            "size zero",
            mha(3, "2 0 4", "MET_UCHAR", "", &data),
            "DimSize",
        ),
        (
            "size absurd",
            mha(3, "100000 100000 100000", "MET_UCHAR", "", &data),
            "voxels",
        ),
        (
            "unknown type",
            mha(3, "2 3 4", "MET_LONG_LONG", "", &data),
            "not supported",
        ),
        (
            "rgb",
            mha(
                3,
                "2 3 4",
                "MET_UCHAR",
                "ElementNumberOfChannels = 3\n",
                &data,
            ),
            "scalar",
        ),
        (
            "ndims",
            mha(5, "2 3 4 1 1", "MET_UCHAR", "", &data),
            "NDims",
        ),
        (
            "spacing",
            mha(3, "2 3 4", "MET_UCHAR", "ElementSpacing = 1 nan 1\n", &data),
            "ElementSpacing",
        ),
        (
            "negative spacing",
            mha(3, "2 3 4", "MET_UCHAR", "ElementSpacing = 1 -1 1\n", &data),
            "positive",
        ),
        (
            "matrix",
            mha(3, "2 3 4", "MET_UCHAR", "TransformMatrix = 1 0 0\n", &data),
            "TransformMatrix",
        ),
        (
            "ascii",
            mha(3, "2 3 4", "MET_UCHAR", "BinaryData = False\n", &data),
            "ASCII",
        ),
        (
            "missing data file",
            b"NDims = 3\nDimSize = 2 3 4\nElementType = MET_UCHAR\nElementDataFile = gone.raw\n"
                .to_vec(),
            "io",
        ),
        (
            "list",
            b"NDims = 3\nDimSize = 2 3 4\nElementType = MET_UCHAR\nElementDataFile = LIST\n"
                .to_vec(),
            "LIST",
        ),
        (
            "no data file",
            b"NDims = 3\nDimSize = 2 3 4\nElementType = MET_UCHAR\n".to_vec(),
            "ElementDataFile",
        ),
        (
            "not key value",
            b"NDims 3\nElementDataFile = LOCAL\n".to_vec(),
            "KEY = VALUE",
        ),
        ("binary junk", vec![0xff; 100], "text"),
        (
            "lying compressed size",
            mha(
                3,
                "2 3 4",
                "MET_UCHAR",
                &format!(
                    "CompressedData = True\nCompressedDataSize = {}\n",
                    zlib(&data).len() + 50
                ),
                &zlib(&data),
            ),
            "CompressedDataSize",
        ),
        (
            "corrupt zlib",
            mha(
                3,
                "2 3 4",
                "MET_UCHAR",
                "CompressedData = True\n",
                &[0x78, 0x9c, 1, 2, 3, 4, 5],
            ),
            "zlib",
        ),
        (
            "zlib short",
            mha(
                3,
                "2 3 4",
                "MET_UCHAR",
                "CompressedData = True\n",
                &zlib(&data[..10]),
            ),
            "inflates to 10",
        ),
        (
            "zlib long",
            mha(
                3,
                "2 3 4",
                "MET_UCHAR",
                "CompressedData = True\n",
                &zlib(&[0u8; 99]),
            ),
            "inflates past",
        ),
    ];
    for (what, bytes, needle) in cases {
        expect_format_error(&p, &bytes, needle, what);
    }
}

#[test]
fn writers_refuse_what_their_format_cannot_hold() {
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::from_samples([40_000, 1, 1], Samples::U8(vec![0; 40_000])).unwrap();
    let err = io::write(&dir.path().join("w.nii"), &v, false).unwrap_err();
    assert!(err.to_string().contains("32767"), "{err}");
    assert!(!dir.path().join("w.nii").exists());
    let err = io::write(&dir.path().join("w.vtk"), &v, false).unwrap_err();
    assert!(err.to_string().contains(".mha"), "{err}");
}

/// Byte-level mutations (overwrite, delete, insert) of a valid file: every read is Ok or an
/// error, never a panic.
fn mutate_and_read(base: &[u8], name: &str, cases: usize, seed: u64, header_bytes: usize) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    let mut rng = Rng(seed);
    for _ in 0..cases {
        let mut b = base.to_vec();
        for _ in 0..rng.int(1, 4) {
            if b.is_empty() {
                break;
            }
            let at = rng.int(0, header_bytes.min(b.len()) - 1);
            match rng.int(0, 3) {
                0 => b[at] = rng.next_u64() as u8,
                1 => {
                    b.remove(at);
                }
                2 => b.insert(at, b"0123456789 =.-\n\\"[rng.int(0, 15)]),
                _ => b.truncate(at),
            }
        }
        std::fs::write(&p, &b).unwrap();
        let _ = io::read(&p);
    }
}

#[test]
fn mutated_metaimage_and_nifti_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::new([3, 2, 2], all_types(12).remove(3), exact_geometry()).unwrap();
    for name in ["m.mha", "n.nii", "z.nii.gz"] {
        let bytes = std::fs::read(write_as(dir.path(), name, &v)).unwrap();
        mutate_and_read(&bytes, name, 1500, 7, bytes.len());
    }
    let z = std::fs::read(write_as(dir.path(), "q-z.mha", &v)).unwrap();
    mutate_and_read(&z, "q.mha", 1500, 8, z.len());
}

#[test]
fn a_frame_beyond_any_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.mha");
    std::fs::write(
        &p,
        mha(4, "2 2 2 4611686018427387904", "MET_UCHAR", "", &[0; 8]),
    )
    .unwrap();
    let opts = ReadOptions {
        frame: Some(4611686018427387903),
        ..ReadOptions::default()
    };
    let err = io::read_with(&p, &opts).unwrap_err().to_string();
    assert!(err.contains("beyond any file"), "{err}");
}
