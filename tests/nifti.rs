//! NIfTI-1 and NIfTI-2: the real volumes in data/, headers built here byte by byte (both byte
//! orders, single file and .hdr/.img pairs, gzip, scaling, qform and sform), malformed files.

mod common;

use common::gz;
use std::path::{Path, PathBuf};

use vicinity::{Samples, ScalarType};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

#[test]
fn real_nifti_volumes_load_with_sizes_spacing_orientation_and_range() {
    for (name, dims, hi) in [
        ("engine.nii.gz", [256, 256, 128], 255.0),
        ("bonsai.nii.gz", [256, 256, 256], 255.0),
        ("stroke-t1.nii.gz", [124, 160, 140], 252.0),
    ] {
        let v = vicinity::io::read(&data(name)).unwrap();
        assert_eq!(v.dims(), dims, "{name}");
        assert_eq!(v.samples().scalar_type(), ScalarType::U8);
        assert_eq!(v.samples().range(), Some((0.0, hi)), "{name}");
        for s in v.spacing() {
            assert!((s - 1.0).abs() < 1e-6, "{name}: {s}");
        }
        // The sform's axes are orthonormal (the MRI is oblique) and the frame is RAS.
        let a = v.geometry.axes;
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| a[i][k] * a[j][k]).sum();
                assert!(
                    (dot - (i == j) as u8 as f64).abs() < 1e-5,
                    "{name}: axes {a:?}"
                );
            }
        }
        assert_eq!(v.geometry.space.as_deref(), Some("right-anterior-superior"));
    }
    let engine = vicinity::io::read(&data("engine.nii.gz")).unwrap();
    assert_eq!(engine.geometry.origin, [-127.0, -127.0, -64.0]);
}

/// A NIfTI-1 header: i16 samples of `dims`, spacing, scaling, and either a qform or an sform.
fn nifti1(big: bool, single: bool, dims: [i16; 4], slope: f32, inter: f32, sform: bool) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let put = |h: &mut Vec<u8>, at: usize, b: &[u8]| h[at..at + b.len()].copy_from_slice(b);
    macro_rules! w {
        ($at:expr, $v:expr) => {
            put(
                &mut h,
                $at,
                &if big {
                    $v.to_be_bytes()
                } else {
                    $v.to_le_bytes()
                },
            )
        };
    }
    w!(0, 348i32);
    let nd = if dims[3] > 1 { 4i16 } else { 3 };
    w!(40, nd);
    for (i, d) in dims.iter().enumerate() {
        w!(42 + 2 * i, *d);
    }
    w!(70, 4i16); // int16
    w!(72, 16i16);
    w!(76, 1.0f32); // qfac
    w!(80, 0.5f32);
    w!(84, 2.0f32);
    w!(88, 3.0f32);
    w!(108, if single { 352.0f32 } else { 0.0 });
    w!(112, slope);
    w!(116, inter);
    if sform {
        w!(254, 1i16);
        let rows = [
            [0.0f32, -2.0, 0.0, 10.0],
            [0.5, 0.0, 0.0, 20.0],
            [0.0, 0.0, 3.0, 30.0],
        ];
        for (r, row) in rows.iter().enumerate() {
            for (c, x) in row.iter().enumerate() {
                w!(280 + 16 * r + 4 * c, *x);
            }
        }
    } else {
        w!(252, 1i16);
        // 90° about z: quaternion (b, c, d) = (0, 0, sin 45°).
        w!(264, std::f32::consts::FRAC_1_SQRT_2);
        w!(268, 1.0f32);
        w!(272, 2.0f32);
        w!(276, 3.0f32);
    }
    put(&mut h, 344, if single { b"n+1\0" } else { b"ni1\0" });
    h
}

#[test]
fn built_headers_read_in_every_layout() {
    let dir = tempfile::tempdir().unwrap();
    let values: Vec<i16> = (0..24).map(|i| i * 100 - 1000).collect();
    for big in [false, true] {
        let payload: Vec<u8> = values
            .iter()
            .flat_map(|v| {
                if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                }
            })
            .collect();
        for (slope, inter) in [(0.0f32, 0.0f32), (2.0, -1024.0)] {
            for sform in [false, true] {
                let header = nifti1(big, true, [2, 3, 4, 1], slope, inter, sform);
                let file = [header.clone(), payload.clone()].concat();
                let expect: Vec<f64> = values
                    .iter()
                    .map(|&v| {
                        if slope == 0.0 {
                            v as f64
                        } else {
                            v as f64 * 2.0 - 1024.0
                        }
                    })
                    .collect();
                for (name, bytes) in [("a.nii", file.clone()), ("a.nii.gz", gz(&file))] {
                    let p = dir.path().join(name);
                    std::fs::write(&p, bytes).unwrap();
                    let v = vicinity::io::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
                    assert_eq!(v.dims(), [2, 3, 4]);
                    assert_eq!(v.samples().to_f64(), expect, "{name} big={big}");
                    if sform {
                        assert_eq!(v.spacing(), [0.5, 2.0, 3.0]);
                        assert_eq!(
                            v.geometry.axes,
                            [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
                        );
                        assert_eq!(v.geometry.origin, [10.0, 20.0, 30.0]);
                    } else {
                        assert_eq!(v.spacing(), [0.5, 2.0, 3.0]);
                        let a = v.geometry.axes;
                        assert!(
                            (a[0][1] - 1.0).abs() < 1e-6 && (a[1][0] + 1.0).abs() < 1e-6,
                            "{a:?}"
                        );
                        assert_eq!(v.geometry.origin, [1.0, 2.0, 3.0]);
                    }
                    if slope != 0.0 {
                        assert!(matches!(v.samples(), Samples::F64(_)));
                    }
                }
                // The .hdr/.img pair.
                let hdr = dir.path().join("pair.hdr");
                std::fs::write(&hdr, nifti1(big, false, [2, 3, 4, 1], slope, inter, sform))
                    .unwrap();
                std::fs::write(dir.path().join("pair.img"), &payload).unwrap();
                assert_eq!(vicinity::io::read(&hdr).unwrap().samples().to_f64(), expect);
            }
        }
    }
}

#[test]
fn nifti2_reads() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = vec![0u8; 544];
    h[0..4].copy_from_slice(&540i32.to_le_bytes());
    h[4..8].copy_from_slice(b"n+2\0");
    h[12..14].copy_from_slice(&2i16.to_le_bytes()); // uint8
    h[14..16].copy_from_slice(&8i16.to_le_bytes());
    for (i, d) in [3i64, 2, 2, 1].iter().enumerate() {
        h[16 + 8 * i..24 + 8 * i].copy_from_slice(&d.to_le_bytes());
    }
    for (i, s) in [1.0f64, 1.5, 2.5, 3.5].iter().enumerate() {
        h[104 + 8 * i..112 + 8 * i].copy_from_slice(&s.to_le_bytes());
    }
    h[168..176].copy_from_slice(&544i64.to_le_bytes());
    let p = dir.path().join("v2.nii");
    std::fs::write(&p, [h, vec![1, 2, 3, 4]].concat()).unwrap();
    let v = vicinity::io::read(&p).unwrap();
    assert_eq!(v.dims(), [2, 2, 1]);
    assert_eq!(v.spacing(), [1.5, 2.5, 3.5]);
    assert_eq!(v.samples(), &Samples::U8(vec![1, 2, 3, 4]));
}

#[test]
fn malformed_nifti_is_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = nifti1(false, true, [2, 3, 4, 1], 0.0, 0.0, false);
    let payload = vec![0u8; 48];
    let mut bad_magic = good.clone();
    bad_magic[344..348].copy_from_slice(b"xyz\0");
    // An Analyze 7.5 header: NIfTI-1's layout, no magic (issue 29: told of a bad NIfTI magic).
    let mut analyze = good.clone();
    analyze[344..348].copy_from_slice(&[0; 4]);
    let mut rgb = good.clone();
    rgb[70..72].copy_from_slice(&128i16.to_le_bytes());
    let series = nifti1(false, true, [2, 3, 4, 3], 0.0, 0.0, false);
    let mut neg = good.clone();
    neg[44..46].copy_from_slice(&(-3i16).to_le_bytes());
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("short.nii", good[..200].to_vec(), "too short"),
        (
            "trunc.nii",
            [good.clone(), payload[..40].to_vec()].concat(),
            "truncated",
        ),
        (
            "trunc.nii.gz",
            gz(&[good.clone(), payload[..40].to_vec()].concat()),
            "truncated",
        ),
        ("magic.nii", [bad_magic, payload.clone()].concat(), "magic"),
        (
            "analyze.nii",
            [analyze, payload.clone()].concat(),
            "an Analyze 7.5 header (no NIfTI magic)",
        ),
        (
            "size.nii",
            [vec![1u8; 348], payload.clone()].concat(),
            "sizeof_hdr",
        ),
        ("rgb.nii", [rgb, payload.clone()].concat(), "datatype 128"),
        (
            "series.nii",
            [series, vec![0u8; 144]].concat(),
            "a 4-D series of 3 frames: choose one with ReadOptions.frame",
        ),
        (
            "negative.nii",
            [neg, payload.clone()].concat(),
            "not positive",
        ),
        (
            "alone.hdr",
            nifti1(false, false, [2, 3, 4, 1], 0.0, 0.0, false),
            "missing",
        ),
    ];
    for (name, bytes, needle) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let err = vicinity::io::read(&p).expect_err(name).to_string();
        assert!(err.contains(name) && err.contains(needle), "{name}: {err}");
    }
}
