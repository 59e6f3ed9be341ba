//! DICOM series through dicom-rs: the slices in data/ and the full phantom in ../shared/data as
//! Hounsfield volumes checked against an independent decoder; malformed series (uneven spacing,
//! gantry tilt, duplicates, compression, truncation, other sizes, mixed series) refused naming
//! the slice; mutated slices never panic.
#![cfg(feature = "dicom")]

mod common;

use std::path::{Path, PathBuf};

use common::Rng;
use vicinity::io;
use vicinity::{Error, Samples, ScalarType};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

fn phantom_dir() -> PathBuf {
    data("dicom-head-phantom")
}

/// An independent decoder for these files (explicit VR little endian, PixelData last, OW):
/// the samples after the final (7FE0,0010) element header, masked to 12 bits, minus 1024.
fn decode_hu(bytes: &[u8]) -> Vec<i16> {
    let tag = [0xE0, 0x7F, 0x10, 0x00, b'O', b'W', 0, 0];
    let at = bytes
        .windows(8)
        .rposition(|w| w == tag)
        .expect("PixelData header");
    let len = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()) as usize;
    bytes[at + 12..at + 12 + len]
        .chunks_exact(2)
        .map(|b| (u16::from_le_bytes([b[0], b[1]]) & 0x0fff) as i16 - 1024)
        .collect()
}

#[test]
fn dicom_slices_in_the_repository_read_as_a_hounsfield_volume() {
    let (v, summary) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    assert_eq!(v.dims(), [512, 512, 4]);
    assert_eq!(summary.slices, 4);
    assert_eq!(summary.modality, "CT");
    assert_eq!(v.samples().scalar_type(), ScalarType::I16);
    assert_eq!(v.geometry.spacing, [0.451171875, 0.451171875, 1.0]);
    assert_eq!(v.geometry.origin, [-115.5, -1.85, 740.21]);
    assert_eq!(
        v.geometry.axes,
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(v.geometry.space.as_deref(), Some("left-posterior-superior"));
    // I470 … I500 lie at z = 740.21 … 743.21: slice k is file k.
    let Samples::I16(values) = v.samples() else {
        unreachable!()
    };
    for (k, file) in ["I470", "I480", "I490", "I500"].iter().enumerate() {
        let expect = decode_hu(&std::fs::read(phantom_dir().join(file)).unwrap());
        assert_eq!(
            &values[k * 512 * 512..(k + 1) * 512 * 512],
            &expect[..],
            "{file}"
        );
    }
    // The directory read through the generic entry point is the same volume.
    assert_eq!(io::read(&phantom_dir()).unwrap(), v);
}

#[test]
fn full_dicom_phantom_from_shared_data_when_present() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/dicom-head-phantom");
    if !dir.exists() {
        eprintln!("skipping: {} is absent", dir.display());
        return;
    }
    let v = io::read(&dir).unwrap();
    assert_eq!(v.dims(), [512, 512, 48]);
    assert_eq!(v.geometry.spacing, [0.451171875, 0.451171875, 1.0]);
    assert_eq!(v.geometry.origin, [-115.5, -1.85, 740.21]);
    // Stored values are 12-bit, 0 … 2048 in this series (pydicom agrees): HU −1024 … 1024.
    assert_eq!(v.samples().range(), Some((-1024.0, 1024.0)));
}

/// Replaces the one occurrence of `from` with `to` (same length).
fn patch(bytes: &mut [u8], from: &[u8], to: &[u8]) {
    assert_eq!(from.len(), to.len());
    let hits: Vec<usize> = (0..=bytes.len() - from.len())
        .filter(|&i| &bytes[i..i + from.len()] == from)
        .collect();
    assert_eq!(hits.len(), 1, "{:?}", String::from_utf8_lossy(from));
    bytes[hits[0]..hits[0] + to.len()].copy_from_slice(to);
}

/// The four slices copied into a temporary directory, `edit` applied to the bytes of one file.
fn edited_series(file: &str, edit: impl FnOnce(&mut Vec<u8>)) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for f in ["I470", "I480", "I490", "I500"] {
        std::fs::copy(phantom_dir().join(f), dir.path().join(f)).unwrap();
    }
    let mut b = std::fs::read(dir.path().join(file)).unwrap();
    edit(&mut b);
    std::fs::write(dir.path().join(file), b).unwrap();
    dir
}

/// A change to one file's bytes.
type Edit = Box<dyn FnOnce(&mut Vec<u8>)>;

#[test]
fn malformed_dicom_series_are_refused_naming_the_slice() {
    let uid_tail = b"23067202722091553970";
    let cases: Vec<(&str, &str, Edit, &str)> = vec![
        (
            "uneven spacing",
            "I500",
            Box::new(|b| patch(b, b"-115.5\\-1.85\\743.21", b"-115.5\\-1.85\\743.71")),
            "uneven slice spacing: 1.5000 mm from I490 to I500, the series steps 1.0000 mm",
        ),
        (
            "a gap",
            "I500",
            Box::new(|b| patch(b, b"-115.5\\-1.85\\743.21", b"-115.5\\-1.85\\745.21")),
            "2 slices missing: 3.0000 mm from I490 to I500",
        ),
        (
            "gantry tilt",
            "I490",
            Box::new(|b| patch(b, b"-115.5\\-1.85\\742.21", b"-113.5\\-1.85\\742.21")),
            "sideways",
        ),
        (
            "duplicate",
            "I480",
            Box::new(|b| patch(b, b"-115.5\\-1.85\\741.21", b"-115.5\\-1.85\\740.21")),
            "duplicate",
        ),
        (
            "claims compression",
            "I480",
            Box::new(|b| patch(b, b"1.2.840.10008.1.2.1\0", b"1.2.840.10008.1.2.5\0")),
            "I480: PixelData is not encapsulated under a compressed transfer syntax",
        ),
        (
            "truncated",
            "I490",
            Box::new(|b| b.truncate(b.len() - 1000)),
            "I490",
        ),
        // Cut before its SeriesInstanceUID: it could be anyone's, so it is skipped; the gap it
        // leaves fails the series, naming it.
        (
            "cut in the header",
            "I490",
            Box::new(|b| b.truncate(1500)),
            "(1 unreadable file whose series could not be told was skipped: I490)",
        ),
        (
            "other size",
            "I480",
            Box::new(|b| {
                patch(
                    b,
                    &[0x28, 0, 0x10, 0, b'U', b'S', 2, 0, 0, 2],
                    &[0x28, 0, 0x10, 0, b'U', b'S', 2, 0, 0, 1],
                )
            }),
            "is 512×256",
        ),
    ];
    for (what, file, edit, needle) in cases {
        let dir = edited_series(file, edit);
        let err = io::read(dir.path()).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(needle), "{what}: {msg}");
        assert!(matches!(err, Error::Format { .. }), "{what}: {err:?}");
        assert!(!msg.contains('\n'), "{what}: {msg}");
    }
    // With two series of more than one slice, --series picks one; an unknown UID lists those
    // found. Beside a single image, the one volume is read without a choice.
    let dir = edited_series("I500", |b| patch(b, uid_tail, b"23067202722091553971"));
    let (v, s) = io::dicom::read_series(dir.path(), None).unwrap();
    assert_eq!((v.dims(), s.slices), ([512, 512, 3], 3));
    let mut b = std::fs::read(dir.path().join("I490")).unwrap();
    patch(&mut b, uid_tail, b"23067202722091553971");
    std::fs::write(dir.path().join("I490"), b).unwrap();
    let err = io::read(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("ReadOptions.series") && err.contains("2 slices"),
        "{err}"
    );
    let (list, _) = io::dicom::list_series(dir.path()).unwrap();
    assert_eq!(list.iter().map(|s| s.slices).sum::<usize>(), 4);
    let chosen = list[0].uid.clone();
    let (v, s) = io::dicom::read_series(dir.path(), Some(&chosen)).unwrap();
    assert_eq!((v.dims(), s.slices), ([512, 512, 2], 2));
    let err = io::dicom::read_series(dir.path(), Some("1.2.3")).unwrap_err();
    assert!(err.to_string().contains("no series 1.2.3"), "{err}");
    // The end of a UID chooses its series (issue 29: the whole 64 characters were needed); a
    // start both share is refused listing them with their descriptions.
    let (_, s) = io::dicom::read_series(dir.path(), Some("91553971")).unwrap();
    assert_eq!(s.uid, list[1].uid);
    let err = io::dicom::read_series(dir.path(), Some("1.3.46.")).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("2 series") && msg.contains("give more of it"),
        "{msg}"
    );
    assert!(msg.contains("(2 slices, \"BONE BRAIN 1MM\")"), "{msg}");
    // A byte-identical copy of a slice is that slice, dropped (it was refused as a duplicate).
    let copied = edited_series("I480", |_| {});
    std::fs::copy(copied.path().join("I480"), copied.path().join("I480-copy")).unwrap();
    let (with_copy, s) = io::dicom::read_series(copied.path(), None).unwrap();
    let (plain, _) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    assert_eq!((s.slices, with_copy.samples()), (4, plain.samples()));
    // A folder of series folders says so, naming them (it said "0 files").
    let parent = tempfile::tempdir().unwrap();
    for sub in ["b", "a"] {
        std::fs::create_dir(parent.path().join(sub)).unwrap();
        std::fs::copy(
            phantom_dir().join("I470"),
            parent.path().join(sub).join("I470"),
        )
        .unwrap();
    }
    let err = io::read(parent.path()).unwrap_err().to_string();
    assert!(err.contains("no files, only 2 folders (a, b)"), "{err}");
    // A directory without DICOM files, and a single slice given as a file.
    let empty = tempfile::tempdir().unwrap();
    std::fs::write(empty.path().join("notes.txt"), "x").unwrap();
    assert!(io::read(empty.path())
        .unwrap_err()
        .to_string()
        .contains("no DICOM"));
    let err = io::read(&phantom_dir().join("I470")).unwrap_err();
    assert!(err.to_string().contains("directory"), "{err}");
}

#[test]
fn mutated_dicom_slices_never_panic() {
    // Mutations of the header part of a real slice, read as a one-file series.
    let base = std::fs::read(phantom_dir().join("I470")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(11);
    for _ in 0..400 {
        let mut b = base.clone();
        for _ in 0..rng.int(1, 3) {
            let at = rng.int(128, 2600);
            match rng.int(0, 2) {
                0 => b[at] = rng.next_u64() as u8,
                1 => {
                    b.remove(at);
                }
                _ => b.insert(at, rng.next_u64() as u8),
            }
        }
        std::fs::write(dir.path().join("slice"), &b).unwrap();
        let _ = io::read(dir.path());
    }
}

/// A 500 KB slice whose Rows and Columns claim 32768² (2³⁰ voxels, within the limit) is refused
/// before 8 bytes a voxel are reserved for it (it aborted on an 8 GiB reservation): the file is
/// too short to hold such pixels.
#[test]
fn slices_claiming_huge_sizes_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let f = "I470";
    let mut b = std::fs::read(phantom_dir().join(f)).unwrap();
    patch(
        &mut b,
        &[0x28, 0, 0x10, 0, b'U', b'S', 2, 0, 0, 2],
        &[0x28, 0, 0x10, 0, b'U', b'S', 2, 0, 0, 0x80],
    );
    patch(
        &mut b,
        &[0x28, 0, 0x11, 0, b'U', b'S', 2, 0, 0, 2],
        &[0x28, 0, 0x11, 0, b'U', b'S', 2, 0, 0, 0x80],
    );
    std::fs::write(dir.path().join(f), b).unwrap();
    let err = io::read(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("truncated") && err.contains("32768×32768"),
        "{err}"
    );
}

/// A study export: the CT series beside a structured report (no image), a secondary capture
/// (no position), a localizer in its own series, a scout at another orientation in the CT's
/// series, a PALETTE COLOR image, and a compressed single image in another series. The objects
/// that are not slices are skipped and counted by kind, the compressed image is not read (its
/// series is not chosen), and the CT is read without `--series`.
#[test]
fn a_study_export_reads_as_its_ct_series() {
    use dicom_core::VR;
    use dicom_dictionary_std::tags;
    let uid_tail = b"23067202722091553970";
    let dir = edited_series("I500", |b| {
        patch(b, b"1.2.840.10008.1.2.1\0", b"1.2.840.10008.1.2.5\0");
        patch(b, uid_tail, b"23067202722091553979");
    });
    let derived = |name: &str, edit: &dyn Fn(&mut dicom_object::DefaultDicomObject)| {
        let mut obj = dicom_object::open_file(phantom_dir().join("I470")).unwrap();
        edit(&mut obj);
        obj.write_to_file(dir.path().join(name)).unwrap();
    };
    derived("SR0001", &|o| {
        o.remove_element(tags::ROWS);
        o.remove_element(tags::PIXEL_DATA);
        o.put_str(tags::MODALITY, VR::CS, "SR");
    });
    derived("SC0001", &|o| {
        o.remove_element(tags::IMAGE_POSITION_PATIENT);
        o.put_str(tags::SERIES_INSTANCE_UID, VR::UI, "1.2.826.0.1.3680043.2.1");
    });
    derived("SCOUT01", &|o| {
        o.put_str(tags::IMAGE_TYPE, VR::CS, "ORIGINAL\\PRIMARY\\LOCALIZER");
        o.put_str(tags::IMAGE_ORIENTATION_PATIENT, VR::DS, "1\\0\\0\\0\\0\\-1");
    });
    // A PALETTE COLOR image (one sample a pixel, each an index into a colour table), in a series
    // of its own: colour, not grey values (it was read as grey palette indices).
    derived("PAL0001", &|o| {
        o.put_str(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, "PALETTE COLOR");
        o.put_str(tags::SERIES_INSTANCE_UID, VR::UI, "1.2.826.0.1.3680043.2.2");
    });
    // A Siemens MOSAIC (slices tiled in one image): not stacked as a slice (issue 29: nibabel's
    // 0.dcm and 1.dcm read as a 256×256×2 "volume"), counted and named with the hint.
    derived("MOSAIC01", &|o| {
        o.put_str(tags::IMAGE_TYPE, VR::CS, "ORIGINAL\\PRIMARY\\M\\ND\\MOSAIC");
        o.put_str(tags::SERIES_INSTANCE_UID, VR::UI, "1.2.826.0.1.3680043.2.3");
    });
    // A scout filed in the CT's own series, not typed as a localizer: its orientation differs.
    derived("SCOUT02", &|o| {
        o.put_str(tags::IMAGE_ORIENTATION_PATIENT, VR::DS, "0\\1\\0\\0\\0\\-1");
    });
    let (v, s) = io::dicom::read_series(dir.path(), None).unwrap();
    assert_eq!((v.dims(), s.slices), ([512, 512, 3], 3));
    let directory = io::dicom::Directory::scan(dir.path()).unwrap();
    let others: Vec<(&str, usize)> = directory.others.iter().map(|(k, n)| (*k, *n)).collect();
    assert_eq!(
        others,
        [
            (
                "Siemens MOSAIC images (slices tiled in one image, not read: convert them with \
                 dcm2niix)",
                1
            ),
            ("colour images", 1),
            (
                "images at another orientation than their series (scouts)",
                1
            ),
            ("images without a position (secondary captures)", 1),
            ("localizers (scouts)", 1),
            (
                "objects without an image (reports, RT, presentation states)",
                1
            ),
        ]
    );
    // The compressed image's own series is refused by name when it is the one chosen.
    let list = directory.series();
    let single = list.iter().find(|s| s.slices == 1).unwrap().uid.clone();
    let err = io::dicom::read_series(dir.path(), Some(&single)).unwrap_err();
    assert!(err.to_string().contains("I500"), "{err}");
    let mosaics = tempfile::tempdir().unwrap();
    std::fs::copy(dir.path().join("MOSAIC01"), mosaics.path().join("MOSAIC01")).unwrap();
    let err = io::read(mosaics.path()).unwrap_err().to_string();
    assert!(
        err.contains("only Siemens MOSAIC") && err.contains("dcm2niix"),
        "{err}"
    );
    // A folder of non-image objects only, and one holding only a DICOMDIR, say what they hold.
    let junk = tempfile::tempdir().unwrap();
    std::fs::copy(dir.path().join("SR0001"), junk.path().join("SR0001")).unwrap();
    let err = io::read(junk.path()).unwrap_err().to_string();
    assert!(
        err.contains("only objects without an image (reports, RT, presentation states): 1 file"),
        "{err}"
    );
    let index = tempfile::tempdir().unwrap();
    std::fs::copy(phantom_dir().join("I470"), index.path().join("DICOMDIR")).unwrap();
    let err = io::read(index.path()).unwrap_err().to_string();
    assert!(err.contains("DICOMDIR"), "{err}");
}

/// Compressed series (`data/dicom-compressed`, made by GDCM from a crop of the phantom): RLE, JPEG
/// lossless and JPEG 2000 lossless read voxel for voxel as the uncompressed crop, with its
/// geometry; JPEG baseline (lossy, from an 8-bit copy) within one grey level of it (the
/// cross-check finds SimpleITK's decoder within one level of ours too: JPEG allows decoders
/// that much); JPEG-LS is refused naming the syntax.
#[test]
fn compressed_series_read_as_the_uncompressed_one() {
    let dir = data("dicom-compressed");
    let native = io::read(&dir.join("native")).unwrap();
    assert_eq!(native.dims(), [64, 64, 4]);
    for kind in ["rle", "jpeg-lossless", "jpeg2000"] {
        let v = io::read(&dir.join(kind)).unwrap();
        assert_eq!(v.samples(), native.samples(), "{kind}");
        assert_eq!(v.geometry, native.geometry, "{kind}");
    }
    let native8 = io::read(&dir.join("native8")).unwrap().samples().to_f64();
    let baseline = io::read(&dir.join("jpeg-baseline"))
        .unwrap()
        .samples()
        .to_f64();
    let worst = native8
        .iter()
        .zip(&baseline)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        worst <= 1.0,
        "JPEG baseline {worst} grey levels from its source"
    );
    let err = io::read(&dir.join("jpeg-ls")).unwrap_err().to_string();
    assert!(
        err.contains("1.2.840.10008.1.2.4.80") && err.contains("I470"),
        "{err}"
    );
}

/// Mutations anywhere in compressed slices (headers, fragment items, the compressed streams the
/// RLE, JPEG and JPEG 2000 decoders take) are read or refused, never a panic.
#[test]
fn mutated_compressed_slices_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(23);
    for kind in ["rle", "jpeg-lossless", "jpeg2000", "jpeg-baseline"] {
        let base = std::fs::read(data("dicom-compressed").join(kind).join("I470")).unwrap();
        for _ in 0..150 {
            let mut b = base.clone();
            for _ in 0..rng.int(1, 4) {
                // Most mutations land in the pixels, which sit at the end of the file.
                let at = if rng.chance(0.8) {
                    rng.int(b.len() - 4000, b.len() - 1)
                } else {
                    rng.int(128, b.len() - 1)
                };
                match rng.int(0, 2) {
                    0 => b[at] = rng.next_u64() as u8,
                    1 => {
                        b.remove(at);
                    }
                    _ => b.insert(at, rng.next_u64() as u8),
                }
            }
            std::fs::write(dir.path().join("slice"), &b).unwrap();
            if let Err(e) = io::read(dir.path()) {
                assert!(!e.to_string().contains('\n'), "{kind}: {e}");
            }
        }
    }
}

/// Slices without the 128-byte preamble are read as the others (SimpleITK reads them): one that
/// starts with its file meta group, and one that starts with "DICM".
#[test]
fn slices_without_a_preamble_are_read() {
    let whole = io::read(&phantom_dir()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (f, cut) in [("I470", 0), ("I480", 128), ("I490", 132), ("I500", 0)] {
        let b = std::fs::read(phantom_dir().join(f)).unwrap();
        std::fs::write(dir.path().join(f), &b[cut..]).unwrap();
    }
    let v = io::read(dir.path()).unwrap();
    assert_eq!(v.samples(), whole.samples());
    assert_eq!(v.geometry, whole.geometry);
}

/// A folder holding only a DICOMDIR, its slices in subfolders (as CDs and PACS exports are laid
/// out): the files its records reference are read. A reference out of the folder is refused.
/// A DICOMDIR at `path` whose DirectoryRecordSequence holds `records`.
fn write_dicomdir(path: &Path, records: Vec<dicom_object::InMemDicomObject>) {
    use dicom_core::value::DataSetSequence;
    use dicom_core::{DataElement, VR};
    use dicom_object::meta::FileMetaTableBuilder;
    dicom_object::InMemDicomObject::from_element_iter([DataElement::new(
        dicom_dictionary_std::tags::DIRECTORY_RECORD_SEQUENCE,
        VR::SQ,
        DataSetSequence::from(records),
    )])
    .with_meta(
        FileMetaTableBuilder::new()
            .media_storage_sop_class_uid("1.2.840.10008.1.3.10")
            .media_storage_sop_instance_uid("1.2.826.0.1.3680043.2.2")
            .transfer_syntax("1.2.840.10008.1.2.1"),
    )
    .unwrap()
    .write_to_file(path)
    .unwrap();
}

#[test]
fn a_dicomdir_is_followed_to_its_slices() {
    use dicom_core::{DataElement, VR};
    use dicom_dictionary_std::tags;
    use dicom_object::InMemDicomObject;
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("DICOM").join("ST1");
    std::fs::create_dir_all(&images).unwrap();
    let names = ["IM1", "IM2", "IM3", "IM4"];
    for (name, f) in names.iter().zip(["I470", "I480", "I490", "I500"]) {
        std::fs::copy(phantom_dir().join(f), images.join(name)).unwrap();
    }
    let write_index = |ids: &[&str]| {
        let mut records = vec![InMemDicomObject::from_element_iter([DataElement::new(
            tags::DIRECTORY_RECORD_TYPE,
            VR::CS,
            "SERIES",
        )])];
        for id in ids {
            records.push(InMemDicomObject::from_element_iter([
                DataElement::new(tags::DIRECTORY_RECORD_TYPE, VR::CS, "IMAGE"),
                DataElement::new(tags::REFERENCED_FILE_ID, VR::CS, *id),
            ]));
        }
        write_dicomdir(&dir.path().join("DICOMDIR"), records);
    };
    write_index(&[
        "DICOM\\ST1\\IM1",
        "DICOM\\ST1\\IM2",
        "DICOM\\ST1\\IM3",
        "DICOM\\ST1\\IM4",
    ]);
    let v = io::read(dir.path()).unwrap();
    let whole = io::read(&phantom_dir()).unwrap();
    assert_eq!(v.samples(), whole.samples());
    write_index(&["..\\ELSEWHERE\\IM1"]);
    let err = io::read(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("DICOMDIR") && err.contains("below its folder"),
        "{err}"
    );
}

/// An element after compressed pixels that declares more bytes than the file holds is refused
/// before dicom-rs allocates them (the length pre-check walks on past the fragments; found by
/// `scripts/fuzz.sh`: a mutated JPEG 2000 slice asked for 3.6 GB).
#[test]
fn a_lie_after_compressed_pixels_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = std::fs::read(data("dicom-compressed").join("jpeg2000").join("I470")).unwrap();
    // (FFFC,FFFC) OB, declaring 3.75 GiB.
    b.extend([0xFC, 0xFF, 0xFC, 0xFF, b'O', b'B', 0, 0]);
    b.extend(0xF000_0000u32.to_le_bytes());
    b.extend([0u8; 16]);
    std::fs::write(dir.path().join("I470"), b).unwrap();
    let err = io::read(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("(FFFC,FFFC)") && err.contains("declares"),
        "{err}"
    );
}

/// MONOCHROME1 (the lowest value white) is read inverted within BitsStored before the rescale,
/// as ITK reads it (the cross-check compares with SimpleITK voxel for voxel), so density still
/// rises with the value (issue 29: it was read as stored, reversing the order vicinity shading
/// depends on). The phantom stores 12 bits with intercept −1024: a voxel read v from MONOCHROME2
/// reads (2¹² − 1 − (v + 1024)) − 1024 = 2047 − v from the same bytes marked MONOCHROME1. A
/// series mixing the two is refused naming the slice.
#[test]
fn monochrome1_reads_inverted_as_itk_reads_it() {
    let (plain, _) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for f in ["I470", "I480", "I490", "I500"] {
        let mut b = std::fs::read(phantom_dir().join(f)).unwrap();
        patch(&mut b, b"MONOCHROME2", b"MONOCHROME1");
        std::fs::write(dir.path().join(f), b).unwrap();
    }
    let (inverted, summary) = io::dicom::read_series(dir.path(), None).unwrap();
    assert!(summary.inverted);
    let (Samples::I16(a), Samples::I16(b)) = (plain.samples(), inverted.samples()) else {
        panic!("the phantom reads as i16")
    };
    assert!(a.iter().zip(b).all(|(&v, &w)| w == 2047 - v));
    let mixed = edited_series("I490", |b| patch(b, b"MONOCHROME2", b"MONOCHROME1"));
    let err = io::dicom::read_series(mixed.path(), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("I490") && err.contains("photometric"), "{err}");
}

/// The top-level elements of an explicit VR little endian file whose data set has no
/// undefined-length element before the pixels (the phantom's slices): (tag, where its header
/// starts, where its value starts, its length).
fn top_level(bytes: &[u8]) -> Vec<((u16, u16), usize, usize, usize)> {
    let u16_at = |i: usize| u16::from_le_bytes([bytes[i], bytes[i + 1]]);
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    // The meta group: (0002,0000) UL at 132 gives its length.
    let mut at = 132 + 12 + u32_at(140);
    let mut out = Vec::new();
    while at + 8 <= bytes.len() {
        let tag = (u16_at(at), u16_at(at + 2));
        let vr = &bytes[at + 4..at + 6];
        let (body, len) = if matches!(vr, b"OB" | b"OW" | b"SQ" | b"UN" | b"UT" | b"OF") {
            (at + 12, u32_at(at + 8))
        } else {
            (at + 8, u16_at(at + 6) as usize)
        };
        out.push((tag, at, body, len));
        at = body + len;
    }
    out
}

/// `bytes` with `insert` placed before the first top-level element whose tag is above `tag`.
fn insert_element(bytes: &[u8], tag: (u16, u16), insert: &[u8]) -> Vec<u8> {
    let at = top_level(bytes)
        .into_iter()
        .find(|e| e.0 > tag)
        .expect("an element after it")
        .1;
    [&bytes[..at], insert, &bytes[at..]].concat()
}

/// Implicit VR little endian: tag, 32-bit length, value.
fn implicit(tag: (u16, u16), value: &[u8]) -> Vec<u8> {
    let mut e = Vec::new();
    e.extend_from_slice(&tag.0.to_le_bytes());
    e.extend_from_slice(&tag.1.to_le_bytes());
    e.extend_from_slice(&(value.len() as u32).to_le_bytes());
    e.extend_from_slice(value);
    e
}

/// An explicit VR UN header with a 32-bit length (u32::MAX: undefined).
fn un_header(tag: (u16, u16), len: u32) -> Vec<u8> {
    let mut e = Vec::new();
    e.extend_from_slice(&tag.0.to_le_bytes());
    e.extend_from_slice(&tag.1.to_le_bytes());
    e.extend_from_slice(b"UN\0\0");
    e.extend_from_slice(&len.to_le_bytes());
    e
}

/// Values sent as VR UN (PS3.5 §6.2.2), as routers and anonymisers send attributes they do not
/// know: a sequence of undefined length whose items are implicit VR (a private sequence, with a
/// nested one), a standard sequence of defined length (its items implicit VR: pydicom-data's
/// `bad_sequence.dcm` has one), and standard attributes, ImagePositionPatient among them, as UN
/// of defined length. Each series reads as the original does, voxel for voxel and placed alike
/// (before, the first two were called corrupt — the implicit items read as explicit VR — and the
/// last read the position's text as bytes).
#[test]
fn values_sent_as_un_are_read_as_the_standard_says() {
    let (plain, _) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    // An item holding CodeValue, CodingSchemeDesignator and a nested sequence of one item.
    let code = [
        implicit((0x0008, 0x0100), b"T-D1100 "),
        implicit((0x0008, 0x0102), b"SRT "),
    ]
    .concat();
    let nested = [
        implicit((0xFFFE, 0xE000), &code),
        implicit((0xFFFE, 0xE000), &code),
    ]
    .concat();
    let item = [code.clone(), implicit((0x0008, 0x2218), &nested)].concat();
    let undefined_un = [
        // Its private creator, explicit VR LO.
        [&[0x09, 0x00, 0x10, 0x00], &b"LO"[..], &[8, 0], b"VENDOR  "].concat(),
        un_header((0x0009, 0x1001), u32::MAX),
        implicit((0xFFFE, 0xE000), &item).into_iter().collect(),
        // An undefined-length item too, closed by its delimiter.
        vec![0xFE, 0xFF, 0x00, 0xE0, 0xFF, 0xFF, 0xFF, 0xFF],
        code.clone(),
        vec![0xFE, 0xFF, 0x0D, 0xE0, 0, 0, 0, 0],
        vec![0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0],
    ]
    .concat();
    let defined_items = implicit((0xFFFE, 0xE000), &code);
    let defined_un = [
        un_header((0x0018, 0x9346), defined_items.len() as u32),
        defined_items,
    ]
    .concat();
    // The placement of every slice sent as UN.
    let placement_as_un = |b: &mut Vec<u8>| {
        for tag in [(0x0020, 0x0032), (0x0020, 0x0037), (0x0028, 0x0030)] {
            let (_, at, body, len) = top_level(b).into_iter().find(|e| e.0 == tag).unwrap();
            let value = b[body..body + len].to_vec();
            b.splice(at..body + len, [un_header(tag, len as u32), value].concat());
        }
    };
    let private_sequence =
        |b: &mut Vec<u8>| *b = insert_element(b, (0x0008, 0xFFFF), &undefined_un);
    let standard_sequence = |b: &mut Vec<u8>| *b = insert_element(b, (0x0018, 0x9345), &defined_un);
    type Case<'a> = (&'a str, &'a [&'a str], &'a dyn Fn(&mut Vec<u8>));
    let cases: Vec<Case> = vec![
        (
            "an undefined-length UN sequence",
            &["I480"],
            &private_sequence,
        ),
        (
            "a defined-length UN standard sequence",
            &["I480", "I500"],
            &standard_sequence,
        ),
        (
            "standard attributes as UN",
            &["I470", "I480", "I490", "I500"],
            &placement_as_un,
        ),
    ];
    for (what, edited, edit) in cases {
        let dir = tempfile::tempdir().unwrap();
        for f in ["I470", "I480", "I490", "I500"] {
            let mut b = std::fs::read(phantom_dir().join(f)).unwrap();
            if edited.contains(&f) {
                edit(&mut b);
            }
            std::fs::write(dir.path().join(f), b).unwrap();
        }
        let (v, _) =
            io::dicom::read_series(dir.path(), None).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(v.dims(), plain.dims(), "{what}");
        assert_eq!(v.geometry, plain.geometry, "{what}");
        assert_eq!(v.samples(), plain.samples(), "{what}");
    }
}

/// A slice of the phantom (`file`) as another series (`tail` replaces its UID's last 20 digits).
fn of_series(file: &str, tail: &[u8; 20]) -> Vec<u8> {
    let mut b = std::fs::read(phantom_dir().join(file)).unwrap();
    patch(&mut b, b"23067202722091553970", tail);
    b
}

/// `bytes` in deflated explicit VR little endian (1.2.840.10008.1.2.1.99): the transfer syntax
/// UID lengthened in the meta group, the data set deflated (raw, as PS3.5 A.5 has it).
fn deflated(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let start = top_level(bytes)[0].1;
    let syntax = b"1.2.840.10008.1.2.1\0";
    let at = bytes[..start]
        .windows(syntax.len())
        .position(|w| w == syntax)
        .unwrap();
    let mut meta = bytes[..start].to_vec();
    meta.splice(
        at..at + syntax.len(),
        b"1.2.840.10008.1.2.1.99".iter().copied(),
    );
    meta[at - 2] = 22; // the UI element's 16-bit length
    let group = u32::from_le_bytes(meta[140..144].try_into().unwrap()) + 2;
    meta[140..144].copy_from_slice(&group.to_le_bytes());
    let mut z = flate2::write::DeflateEncoder::new(meta, flate2::Compression::default());
    z.write_all(&bytes[start..]).unwrap();
    z.finish().unwrap()
}

/// Unreadable files beside a good series (issue 29, item 2: one aborted the read): a deflated
/// image, a truncated slice and an unreadable file of other series, and a file with the magic
/// and nothing readable after it. The series reads as it does alone; `Directory::unreadable`
/// names each with the series its bytes name (the deflated one's inflated to find it). Reading
/// a series one of them belongs to fails with that file's error, and so does a folder of
/// nothing else.
#[test]
fn unreadable_files_fail_only_their_own_series() {
    let (plain, _) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    let dir = edited_series("I470", |_| {});
    let write = |name: &str, b: &[u8]| std::fs::write(dir.path().join(name), b).unwrap();
    write(
        "DEFLATED",
        &deflated(&of_series("I470", b"00000000000000000001")),
    );
    let mut cut = of_series("I480", b"00000000000000000002");
    cut.truncate(cut.len() - 1000);
    write("TRUNCATED", &cut);
    let mut junk = vec![0u8; 128];
    junk.extend_from_slice(b"DICM\x02\x00\x00\x00UL\x04\x00\xff\xff\xff\x7f garbage");
    write("JUNK", &junk);
    let (v, s) = io::dicom::read_series(dir.path(), None).unwrap();
    assert_eq!((s.slices, v.samples()), (4, plain.samples()));
    assert_eq!(v.geometry, plain.geometry);

    let directory = io::dicom::Directory::scan(dir.path()).unwrap();
    let found: Vec<(String, Option<String>)> = (directory.unreadable.iter())
        .map(|u| {
            let name = u.path.file_name().unwrap().to_string_lossy().into_owned();
            (
                name,
                u.series.as_ref().map(|s| s[s.len() - 20..].to_string()),
            )
        })
        .collect();
    let series = |t: &str| Some(t.to_string());
    assert_eq!(
        found,
        [
            ("DEFLATED".into(), series("00000000000000000001")),
            ("JUNK".into(), None),
            ("TRUNCATED".into(), series("00000000000000000002")),
        ]
    );
    let err = directory.unreadable[0].error.to_string();
    assert!(
        err.contains("DEFLATED") && err.contains("1.2.840.10008.1.2.1.99"),
        "{err}"
    );
    // Their own series, asked for by the end of its UID: the file's error.
    for (tail, file, why) in [
        ("00000000000000000002", "TRUNCATED", "truncated"),
        ("00000000000000000001", "DEFLATED", "not supported"),
    ] {
        let err = io::dicom::read_series(dir.path(), Some(tail)).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(file) && msg.contains(why), "{msg}");
    }
    // A truncated slice of the series read fails it, naming the slice (as before).
    let broken = edited_series("I490", |b| b.truncate(b.len() - 1000));
    let err = io::read(broken.path()).unwrap_err().to_string();
    assert!(err.contains("I490") && err.contains("truncated"), "{err}");
    // A folder of only an unreadable file: its error.
    let alone = tempfile::tempdir().unwrap();
    std::fs::write(alone.path().join("TRUNCATED"), &cut).unwrap();
    let err = io::read(alone.path()).unwrap_err().to_string();
    assert!(
        err.contains("TRUNCATED") && err.contains("truncated"),
        "{err}"
    );
}

/// A DICOMDIR whose records reference a folder that is not there (left off a copy) beside one
/// that is: the series present reads; the missing files are unreadable in the series of their
/// SERIES record, and reading that series says they are not there (the whole index was refused).
#[test]
fn a_dicomdir_with_a_missing_folder_reads_the_series_present() {
    use dicom_core::{DataElement, VR};
    use dicom_dictionary_std::tags;
    use dicom_object::InMemDicomObject;
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("DICOM").join("ST1");
    std::fs::create_dir_all(&images).unwrap();
    for f in ["I470", "I480", "I490", "I500"] {
        std::fs::copy(phantom_dir().join(f), images.join(f)).unwrap();
    }
    let record = |kind: &str, id: Option<&str>, series: Option<&str>| {
        let mut r = InMemDicomObject::from_element_iter([DataElement::new(
            tags::DIRECTORY_RECORD_TYPE,
            VR::CS,
            kind,
        )]);
        if let Some(id) = id {
            r.put(DataElement::new(tags::REFERENCED_FILE_ID, VR::CS, id));
        }
        if let Some(uid) = series {
            r.put(DataElement::new(tags::SERIES_INSTANCE_UID, VR::UI, uid));
        }
        r
    };
    let (present, missing) = (
        io::dicom::list_series(&phantom_dir()).unwrap().0[0]
            .uid
            .clone(),
        "1.2.826.0.1.3680043.2.77",
    );
    let mut records = vec![record("SERIES", None, Some(&present))];
    for f in ["I470", "I480", "I490", "I500"] {
        records.push(record("IMAGE", Some(&format!("DICOM\\ST1\\{f}")), None));
    }
    records.push(record("SERIES", None, Some(missing)));
    for f in ["IM1", "IM2"] {
        records.push(record("IMAGE", Some(&format!("DICOM\\ST2\\{f}")), None));
    }
    write_dicomdir(&dir.path().join("DICOMDIR"), records);

    let v = io::read(dir.path()).unwrap();
    assert_eq!(v.samples(), io::read(&phantom_dir()).unwrap().samples());
    let directory = io::dicom::Directory::scan(dir.path()).unwrap();
    let gone: Vec<(String, Option<&str>)> = (directory.unreadable.iter())
        .map(|u| (name_of(&u.path), u.series.as_deref()))
        .collect();
    assert_eq!(
        gone,
        [("IM1".into(), Some(missing)), ("IM2".into(), Some(missing))]
    );
    let err = io::dicom::read_series(dir.path(), Some(missing)).unwrap_err();
    assert!(
        err.to_string().contains("IM1") && err.to_string().contains("not there"),
        "{err}"
    );
}

fn name_of(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

/// The phantom's four slices as one Enhanced CT file (issue 29, item 3): the top-level
/// attributes of I470 without its placement, the frames' pixels in `order` (indices into the
/// slices I470…I500), each frame's position in its PerFrameFunctionalGroupsSequence item (with
/// `frame_content`'s StackID and TemporalPositionIndex), orientation, pixel measures and rescale
/// shared. `edit` changes the object before it is written.
fn enhanced_ct(
    order: &[usize],
    frame_content: &dyn Fn(usize) -> (&'static str, u32),
    edit: &dyn Fn(&mut dicom_object::DefaultDicomObject),
) -> tempfile::TempDir {
    use dicom_core::value::DataSetSequence;
    use dicom_core::{DataElement, PrimitiveValue, VR};
    use dicom_dictionary_std::tags;
    use dicom_object::InMemDicomObject;
    let files = ["I470", "I480", "I490", "I500"];
    let slices: Vec<dicom_object::DefaultDicomObject> = files
        .iter()
        .map(|f| dicom_object::open_file(phantom_dir().join(f)).unwrap())
        .collect();
    let text = |o: &dicom_object::DefaultDicomObject, tag| {
        o.element(tag).unwrap().to_str().unwrap().into_owned()
    };
    let item = |elements: Vec<DataElement<InMemDicomObject>>| {
        InMemDicomObject::from_element_iter(elements)
    };
    let sequence = |tag, items: Vec<InMemDicomObject>| {
        DataElement::new(tag, VR::SQ, DataSetSequence::from(items))
    };
    let first = &slices[0];
    let shared = item(vec![
        sequence(
            tags::PLANE_ORIENTATION_SEQUENCE,
            vec![item(vec![DataElement::new(
                tags::IMAGE_ORIENTATION_PATIENT,
                VR::DS,
                text(first, tags::IMAGE_ORIENTATION_PATIENT),
            )])],
        ),
        sequence(
            tags::PIXEL_MEASURES_SEQUENCE,
            vec![item(vec![DataElement::new(
                tags::PIXEL_SPACING,
                VR::DS,
                text(first, tags::PIXEL_SPACING),
            )])],
        ),
        sequence(
            tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
            vec![item(vec![
                DataElement::new(
                    tags::RESCALE_INTERCEPT,
                    VR::DS,
                    text(first, tags::RESCALE_INTERCEPT),
                ),
                DataElement::new(
                    tags::RESCALE_SLOPE,
                    VR::DS,
                    text(first, tags::RESCALE_SLOPE),
                ),
            ])],
        ),
    ]);
    let per_frame: Vec<InMemDicomObject> = order
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let (stack, time) = frame_content(i);
            item(vec![
                sequence(
                    tags::FRAME_CONTENT_SEQUENCE,
                    vec![item(vec![
                        DataElement::new(tags::STACK_ID, VR::SH, stack),
                        DataElement::new(
                            tags::TEMPORAL_POSITION_INDEX,
                            VR::UL,
                            PrimitiveValue::from(time),
                        ),
                    ])],
                ),
                sequence(
                    tags::PLANE_POSITION_SEQUENCE,
                    vec![item(vec![DataElement::new(
                        tags::IMAGE_POSITION_PATIENT,
                        VR::DS,
                        text(&slices[k], tags::IMAGE_POSITION_PATIENT),
                    )])],
                ),
            ])
        })
        .collect();
    let mut pixels: Vec<u8> = Vec::new();
    for &k in order {
        let e = slices[k].element(tags::PIXEL_DATA).unwrap();
        pixels.extend_from_slice(&e.to_bytes().unwrap());
    }
    let mut obj = dicom_object::open_file(phantom_dir().join("I470")).unwrap();
    for tag in [
        tags::IMAGE_POSITION_PATIENT,
        tags::IMAGE_ORIENTATION_PATIENT,
        tags::PIXEL_SPACING,
        tags::RESCALE_INTERCEPT,
        tags::RESCALE_SLOPE,
    ] {
        obj.remove_element(tag);
    }
    obj.put(DataElement::new(
        tags::NUMBER_OF_FRAMES,
        VR::IS,
        order.len().to_string(),
    ));
    // Enhanced CT Image Storage.
    obj.put(DataElement::new(
        tags::SOP_CLASS_UID,
        VR::UI,
        "1.2.840.10008.5.1.4.1.1.2.1",
    ));
    obj.put(sequence(
        tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE,
        vec![shared],
    ));
    obj.put(sequence(
        tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE,
        per_frame,
    ));
    obj.put(DataElement::new(
        tags::PIXEL_DATA,
        VR::OW,
        PrimitiveValue::from(pixels),
    ));
    edit(&mut obj);
    let dir = tempfile::tempdir().unwrap();
    obj.write_to_file(dir.path().join("ENHANCED")).unwrap();
    dir
}

/// An Enhanced CT of the phantom's slices, its frames stored out of order, reads as the series
/// of files does: every voxel, spacing, origin and axes (before, it was skipped as "images
/// without a position"). The series checks apply to its frames, naming the frame: a missing
/// one, and frames of several stacks, temporal positions or at one position are refused.
#[test]
fn enhanced_multi_frame_images_read_as_their_series() {
    use dicom_core::{DataElement, VR};
    use dicom_dictionary_std::tags;
    let (plain, summary) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    let one_stack = |_| ("1", 1);
    let keep = |_: &mut dicom_object::DefaultDicomObject| {};
    let dir = enhanced_ct(&[2, 0, 3, 1], &one_stack, &keep);
    let (v, s) = io::dicom::read_series(dir.path(), None).unwrap();
    assert_eq!((s.slices, &s.uid), (4, &summary.uid));
    assert_eq!(v.dims(), plain.dims());
    assert_eq!(v.geometry, plain.geometry);
    assert_eq!(v.samples(), plain.samples());

    let refused = |dir: tempfile::TempDir, needles: &[&str]| {
        let err = io::read(dir.path()).unwrap_err();
        let msg = err.to_string();
        assert!(needles.iter().all(|n| msg.contains(n)), "{msg}");
        assert!(
            matches!(err, Error::Format { .. }) && !msg.contains('\n'),
            "{msg}"
        );
    };
    refused(
        enhanced_ct(&[0, 1, 3], &one_stack, &keep),
        &[
            "ENHANCED: frame 2: uneven slice spacing",
            "from ENHANCED frame 1 to ENHANCED frame 2, the series steps 2.0000 mm",
        ],
    );
    refused(
        enhanced_ct(&[0, 1, 2, 3], &|i| (["1", "2"][i % 2], 1), &keep),
        &["holds 2 stacks (StackID 1, 2)"],
    );
    refused(
        enhanced_ct(&[0, 1, 2, 3], &|i| ("1", 1 + i as u32 / 2), &keep),
        &["2 temporal positions"],
    );
    refused(
        enhanced_ct(&[0, 0, 1, 1], &one_stack, &keep),
        &["holds 4 frames at 2 positions"],
    );
    refused(
        enhanced_ct(&[0, 1, 2, 3], &one_stack, &|o| {
            o.put(DataElement::new(tags::NUMBER_OF_FRAMES, VR::IS, "5"));
        }),
        &["PerFrameFunctionalGroupsSequence has 4 items for NumberOfFrames 5"],
    );
    refused(
        enhanced_ct(&[0, 1, 2, 3], &one_stack, &|o| {
            o.remove_element(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
        }),
        &["frame 1: has no PlaneOrientationSequence (per-frame or shared)"],
    );
    // Functional groups in an object of another class (a segmentation): skipped by kind.
    refused(
        enhanced_ct(&[0, 1, 2, 3], &one_stack, &|o| {
            o.put(DataElement::new(
                tags::SOP_CLASS_UID,
                VR::UI,
                "1.2.840.10008.5.1.4.1.1.66.4",
            ));
        }),
        &["only multi-frame objects other than enhanced CT, MR and PET (segmentations"],
    );
}

/// ImageOrientationPatient written to 3 decimals (each cosine off by up to 5e-4, so a norm by
/// 1.2e-3 here) reads as ITK reads it: axes made orthonormal, the slices ordered along them
/// (issue 29: refused as not orthonormal). Directions that are not merely rounded (a dot product
/// of 0.1) are still refused.
#[test]
fn orientation_rounded_to_three_decimals_reads_as_itk_reads_it() {
    use dicom_core::VR;
    use dicom_dictionary_std::tags;
    let s3 = 1.0 / 3f64.sqrt();
    let row = [s3, s3, s3];
    let col = [
        -std::f64::consts::FRAC_1_SQRT_2,
        std::f64::consts::FRAC_1_SQRT_2,
        0.0,
    ];
    let normal = [-s3 / 2f64.sqrt(), -s3 / 2f64.sqrt(), 2.0 * s3 / 2f64.sqrt()];
    let series = |orientation: &str| {
        let dir = tempfile::tempdir().unwrap();
        for (k, f) in ["I470", "I480", "I490", "I500"].iter().enumerate() {
            let mut o = dicom_object::open_file(phantom_dir().join(f)).unwrap();
            o.put_str(tags::IMAGE_ORIENTATION_PATIENT, VR::DS, orientation);
            let p: Vec<String> = (0..3)
                .map(|c| format!("{:.3}", [10.0, 20.0, 30.0][c] + 2.0 * k as f64 * normal[c]))
                .collect();
            o.put_str(tags::IMAGE_POSITION_PATIENT, VR::DS, p.join("\\"));
            o.write_to_file(dir.path().join(f)).unwrap();
        }
        dir
    };
    let rounded: Vec<String> = row.iter().chain(&col).map(|v| format!("{v:.3}")).collect();
    let dir = series(&rounded.join("\\"));
    let v = io::read(dir.path()).unwrap();
    let axes = v.geometry.axes;
    for (got, want) in axes.iter().zip([row, col, normal]) {
        for c in 0..3 {
            assert!((got[c] - want[c]).abs() < 1e-3, "{axes:?}");
        }
    }
    // Orthonormal to rounding of f64.
    let d = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    assert!(d(axes[0], axes[1]).abs() < 1e-12 && (d(axes[1], axes[1]) - 1.0).abs() < 1e-12);
    assert!(
        (v.geometry.spacing[2] - 2.0).abs() < 2e-3,
        "{:?}",
        v.geometry.spacing
    );
    let err = io::read(series("1\\0\\0\\0.1\\1\\0").path()).unwrap_err();
    assert!(err.to_string().contains("not orthonormal"), "{err}");
}

/// A rescale whose results float32 holds exactly (slope 0.5) gives float32, the values those
/// of the stored ones rescaled; one it does not (slope 0.1) stays float64 (issue 29: slope 0.5
/// gave float64, twice the memory for nothing).
#[test]
fn a_fractional_slope_gives_the_narrowest_exact_float() {
    use dicom_core::VR;
    use dicom_dictionary_std::tags;
    let (plain, _) = io::dicom::read_series(&phantom_dir(), None).unwrap();
    let Samples::I16(hu) = plain.samples() else {
        panic!("the phantom reads as i16")
    };
    let with_slope = |slope: &str| {
        let dir = tempfile::tempdir().unwrap();
        for f in ["I470", "I480", "I490", "I500"] {
            let mut o = dicom_object::open_file(phantom_dir().join(f)).unwrap();
            o.put_str(tags::RESCALE_SLOPE, VR::DS, slope);
            o.write_to_file(dir.path().join(f)).unwrap();
        }
        io::read(dir.path()).unwrap()
    };
    // Stored values are HU + 1024 (intercept -1024).
    let half = with_slope("0.5");
    let Samples::F32(v) = half.samples() else {
        panic!("slope 0.5: {:?}", half.samples().scalar_type())
    };
    assert!(hu
        .iter()
        .zip(v)
        .all(|(&h, &x)| x as f64 == (h as f64 + 1024.0) * 0.5 - 1024.0));
    let tenth = with_slope("0.1");
    assert_eq!(tenth.samples().scalar_type(), ScalarType::F64);
}
