//! Reading a box from a file (`io::layout`) against the whole-file reader, the oracle here
//! (cross-checked against ITK, nibabel and pynrrd in `tests/third_party.rs`): for every real
//! volume in every uncompressed layout we can make, the layout describes the same grid, and any
//! box read from it equals the same box of the volume read whole, samples and geometry; a file
//! the whole reader refuses is refused by the layout with the same message; compressed data has
//! no layout; and a grid past the 2³⁰-voxel limit of a whole read opens a box at a time.

mod common;

use std::path::{Path, PathBuf};

use common::Rng;
use vicinity::brick::sub_volume;
use vicinity::io::layout::{self, RawLayout};
use vicinity::io::raw::RawSpec;
use vicinity::io::ReadOptions;
use vicinity::{Samples, Volume};

fn repo_volume(name: &str) -> Volume {
    vicinity::io::read(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data")
            .join(name),
    )
    .unwrap()
}

/// The files of `volume` in every uncompressed layout: NRRD little- and big-endian, a detached
/// NRRD header with a byte skip, `.nii`, a `.hdr`/`.img` pair, `.mha`, `.mhd`/`.raw`, a
/// MetaImage with `HeaderSize = -1`.
fn layouts_of(volume: &Volume, dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let nrrd = dir.join("v.nrrd");
    vicinity::io::write(&nrrd, volume, false).unwrap();
    files.push(nrrd.clone());
    let be = dir.join("be.nrrd");
    vicinity::io::nrrd::write_volume(&be, volume, false, true).unwrap();
    files.push(be);
    // A detached header whose data file starts with 7 bytes to skip.
    let text = String::from_utf8_lossy(&std::fs::read(&nrrd).unwrap()).into_owned();
    let header_end = text.find("\n\n").unwrap() + 2;
    let bytes = std::fs::read(&nrrd).unwrap();
    let mut data = b"skip me".to_vec();
    data.extend_from_slice(&bytes[header_end..]);
    std::fs::write(dir.join("v.data"), data).unwrap();
    let nhdr = dir.join("v.nhdr");
    let header = &text[..header_end - 1];
    std::fs::write(&nhdr, format!("{header}data file: v.data\nbyte skip: 7\n")).unwrap();
    files.push(nhdr);
    let nii = dir.join("v.nii");
    vicinity::io::write(&nii, volume, false).unwrap();
    files.push(nii.clone());
    // The same NIfTI as a pair: the 348-byte header (magic "ni1", vox_offset 0) and the samples.
    let bytes = std::fs::read(&nii).unwrap();
    let mut hdr = bytes[..348].to_vec();
    hdr[108..112].copy_from_slice(&0f32.to_le_bytes());
    hdr[344..348].copy_from_slice(b"ni1\0");
    std::fs::write(dir.join("v.hdr"), hdr).unwrap();
    std::fs::write(dir.join("v.img"), &bytes[352..]).unwrap();
    files.push(dir.join("v.hdr"));
    for name in ["v.mha", "v.mhd"] {
        vicinity::io::write(&dir.join(name), volume, false).unwrap();
        files.push(dir.join(name));
    }
    // HeaderSize = -1: the samples are the last bytes of the data file, after anything.
    let mhd = std::fs::read_to_string(dir.join("v.mhd")).unwrap();
    let mut raw = b"some preamble".to_vec();
    raw.extend_from_slice(&std::fs::read(dir.join("v.raw")).unwrap());
    std::fs::write(dir.join("tail.raw"), raw).unwrap();
    let tail = mhd.replace(
        "ElementDataFile = v.raw",
        "HeaderSize = -1\nElementDataFile = tail.raw",
    );
    std::fs::write(dir.join("tail.mhd"), tail).unwrap();
    files.push(dir.join("tail.mhd"));
    files
}

fn open(path: &Path) -> RawLayout {
    layout::open(path, &ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .unwrap_or_else(|| panic!("{}: no layout", path.display()))
}

/// Random boxes, the whole grid and single voxels at the corners.
fn boxes(rng: &mut Rng, dims: [usize; 3]) -> Vec<vicinity::brick::Bounds> {
    let mut out = vec![
        dims.map(|n| [0, n - 1]),
        dims.map(|n| [n - 1, n - 1]),
        [[0, 0]; 3],
    ];
    for _ in 0..12 {
        out.push(dims.map(|n| {
            let a = rng.int(0, n - 1);
            let b = rng.int(0, n - 1);
            [a.min(b), a.max(b)]
        }));
    }
    // Whole rows and whole planes (read in one go) with a cut elsewhere.
    out.push([[0, dims[0] - 1], [1.min(dims[1] - 1), dims[1] - 1], [0, 0]]);
    out.push([
        [0, dims[0] - 1],
        [0, dims[1] - 1],
        [dims[2] / 2, dims[2] - 1],
    ]);
    out
}

fn assert_same(a: &Volume, b: &Volume, what: &str) {
    assert_eq!(a.dims(), b.dims(), "{what}");
    assert_eq!(a.samples(), b.samples(), "{what}");
    assert_eq!(a.geometry, b.geometry, "{what}");
}

#[test]
fn every_box_of_every_layout_equals_the_whole_read() {
    let mut rng = Rng(17);
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "headsq.nrrd",
        "stent.nrrd",
        "engine.nii.gz",
        "stroke-t1.nii.gz",
    ] {
        let volume = repo_volume(name);
        let sub = dir.path().join(name.replace('.', "_"));
        std::fs::create_dir(&sub).unwrap();
        for file in layouts_of(&volume, &sub) {
            let what = format!("{name} as {}", file.display());
            let whole = vicinity::io::read(&file).unwrap();
            let l = open(&file);
            assert_eq!(l.dims, whole.dims(), "{what}");
            assert_eq!(l.geometry, whole.geometry, "{what}");
            assert_eq!(l.sample_type(), whole.samples().scalar_type(), "{what}");
            for b in boxes(&mut rng, whole.dims()) {
                let got = l.read_box(b).unwrap();
                assert_same(
                    &got,
                    &sub_volume(&whole, b).unwrap(),
                    &format!("{what} {b:?}"),
                );
            }
        }
    }
}

#[test]
fn headerless_raw_files_and_nifti_scaling_and_frames_read_by_box_as_whole() {
    let mut rng = Rng(5);
    let dir = tempfile::tempdir().unwrap();
    let volume = repo_volume("headsq.nrrd");
    // Headerless, big-endian.
    let raw = dir.path().join("v.raw");
    std::fs::write(&raw, volume.samples().to_bytes(true)).unwrap();
    let spec = RawSpec {
        dims: volume.dims(),
        scalar_type: volume.samples().scalar_type(),
        spacing: [0.5, 0.75, 2.0],
        big_endian: true,
    };
    let whole = vicinity::io::raw::read(&raw, &spec).unwrap();
    let l = vicinity::io::raw::layout(&raw, &spec).unwrap();
    for b in boxes(&mut rng, whole.dims()) {
        assert_same(
            &l.read_box(b).unwrap(),
            &sub_volume(&whole, b).unwrap(),
            "raw",
        );
    }
    // NIfTI scl_slope / scl_inter: the samples become f64 as the whole reader makes them.
    let nii = dir.path().join("v.nii");
    vicinity::io::write(&nii, &volume, false).unwrap();
    let mut bytes = std::fs::read(&nii).unwrap();
    bytes[112..116].copy_from_slice(&2.5f32.to_le_bytes());
    bytes[116..120].copy_from_slice(&(-3.0f32).to_le_bytes());
    std::fs::write(&nii, &bytes).unwrap();
    let whole = vicinity::io::read(&nii).unwrap();
    assert!(matches!(whole.samples(), Samples::F64(_)));
    let l = open(&nii);
    assert_eq!(l.scaling, Some((2.5, -3.0)));
    for b in boxes(&mut rng, whole.dims()) {
        assert_same(
            &l.read_box(b).unwrap(),
            &sub_volume(&whole, b).unwrap(),
            "scaled",
        );
    }
    // A 4-D NIfTI of three frames (each its own values): each frame by box as read whole.
    let mut four = bytes.clone();
    four[112..120].copy_from_slice(&[0; 8]);
    four[40..42].copy_from_slice(&4i16.to_le_bytes());
    four[48..50].copy_from_slice(&3i16.to_le_bytes());
    let frame = four[352..].to_vec();
    for k in 1..3u8 {
        four.extend(frame.iter().map(|&b| b.wrapping_add(k)));
    }
    let nii4 = dir.path().join("four.nii");
    std::fs::write(&nii4, &four).unwrap();
    // And a 4-D MetaImage of the same frames.
    let mha = dir.path().join("four.mha");
    let header = format!(
        "ObjectType = Image\nNDims = 4\nDimSize = {} {} {} 3\nElementType = MET_SHORT\n\
         ElementSpacing = 1 1 1 1\nElementDataFile = LOCAL\n",
        volume.dims()[0],
        volume.dims()[1],
        volume.dims()[2]
    );
    let mut m = header.into_bytes();
    m.extend_from_slice(&four[352..]);
    std::fs::write(&mha, m).unwrap();
    for file in [&nii4, &mha] {
        for f in 0..3 {
            let options = ReadOptions {
                frame: Some(f),
                series: None,
            };
            let whole = vicinity::io::read_with(file, &options).unwrap();
            let l = layout::open(file, &options).unwrap().unwrap();
            for b in boxes(&mut rng, whole.dims()) {
                let what = format!("{} frame {f} {b:?}", file.display());
                assert_same(
                    &l.read_box(b).unwrap(),
                    &sub_volume(&whole, b).unwrap(),
                    &what,
                );
            }
        }
        // Without a frame, both refuse the series alike.
        let a = vicinity::io::read(file).unwrap_err().to_string();
        let b = layout::open(file, &ReadOptions::default())
            .unwrap_err()
            .to_string();
        assert_eq!(a, b);
    }
}

#[test]
fn compressed_data_has_no_layout() {
    let dir = tempfile::tempdir().unwrap();
    let volume = repo_volume("headsq.nrrd");
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/headsq.nrrd");
    assert_eq!(
        layout::open(&shared, &ReadOptions::default()).unwrap(),
        None
    );
    for name in ["v.nrrd", "v.nii.gz", "v.mha", "v.mhd"] {
        let p = dir.path().join(name);
        vicinity::io::write(&p, &volume, true).unwrap();
        assert_eq!(
            layout::open(&p, &ReadOptions::default()).unwrap(),
            None,
            "{name}"
        );
    }
}

/// Every mutation of a file's length, and some of its header, is refused by the layout exactly
/// when the whole reader refuses it, with the same message; where both accept, every box agrees.
#[test]
fn the_layout_refuses_what_the_whole_reader_refuses_with_its_message() {
    let mut rng = Rng(99);
    let dir = tempfile::tempdir().unwrap();
    let volume = repo_volume("headsq.nrrd");
    let mut checked = 0;
    for file in layouts_of(&volume, dir.path()) {
        // The file holding the samples: the file itself, or its data file.
        let data = open(&file).data;
        let original = std::fs::read(&data).unwrap();
        let len = original.len();
        for cut in [len - 1, len - 2, len / 2, 400, 10, 0, len + 1, len + 4096] {
            let mut bytes = original.clone();
            bytes.resize(cut, 0);
            std::fs::write(&data, &bytes).unwrap();
            compare(&file, &mut rng);
            checked += 1;
        }
        std::fs::write(&data, &original).unwrap();
    }
    // Header edits: sizes that do not match the data, a byte skip past the end, a bad HeaderSize.
    let nrrd = dir.path().join("v.nrrd");
    let good = std::fs::read(&nrrd).unwrap();
    let text_end = good.windows(2).position(|w| w == b"\n\n").unwrap();
    for (from, to) in [
        ("sizes: 64 64 93", "sizes: 64 64 94"),
        ("sizes: 64 64 93", "sizes: 64 64 92"),
        ("encoding: raw", "encoding: raw\nbyte skip: 100000000"),
        ("encoding: raw", "encoding: raw\nbyte skip: -1"),
        ("endian: little\n", ""),
        ("sizes: 64 64 93", "sizes: 64 64 0"),
    ] {
        let head = String::from_utf8_lossy(&good[..text_end]).replace(from, to);
        let mut bytes = head.into_bytes();
        bytes.extend_from_slice(&good[text_end..]);
        std::fs::write(&nrrd, bytes).unwrap();
        compare(&nrrd, &mut rng);
        checked += 1;
    }
    let mhd = dir.path().join("v.mhd");
    let good = std::fs::read_to_string(&mhd).unwrap();
    for (from, to) in [
        ("DimSize = 64 64 93", "DimSize = 64 64 94"),
        ("ElementDataFile", "HeaderSize = 5\nElementDataFile"),
        ("ElementDataFile", "HeaderSize = x\nElementDataFile"),
        ("ElementDataFile = v.raw", "ElementDataFile = missing.raw"),
        ("ElementType = MET_SHORT", "ElementType = MET_LONG_LONG"),
    ] {
        std::fs::write(&mhd, good.replace(from, to)).unwrap();
        compare(&mhd, &mut rng);
        checked += 1;
    }
    assert!(checked > 70, "{checked}");
}

/// The layout's verdict on `file` is the whole reader's.
fn compare(file: &Path, rng: &mut Rng) {
    let whole = vicinity::io::read(file);
    let l = layout::open(file, &ReadOptions::default());
    match (whole, l) {
        (Ok(whole), Ok(Some(l))) => {
            for b in boxes(rng, whole.dims()) {
                assert_same(
                    &l.read_box(b).unwrap(),
                    &sub_volume(&whole, b).unwrap(),
                    "mutant",
                );
            }
        }
        (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{}", file.display()),
        (whole, l) => panic!(
            "{}: the whole reader gives {:?}, the layout {:?}",
            file.display(),
            whole.map(|v| v.dims()),
            l.map(|l| l.map(|l| l.dims))
        ),
    }
}

/// A header declaring 2048³ voxels (past the whole reader's 2³⁰) over a sparse file opens by
/// layout and reads a box far into it; the whole reader refuses it with the limit.
#[test]
fn a_grid_past_the_whole_read_limit_opens_a_box_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.nrrd");
    let header = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2048 2048 2048\nencoding: raw\n\n";
    let n = 2048u64;
    let file = std::fs::File::create(&path).unwrap();
    use std::io::Write;
    (&file).write_all(header.as_bytes()).unwrap();
    file.set_len(header.len() as u64 + n * n * n).unwrap();
    // One voxel set far in: (2000, 1500, 1900).
    let at = header.len() as u64 + (1900 * n + 1500) * n + 2000;
    std::os::unix::fs::FileExt::write_all_at(&file, &[201], at).unwrap();
    drop(file);
    let e = vicinity::io::read(&path).unwrap_err().to_string();
    assert!(e.contains("exceed the limit of 1073741824 voxels"), "{e}");
    let l = open(&path);
    assert_eq!(l.voxels(), 1 << 33);
    let b = l
        .read_box([[1990, 2010], [1499, 1501], [1900, 1900]])
        .unwrap();
    assert_eq!(b.dims(), [21, 3, 1]);
    let Samples::U8(v) = b.samples() else {
        panic!("u8")
    };
    assert_eq!(v.iter().map(|&x| x as u32).sum::<u32>(), 201);
    assert_eq!(v[21 + 10], 201);
    assert_eq!(b.geometry.origin, [1990.0, 1499.0, 1900.0]);
    // A box of more than 2³⁰ voxels is still refused, naming the file.
    let e = l
        .read_box([[0, 2047], [0, 2047], [0, 300]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("big.nrrd") && e.contains("limit"), "{e}");
}
