//! Readers and the writer: round trips for every type, byte order and encoding; the real volumes;
//! malformed files refused with errors that name the file.

mod common;

use common::{all_types, gz};
use std::path::{Path, PathBuf};

use vicinity::io::nrrd;
use vicinity::io::raw::{self, RawSpec};
use vicinity::{Error, Geometry, Samples, ScalarType, Volume};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

fn geometry() -> Geometry {
    let (c, s) = (0.6f64, 0.8f64);
    Geometry {
        spacing: [0.5, 1.25, 3.0],
        origin: [-10.5, 20.25, 3.0],
        axes: [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]],
        space: Some("left-posterior-superior".into()),
        nifti_codes: None,
    }
}

fn assert_geometry_close(a: &Geometry, b: &Geometry) {
    for i in 0..3 {
        assert!((a.spacing[i] - b.spacing[i]).abs() < 1e-12);
        assert!((a.origin[i] - b.origin[i]).abs() < 1e-12);
        for j in 0..3 {
            assert!((a.axes[i][j] - b.axes[i][j]).abs() < 1e-12);
        }
    }
    assert_eq!(a.space, b.space);
}

#[test]
fn round_trip_every_type_byte_order_and_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [5, 3, 4];
    for samples in all_types(60) {
        for big in [false, true] {
            for gzip in [false, true] {
                let v = Volume::new(dims, samples.clone(), geometry()).unwrap();
                let p = dir.path().join("v.nrrd");
                nrrd::write_volume(&p, &v, gzip, big).unwrap();
                let back = nrrd::read(&p).unwrap();
                assert_eq!(back.dims(), dims);
                assert_eq!(
                    back.samples(),
                    v.samples(),
                    "{:?} big={big} gzip={gzip}",
                    samples.scalar_type()
                );
                assert_geometry_close(&back.geometry, &v.geometry);
                // Raw: the same bytes without a header.
                let rp = dir.path().join("v.raw");
                std::fs::write(&rp, samples.to_bytes(big)).unwrap();
                let spec = RawSpec {
                    dims,
                    scalar_type: samples.scalar_type(),
                    spacing: [0.5, 1.25, 3.0],
                    big_endian: big,
                };
                assert_eq!(raw::read(&rp, &spec).unwrap().samples(), v.samples());
            }
        }
    }
}

#[test]
fn every_nrrd_type_name_version_and_ascii_and_detached_headers() {
    let dir = tempfile::tempdir().unwrap();
    let names: &[(&str, ScalarType)] = &[
        ("signed char", ScalarType::I8),
        ("int8", ScalarType::I8),
        ("int8_t", ScalarType::I8),
        ("uchar", ScalarType::U8),
        ("unsigned char", ScalarType::U8),
        ("uint8", ScalarType::U8),
        ("uint8_t", ScalarType::U8),
        ("short", ScalarType::I16),
        ("short int", ScalarType::I16),
        ("signed short", ScalarType::I16),
        ("signed short int", ScalarType::I16),
        ("int16", ScalarType::I16),
        ("int16_t", ScalarType::I16),
        ("ushort", ScalarType::U16),
        ("unsigned short", ScalarType::U16),
        ("unsigned short int", ScalarType::U16),
        ("uint16", ScalarType::U16),
        ("uint16_t", ScalarType::U16),
        ("int", ScalarType::I32),
        ("signed int", ScalarType::I32),
        ("int32", ScalarType::I32),
        ("int32_t", ScalarType::I32),
        ("uint", ScalarType::U32),
        ("unsigned int", ScalarType::U32),
        ("uint32", ScalarType::U32),
        ("uint32_t", ScalarType::U32),
        ("float", ScalarType::F32),
        ("double", ScalarType::F64),
        ("longlong", ScalarType::F64),
        ("long long int", ScalarType::F64),
        ("int64", ScalarType::F64),
        ("unsigned long long", ScalarType::F64),
        ("uint64_t", ScalarType::F64),
    ];
    for (version, (name, ty)) in names.iter().enumerate() {
        let magic = format!("NRRD000{}", version % 5 + 1);
        // ASCII data, attached.
        let text = format!("{magic}\ntype: {name}\ndimension: 3\nsizes: 2 1 2\nencoding: ascii\nspacings: 2 3 4\n\n1 2\n3 4\n");
        let p = dir.path().join("a.nrrd");
        std::fs::write(&p, text).unwrap();
        let v = nrrd::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(v.samples().scalar_type(), *ty, "{name}");
        assert_eq!(v.samples().to_f64(), vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(v.spacing(), [2.0, 3.0, 4.0]);
        // Detached raw data, big-endian, in a subfolder named relatively.
        std::fs::create_dir_all(dir.path().join("sub")).unwrap();
        let int64 = name.contains("64") || name.contains("long");
        let bytes: Vec<u8> = [1i64, 2, 3, 4]
            .iter()
            .flat_map(|&x| match *ty {
                _ if int64 => x.to_be_bytes().to_vec(),
                ScalarType::F64 => (x as f64).to_be_bytes().to_vec(),
                ScalarType::F32 => (x as f32).to_be_bytes().to_vec(),
                _ => x.to_be_bytes()[8 - ty.size()..].to_vec(),
            })
            .collect();
        std::fs::write(dir.path().join("sub/d.raw"), bytes).unwrap();
        let header = format!("{magic}\ntype: {name}\ndimension: 3\nsizes: 2 1 2\nencoding: raw\nendian: big\ndata file: ./sub/d.raw\n");
        let h = dir.path().join("d.nhdr");
        std::fs::write(&h, header).unwrap();
        let v = nrrd::read(&h).unwrap_or_else(|e| panic!("detached {name}: {e}"));
        assert_eq!(v.samples().to_f64(), vec![1.0, 2.0, 3.0, 4.0], "{name}");
    }
}

#[test]
fn space_directions_origin_and_spacings() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.nrrd");
    std::fs::write(&p, "NRRD0005\ntype: uint8\ndimension: 3\nspace: RAS\nsizes: 1 1 2\nspace directions: (0,-2,0) (3,0,0) (0,0,0.5)\nspace origin: (1,2,3)\nencoding: raw\n\n\x01\x02").unwrap();
    let v = nrrd::read(&p).unwrap();
    assert_eq!(v.spacing(), [2.0, 3.0, 0.5]);
    assert_eq!(
        v.geometry.axes,
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(v.geometry.origin, [1.0, 2.0, 3.0]);
    // The light volume written from it carries the same geometry.
    let light = vicinity::compute(
        &v,
        &vicinity::Params {
            directions: 12,
            ..Default::default()
        },
    )
    .unwrap();
    let out = dir.path().join("light.nrrd");
    nrrd::write(&out, &light, true).unwrap();
    let back = nrrd::read(&out).unwrap();
    assert_eq!(back.geometry, v.geometry);
    assert_eq!(back.samples(), &Samples::F32(light.values.clone()));
}

struct Real {
    path: PathBuf,
    dims: [usize; 3],
    ty: ScalarType,
    spacing: [f64; 3],
    /// The value the scan must reach (bone, metal) and the most a 12-bit CT can hold: a byte-order
    /// mistake would scatter values far past it.
    reaches: f64,
    at_most: f64,
}

fn check_real(r: &Real) {
    let v = vicinity::io::read(&r.path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(v.dims(), r.dims, "{}", r.path.display());
    assert_eq!(v.samples().scalar_type(), r.ty);
    assert_eq!(v.spacing(), r.spacing);
    let (lo, hi) = v.samples().range().unwrap();
    assert!(
        lo >= 0.0 && hi >= r.reaches && hi <= r.at_most,
        "{}: range {lo}..{hi}",
        r.path.display()
    );
}

#[test]
fn real_volumes_load_with_their_sizes_spacing_and_range() {
    for r in [
        Real {
            path: data("headsq.nrrd"),
            dims: [64, 64, 93],
            ty: ScalarType::I16,
            spacing: [3.2, 3.2, 1.5],
            reaches: 1150.0,
            at_most: 4095.0,
        },
        Real {
            path: data("tooth/tooth.nhdr"),
            dims: [103, 94, 161],
            ty: ScalarType::U16,
            spacing: [1.0; 3],
            reaches: 1000.0,
            at_most: 4095.0,
        },
        Real {
            path: data("stent.nrrd"),
            dims: [128, 128, 256],
            ty: ScalarType::I16,
            spacing: [1.0; 3],
            reaches: 1500.0,
            at_most: 4095.0,
        },
        Real {
            path: data("lidc2-chest.nrrd"),
            dims: [256, 256, 133],
            ty: ScalarType::U8,
            spacing: [1.40625, 1.40625, 2.5],
            reaches: 200.0,
            at_most: 255.0,
        },
    ] {
        check_real(&r);
    }
}

#[test]
fn cthead_from_shared_data_when_present() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cthead.nrrd");
    if !path.exists() {
        eprintln!(
            "SKIPPED: {} is absent (it may not be committed: no licence stated)",
            path.display()
        );
        return;
    }
    check_real(&Real {
        path,
        dims: [256, 256, 113],
        ty: ScalarType::I16,
        spacing: [1.0, 1.0, 2.0],
        reaches: 2000.0,
        at_most: 4095.0,
    });
}

/// Each malformed file gives an error naming the file, never a panic.
#[test]
fn malformed_files_are_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let head = |rest: &str| {
        format!("NRRD0004\ntype: int16\ndimension: 3\nsizes: 2 2 2\nendian: little\n{rest}")
    };
    let mut cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated raw", [head("encoding: raw\n\n").into_bytes(), vec![0u8; 15]].concat(), "truncated"),
        ("too long raw", [head("encoding: raw\n\n").into_bytes(), vec![0u8; 17]].concat(), "more than"),
        ("gzip short", [head("encoding: gzip\n\n").into_bytes(), gz(&[0u8; 10])].concat(), "inflates to 10"),
        ("gzip bomb", [head("encoding: gzip\n\n").into_bytes(), gz(&vec![0u8; 10_000_000])].concat(), "inflates past"),
        ("corrupt gzip", [head("encoding: gzip\n\n").into_bytes(), b"\x1f\x8b\x08garbage".to_vec()].concat(), "gzip"),
        ("bad magic", b"NRRD0009\ntype: int16\n\n".to_vec(), "magic"),
        ("not nrrd text", b"NRRD0004\n\xff\xfe\n\n".to_vec(), "not text"),
        ("missing type", b"NRRD0004\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n\n\x00".to_vec(), "missing field \"type\""),
        ("unknown type", head("type: quaternion\nencoding: raw\n\n").into_bytes(), "unknown type"),
        ("block type", b"NRRD0004\ntype: block\n\n".to_vec(), "block"),
        ("no endian", b"NRRD0004\ntype: int16\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n\n\x00\x00".to_vec(), "endian"),
        ("huge sizes", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 10000 10000 10000\nencoding: raw\n\n\x00".to_vec(), "exceed"),
        ("overflowing sizes", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 18446744073709551615 2 2\nencoding: raw\n\n".to_vec(), "exceed"),
        ("sizes mismatch", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 1 1\nencoding: raw\n\n".to_vec(), "sizes"),
        ("zero size", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 0 1 1\nencoding: raw\n\n".to_vec(), "positive"),
        (
            "bzip2",
            head("encoding: bzip2\n\n").into_bytes(),
            "bzip2 is not read (as ITK's NRRD reader does not): re-encode it as gzip",
        ),
        ("missing data file", head("encoding: raw\ndata file: nowhere.raw\n").into_bytes(), "nowhere.raw"),
        ("bad spacing", head("encoding: raw\nspacings: 1 0 1\n\n").into_bytes(), "spacing"),
        ("bad vector", head("encoding: raw\nspace directions: (1,0) (0,1,0) (0,0,1)\n\n").into_bytes(), "space direction"),
        ("no blank line", head("encoding: raw\n").into_bytes(), "blank line"),
        ("4-D series", b"NRRD0004\ntype: uint8\ndimension: 4\nsizes: 2 2 2 2\nencoding: raw\n\n".to_vec(), "a 4-D series of 2 frames: choose one"),
        ("5-D", b"NRRD0004\ntype: uint8\ndimension: 5\nsizes: 2 2 2 2 2\nencoding: raw\n\n".to_vec(), "not a 3-D scalar volume, nor a 4-D series"),
        ("ascii short", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 1 1\nencoding: ascii\n\n1\n".to_vec(), "truncated"),
        ("ascii range", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 1 1 1\nencoding: ascii\n\n300\n".to_vec(), "out of range"),
        ("int64 beyond 2^53", [b"NRRD0004\ntype: int64\ndimension: 3\nsizes: 1 1 1\nendian: little\nencoding: raw\n\n".to_vec(), (1i64 << 60).to_le_bytes().to_vec()].concat(), "2^53"),
        ("empty", Vec::new(), "unrecognised"),
    ];
    cases.push((
        "random bytes",
        (0..300u32)
            .map(|i| (i.wrapping_mul(2_654_435_761u32) >> 13) as u8)
            .collect(),
        "unrecognised",
    ));
    for (what, bytes, needle) in cases {
        let p = dir.path().join(format!("{}.nrrd", what.replace(' ', "_")));
        std::fs::write(&p, &bytes).unwrap();
        let err = vicinity::io::read(&p).expect_err(what).to_string();
        assert!(err.contains(&*p.to_string_lossy()), "{what}: {err}");
        assert!(err.contains(needle), "{what}: {err:?} lacks {needle:?}");
        assert!(!err.contains('\n'), "{what}: one line");
    }
}

#[test]
fn raw_length_must_match_and_nan_is_refused_with_the_voxel_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.raw");
    std::fs::write(&p, [0u8; 7]).unwrap();
    let spec = RawSpec {
        dims: [2, 2, 2],
        scalar_type: ScalarType::U8,
        spacing: [1.0; 3],
        big_endian: false,
    };
    let err = raw::read(&p, &spec).unwrap_err().to_string();
    assert!(err.contains("7 bytes") && err.contains("need 8"), "{err}");
    let mut values = vec![0.5f32; 8];
    values[5] = f32::NAN;
    let v = Volume::from_samples([2, 2, 2], Samples::F32(values)).unwrap();
    match vicinity::compute(&v, &vicinity::Params::default()) {
        Err(Error::NonFinite { voxel, .. }) => assert_eq!(voxel, [1, 0, 1]),
        other => panic!("{other:?}"),
    }
}

#[test]
fn fuzzed_headers_never_panic() {
    // Byte-level mutations of a valid header and payload: every outcome is Ok or an error.
    let dir = tempfile::tempdir().unwrap();
    let base = [b"NRRD0004\ntype: short\ndimension: 3\nsizes: 3 2 2\nspacings: 1 2 3\nendian: big\nencoding: gzip\n\n".to_vec(), gz(&[7u8; 24])].concat();
    let p = dir.path().join("f.nrrd");
    let mut state = 0x1234_5678_u64;
    for _ in 0..3000 {
        let mut b = base.clone();
        for _ in 0..1 + (state % 4) {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let at = (state >> 33) as usize % b.len();
            match state % 3 {
                0 => b[at] = (state >> 20) as u8,
                1 => {
                    b.remove(at);
                }
                _ => b.insert(at, b"0123456789 :\n-"[(state >> 40) as usize % 14]),
            }
        }
        std::fs::write(&p, &b).unwrap();
        let _ = vicinity::io::read(&p);
    }
}
