//! What the tool promises about a user's files (docs/guarantees.md): no output overwrites an
//! input, a two-file output is published whole or not at all and restores what it replaced on
//! failure, temporary files are exclusive and unpredictable, only regular files are read as data,
//! and no radius hangs a run. Each case failed before its fix (issue 16).
#![cfg(feature = "cli")]

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::process::{vicinity_limited, vicinity_within};
use vicinity::{Geometry, Samples, Volume};

const QUICK: [&str; 5] = ["--backend", "cpu", "--directions", "12", "-q"];

fn vicinity(args: &[&str]) -> Output {
    vicinity_within(args, Duration::from_secs(120))
}

/// `compute INPUT -o OUT` with [`QUICK`] under an address-space limit.
fn compute_limited(address_space: u64, input: &Path, output: &Path) -> Output {
    let mut args = vec![
        "compute",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ];
    args.extend(QUICK);
    vicinity_limited(address_space, &args)
}

fn compute(input: &Path, output: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "compute",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ];
    args.extend(QUICK);
    args.extend(extra);
    vicinity(&args)
}

fn headsq() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/headsq.nrrd")
}

/// Bad input: exit 2 and one line (lavapipe's XDG notices aside) containing `needle`.
fn assert_refused(o: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| !l.contains("XDG_RUNTIME_DIR"))
        .collect();
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(lines[0].contains(needle), "{stderr}");
}

/// Files in `dir` whose names start with a dot (where temporaries live).
fn hidden(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn an_output_that_is_the_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.nrrd");
    std::fs::copy(headsq(), &input).unwrap();
    let before = std::fs::read(&input).unwrap();
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    std::os::unix::fs::symlink(&input, dir.path().join("link.nrrd")).unwrap();
    std::fs::hard_link(&input, dir.path().join("hard.nrrd")).unwrap();
    for out in [
        input.clone(),
        sub.join("../in.nrrd"),
        dir.path().join("link.nrrd"),
        dir.path().join("hard.nrrd"),
    ] {
        let o = compute(&input, &out, &[]);
        assert_refused(&o, "is an input of this run");
        assert_eq!(std::fs::read(&input).unwrap(), before, "{out:?}");
    }
    // NIfTI and MetaImage inputs too.
    let head = vicinity::io::read(&headsq()).unwrap();
    for name in ["in.nii", "in.mha"] {
        let p = dir.path().join(name);
        vicinity::io::write(&p, &head, false).unwrap();
        let before = std::fs::read(&p).unwrap();
        assert_refused(&compute(&p, &p, &[]), "is an input of this run");
        assert_eq!(std::fs::read(&p).unwrap(), before, "{name}");
    }
}

/// An `.mhd` output whose usual data file name (`ct.raw`) is the run's input: the new data file
/// takes a free name (`ct.1.raw`), so the input is never touched.
#[test]
fn an_mhd_beside_an_input_of_its_data_file_name_leaves_the_input_untouched() {
    let dir = tempfile::tempdir().unwrap();
    // A headerless input named like the .mhd's data file.
    let raw = dir.path().join("ct.raw");
    let bytes: Vec<u8> = (0..32 * 32 * 32).map(|i| (i * 7 % 251) as u8).collect();
    std::fs::write(&raw, &bytes).unwrap();
    let o = compute(
        &raw,
        &dir.path().join("ct.mhd"),
        &["--raw-dims", "32,32,32", "--raw-type", "u8"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(&raw).unwrap(), bytes);
    let header = std::fs::read_to_string(dir.path().join("ct.mhd")).unwrap();
    assert!(header.contains("ElementDataFile = ct.1.raw\n"), "{header}");
    // A detached NRRD whose data file is scan.raw, written as scan.mhd: the same.
    let nhdr = dir.path().join("scan.nhdr");
    std::fs::write(
        &nhdr,
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 32 32 32\nencoding: raw\ndata file: scan.raw\n",
    )
    .unwrap();
    std::fs::copy(&raw, dir.path().join("scan.raw")).unwrap();
    let o = compute(&nhdr, &dir.path().join("scan.mhd"), &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(dir.path().join("scan.raw")).unwrap(), bytes);
    // Written again over its own pair, it removes its own data file, never the input.
    let o = compute(&nhdr, &dir.path().join("scan.mhd"), &["--gzip"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(dir.path().join("scan.raw")).unwrap(), bytes);
    assert!(!dir.path().join("scan.1.raw").exists());
    let header = std::fs::read_to_string(dir.path().join("scan.mhd")).unwrap();
    assert!(header.contains("ElementDataFile = scan.zraw\n"), "{header}");
}

#[test]
fn a_failed_mhd_write_leaves_the_data_files_as_they_were() {
    let dir = tempfile::tempdir().unwrap();
    // The header cannot be placed: a folder holds its name.
    std::fs::create_dir(dir.path().join("out.mhd")).unwrap();
    std::fs::write(dir.path().join("out.raw"), "precious").unwrap();
    // The library's pair publish fails on the header and leaves out.raw as it was.
    let e = vicinity::io::write(&dir.path().join("out.mhd"), &filled([4, 4, 4], 0.5), false)
        .unwrap_err();
    assert!(matches!(e, vicinity::Error::Io { .. }), "{e}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("out.raw")).unwrap(),
        "precious"
    );
    assert_eq!(hidden(dir.path()), Vec::<String>::new(), "temporaries left");
    // The data file placed for it (out.1.raw: out.raw was taken) is removed again.
    assert!(!dir.path().join("out.1.raw").exists());
    // The CLI finds the folder before computing anything.
    let o = compute(&headsq(), &dir.path().join("out.mhd"), &[]);
    assert_refused(&o, "is a folder");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("out.raw")).unwrap(),
        "precious"
    );
}

fn filled(dims: [usize; 3], value: f32) -> Volume {
    let n = dims.iter().product();
    Volume::new(dims, Samples::F32(vec![value; n]), Geometry::default()).unwrap()
}

/// Two writers racing to one `.mhd` name leave a pair from one of them, never one's header with
/// the other's data (which happened in 3 of 40 rounds).
#[test]
fn concurrent_mhd_writes_publish_whole_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("race.mhd");
    let a = filled([8, 8, 8], 0.25);
    let b = filled([8, 8, 9], 0.75);
    for round in 0..40 {
        std::thread::scope(|s| {
            for v in [&a, &b] {
                let path = &path;
                s.spawn(move || vicinity::io::write(path, v, false).unwrap());
            }
        });
        let got = vicinity::io::read(&path).unwrap_or_else(|e| panic!("round {round}: {e}"));
        assert!(
            got.samples() == a.samples() || got.samples() == b.samples(),
            "round {round}: a mixed pair"
        );
    }
    assert_eq!(hidden(dir.path()), Vec::<String>::new(), "temporaries left");
}

/// The temporary file is created exclusively under an unpredictable name: a link planted at the
/// old predictable name `.NAME.tmp-PID` is not followed, and its target is untouched.
#[test]
fn a_planted_link_at_a_temporary_name_is_not_followed() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim.txt");
    std::fs::write(&victim, "keep").unwrap();
    let out = dir.path().join("o.nrrd");
    let planted = dir
        .path()
        .join(format!(".o.nrrd.tmp-{}", std::process::id()));
    std::os::unix::fs::symlink(&victim, &planted).unwrap();
    vicinity::io::write(&out, &filled([4, 4, 4], 0.5), false).unwrap();
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
    assert_eq!(vicinity::io::read(&out).unwrap().dims(), [4, 4, 4]);
    assert_eq!(
        hidden(dir.path()),
        vec![planted.file_name().unwrap().to_string_lossy().into_owned()]
    );
}

/// Devices and FIFOs are refused as inputs, data files and transfer functions, at once.
#[test]
fn devices_and_fifos_are_not_read_as_data() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.nrrd");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let out = dir.path().join("o.nrrd");
    let limit = Duration::from_secs(20);
    let run = |args: &[&str]| vicinity_within(args, limit);
    let o = out.to_str().unwrap();
    assert_refused(
        &run(&["compute", fifo.to_str().unwrap(), "-o", o]),
        "not a regular file",
    );
    assert_refused(
        &run(&["compute", "/dev/zero", "-o", o]),
        "not a regular file",
    );
    let nhdr = dir.path().join("zero.nhdr");
    std::fs::write(
        &nhdr,
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\ndata file: /dev/zero\n",
    )
    .unwrap();
    assert_refused(
        &run(&["compute", nhdr.to_str().unwrap(), "-o", o]),
        "not a regular file",
    );
    let headsq = headsq();
    assert_refused(
        &run(&[
            "compute",
            headsq.to_str().unwrap(),
            "--tf",
            fifo.to_str().unwrap(),
            "-o",
            o,
        ]),
        "not a regular file",
    );
    assert!(!out.exists());
}

/// A radius far past the volume finishes (it hung: the reach saturated and wrapped).
#[test]
fn a_huge_radius_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.nrrd");
    for radius in ["1e20", "1e300"] {
        let o = compute(&headsq(), &out, &["--radius", radius]);
        assert!(
            o.status.success(),
            "{radius}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

/// A full or closed stdout is one line and exit 1, never a panic.
#[test]
fn a_full_or_closed_stdout_is_an_error_not_a_panic() {
    let headsq = headsq();
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_vicinity"))
        .args(["info", headsq.to_str().unwrap()])
        .stdout(full)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("stdout: No space left"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    // A reader that went away (`| head -1`): the pipe's read end is closed before the run.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_vicinity"))
        .args(["info", headsq.to_str().unwrap(), "--json"])
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(o.status.code(), Some(1), "{stderr}");
}

/// Benchmark sizes outside 2..=1024 are bad input (they panicked or aborted).
#[test]
fn benchmark_sizes_are_checked() {
    for cmd in ["bench", "gpu-bench", "gpu-trace"] {
        for size in ["0", "1", "2000", "100000"] {
            assert_refused(&vicinity(&[cmd, "--size", size]), "--size");
        }
    }
}

/// The README's first command prints no error line on success: probing for a GPU leaves out the
/// GL backend, whose EGL probe made Mesa print "error: XDG_RUNTIME_DIR is invalid" twice.
#[test]
fn the_demo_prints_no_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let o = vicinity(&["demo", "-o", dir.path().to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error")).collect();
    assert!(errors.is_empty(), "{errors:?}");
}

/// Bad input gives exit 2 and one line everywhere: unknown flags, a binary transfer function, a
/// data file that is a folder, a bad --reference (which named --directions).
#[test]
fn bad_input_is_exit_2_and_one_line_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.nrrd");
    let o = out.to_str().unwrap();
    let headsq = headsq();
    let h = headsq.to_str().unwrap();
    assert_refused(&vicinity(&["compute", h, "-o", o, "--foo"]), "--foo");
    assert_refused(&vicinity(&["render", "--iso"]), "--iso");
    let binary = dir.path().join("binary.tf");
    std::fs::write(&binary, [0xffu8, 0xfe, 0, 1, 2]).unwrap();
    assert_refused(
        &vicinity(&["compute", h, "-o", o, "--tf", binary.to_str().unwrap()]),
        "not a text file",
    );
    let mha = dir.path().join("folder.mha");
    std::fs::write(
        &mha,
        "ObjectType = Image\nNDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = sub\n",
    )
    .unwrap();
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    assert_refused(
        &vicinity(&["compute", mha.to_str().unwrap(), "-o", o]),
        "is a folder",
    );
    assert_refused(
        &vicinity(&["report", "--reference", "0", "--no-scenes"]),
        "--reference 0",
    );
    assert!(!out.exists());
}

/// An interrupt while the output is being written removes its temporary file: exit 130, no
/// hidden partial file left (they accumulated, 1–4 MB each).
#[test]
fn an_interrupt_during_the_write_leaves_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    // A 256³ headerless input: 12 directions take a few seconds, and gzip of the 64 MB output
    // about a second more, long enough to catch the write.
    let raw = dir.path().join("big.raw");
    let bytes: Vec<u8> = (0..256usize * 256 * 256)
        .map(|i| ((i * 2_654_435_761) >> 24) as u8)
        .collect();
    std::fs::write(&raw, bytes).unwrap();
    let outdir = dir.path().join("out");
    std::fs::create_dir(&outdir).unwrap();
    let out = outdir.join("o.nrrd");
    let mut child = Command::new(env!("CARGO_BIN_EXE_vicinity"))
        .args([
            "compute",
            raw.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--gzip",
        ])
        .args(["--raw-dims", "256,256,256", "--raw-type", "u8"])
        .args(QUICK)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let caught = loop {
        if !hidden(&outdir).is_empty() {
            break true;
        }
        if child.try_wait().unwrap().is_some() || start.elapsed() > Duration::from_secs(120) {
            break false;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    assert!(caught, "the run ended before its temporary file was seen");
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{stderr}");
    assert_eq!(hidden(&outdir), Vec::<String>::new(), "{stderr}");
    assert!(!out.exists());
}

/// A gzip stream of `head`, `zeros` zero bytes and `tail`, written as it is compressed.
fn gzip_around_zeros(out: &mut impl Write, head: &[u8], zeros: usize, tail: &[u8]) {
    let mut enc = flate2::write::GzEncoder::new(out, flate2::Compression::fast());
    enc.write_all(head).unwrap();
    let block = vec![0u8; 1 << 20];
    let mut left = zeros;
    while left > 0 {
        let n = left.min(block.len());
        enc.write_all(&block[..n]).unwrap();
        left -= n;
    }
    enc.write_all(tail).unwrap();
    enc.finish().unwrap();
}

/// An offset far into a compressed stream (NIfTI vox_offset, NRRD byte skip) costs no memory:
/// under a 250 MB address-space limit a 600 MB offset reads (it was inflated and held: a 31 MB
/// `.nii.gz` was OOM-killed at 21.9 GB).
#[test]
fn offsets_into_compressed_data_are_not_held_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let skip = 600_000_000usize;
    let data: Vec<u8> = (0..512).map(|i| (i % 7) as u8).collect();
    // NIfTI-1: the header of a plain 8³ u8 file with vox_offset moved 600 MB on.
    let plain = dir.path().join("plain.nii");
    let v = Volume::new([8, 8, 8], Samples::U8(data.clone()), Geometry::default()).unwrap();
    vicinity::io::write(&plain, &v, false).unwrap();
    let mut header = std::fs::read(&plain).unwrap()[..352].to_vec();
    header[108..112].copy_from_slice(&(skip as f32).to_le_bytes());
    let nii = dir.path().join("far.nii.gz");
    let mut f = std::fs::File::create(&nii).unwrap();
    gzip_around_zeros(&mut f, &header, skip - 352, &data);
    // NRRD: gzip encoding with a byte skip of 600 MB.
    let nrrd = dir.path().join("far.nrrd");
    let mut f = std::fs::File::create(&nrrd).unwrap();
    write!(
        f,
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: gzip\nbyte skip: {skip}\n\n"
    )
    .unwrap();
    gzip_around_zeros(&mut f, &[], skip, &data);
    drop(f);
    for input in [&nii, &nrrd] {
        let out = dir.path().join("o.nrrd");
        let o = compute_limited(250_000_000, input, &out);
        assert!(
            o.status.success(),
            "{input:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let light = vicinity::io::read(&out).unwrap();
        assert_eq!(light.dims(), [8, 8, 8]);
    }
}

/// A geometry no format can carry (set through the public fields) is refused by every writer,
/// naming the field, and nothing is written (NaN origins and quaternions, 1e300 axes and a
/// 1e-320 spacing were written into files our own readers refuse). Samples that do not fill the
/// sizes are refused too (a 3-value light volume for 2×2×2 was written truncated).
#[test]
fn writers_refuse_what_no_reader_can_read() {
    let dir = tempfile::tempdir().unwrap();
    let bad: Vec<(&str, Geometry)> = vec![
        (
            "origin",
            Geometry {
                origin: [f64::NAN, 0.0, 0.0],
                ..Geometry::default()
            },
        ),
        (
            "axis 1",
            Geometry {
                axes: [[1.0, 0.0, 0.0], [0.0, 1e300, 0.0], [0.0, 0.0, 1.0]],
                ..Geometry::default()
            },
        ),
        (
            "axis 0",
            Geometry {
                axes: [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                ..Geometry::default()
            },
        ),
        (
            "spacing",
            Geometry {
                spacing: [1e-320, 1.0, 1.0],
                ..Geometry::default()
            },
        ),
    ];
    for (what, g) in bad {
        let mut v = filled([2, 2, 2], 0.5);
        v.geometry = g.clone();
        for name in ["o.nrrd", "o.nii", "o.nii.gz", "o.mha", "o.mhd"] {
            let p = dir.path().join(name);
            let e = vicinity::io::write(&p, &v, false).unwrap_err().to_string();
            assert!(
                e.contains(what) && e.contains("not written"),
                "{name} {what}: {e}"
            );
            assert!(!p.exists(), "{name} {what}");
        }
        let light = vicinity::LightVolume {
            dims: [2, 2, 2],
            geometry: g,
            values: vec![0.5; 8],
        };
        assert!(vicinity::io::nrrd::write(&dir.path().join("l.nrrd"), &light, false).is_err());
    }
    let short = vicinity::LightVolume {
        dims: [2, 2, 2],
        geometry: Geometry::default(),
        values: vec![0.5; 3],
    };
    let p = dir.path().join("short.nrrd");
    let e = vicinity::io::nrrd::write(&p, &short, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs 8 values"), "{e}");
    assert!(!p.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

/// A MetaImage axis of 1e300s has a length (it was reported as having none).
#[test]
fn a_huge_metaimage_axis_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\n\
        TransformMatrix = 1e300 0 0 0 1 0 0 0 1\nElementDataFile = LOCAL\n"
        .to_vec();
    bytes.extend([7u8; 8]);
    std::fs::write(&p, bytes).unwrap();
    let v = vicinity::io::read(&p).unwrap();
    assert_eq!(v.geometry.axes[0], [1.0, 0.0, 0.0]);
}

/// A run that cannot fit says so before allocating its working memory (a 1024³ u8 volume needs
/// about 34 GiB and was OOM-killed at 24 GB with no message): one line, exit 1.
#[test]
fn a_run_that_does_not_fit_is_refused_before_it_allocates() {
    let v = filled([64, 64, 64], 0.5);
    let needed = vicinity::memory_needed(&v, &vicinity::Params::default());
    // f32 samples and ranks: 4 + 4 + 12 + 16 + 4 bytes a voxel, the CPU's y-first copy of ranks
    // and normals 4 + 12 (`auto` may run on the CPU), and a fixed cost: 128 MiB for a GPU
    // driver (`auto` loads them to probe), 8 MiB on the CPU; a GPU run needs no copy.
    assert_eq!(needed, 64 * 64 * 64 * 56 + (128 << 20));
    let on = |b| vicinity::memory_needed_on(&v, &vicinity::Params::default(), b);
    assert_eq!(on(vicinity::Backend::Gpu), 64 * 64 * 64 * 40 + (128 << 20));
    assert_eq!(on(vicinity::Backend::Cpu), 64 * 64 * 64 * 56 + (8 << 20));
    assert!(vicinity::check_memory(needed, Some(needed)).is_ok());
    assert!(vicinity::check_memory(needed, None).is_ok());
    let e = vicinity::check_memory(needed, Some(needed - 1)).unwrap_err();
    assert!(matches!(e, vicinity::Error::OutOfMemory { .. }), "{e}");
    // The CLI, on a sparse 1 GiB headerless volume (no disk is used).
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("huge.raw");
    common::zeros_file(&raw, 1 << 30);
    let huge_needed = (1u64 << 30) * 34;
    if vicinity::available_memory().is_some_and(|a| a >= huge_needed) {
        eprintln!("SKIPPED: this machine has room for a 1024³ run");
        return;
    }
    let out = dir.path().join("o.nrrd");
    let o = compute(
        &raw,
        &out,
        &["--raw-dims", "1024,1024,1024", "--raw-type", "u8"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("MiB of memory"), "{stderr}");
    assert!(!out.exists());
}

/// Output problems are found before the run: each case pairs one with an input the run itself
/// would refuse (a NaN sample), and the output's error is the one reported — it used to come only
/// after the whole computation.
#[test]
fn output_problems_are_found_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let nan = dir.path().join("nan.raw");
    let mut values = vec![0.5f32; 32768 * 2];
    values[7] = f32::NAN;
    std::fs::write(&nan, bytemuck::cast_slice::<f32, u8>(&values)).unwrap();
    let raw = ["--raw-dims", "32768,1,2", "--raw-type", "f32"];
    let long = format!("{}.nrrd", "a".repeat(240));
    let cases = [
        (dir.path().join("missing/o.nrrd"), "missing/o.nrrd"),
        (dir.path().join("o.nii"), "NIfTI-1 sizes are at most 32767"),
        (dir.path().join(&long), "too long"),
    ];
    for (out, needle) in cases {
        let o = compute(&nan, &out, &raw);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_ne!(o.status.code(), Some(0), "{stderr}");
        assert!(stderr.contains(needle), "{needle}: {stderr}");
        assert!(!stderr.contains("non-finite"), "{needle}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
    }
    // render: a bad --size is refused before the light volume is computed for it.
    let small = dir.path().join("nan.nrrd");
    std::fs::write(
        &small,
        [
            b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: little\n\n"
                .as_slice(),
            bytemuck::cast_slice::<f32, u8>(&[f32::NAN; 8]),
        ]
        .concat(),
    )
    .unwrap();
    let png = dir.path().join("o.png");
    let o = vicinity(&[
        "render",
        small.to_str().unwrap(),
        "--iso",
        "0.5",
        "--size",
        "0x10",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert_refused(&o, "image size");
}

/// Library misuse through public constructors and fields is an error, not a panic or an abort.
#[test]
fn library_misuse_is_an_error_not_a_panic() {
    use vicinity::heuristic::StepTest;
    use vicinity::tf::TransferFunction;
    // No control points: nothing visible, and a volume rendering through it is refused.
    let empty = TransferFunction { points: vec![] };
    assert!(empty.visible_ranges().is_empty());
    let v = vicinity::synthetic::phantom(8);
    let scene = vicinity::render::Scene::new(&v, None).unwrap();
    let options = vicinity::render::RenderOptions {
        mode: vicinity::render::Mode::Volume(empty),
        shading: vicinity::render::Shading::Phong,
        ..Default::default()
    };
    let e = vicinity::Engine::cpu()
        .render(&scene, &options)
        .unwrap_err();
    assert!(e.to_string().contains("control point"), "{e}");
    // A subset made for another volume.
    let mut field = vicinity::field::Field::new(&v).unwrap();
    let other = vicinity::synthetic::phantom(4);
    let subset = vicinity::subset::Subset::new(&other, &[[500.0, 500.0]]);
    assert!(field.restrict(subset).is_err());
    // Edges below 2 make the smallest phantom instead of panicking.
    assert_eq!(vicinity::synthetic::phantom(0).dims(), [2, 2, 2]);
    assert_eq!(vicinity::synthetic::phantom(1).dims(), [2, 2, 2]);
    // A step distance of 1e10 asked for an 80 GB table.
    let far = vicinity::StepHeuristic {
        distance: 1e10,
        tangent: 1.5,
    };
    assert!(StepTest::new(far, [1.0; 3], 1.0).is_err());
    let near = vicinity::StepHeuristic::default();
    assert!(StepTest::new(near, [1.0, 1.0, f64::NAN], 1.0).is_err());
    assert!(
        StepTest::new(near, [1e-9, 1.0, 1.0], 1.0).is_err(),
        "w far above a spacing"
    );
    // Bytes that are not whole samples.
    assert!(Samples::from_bytes(vicinity::ScalarType::F32, &[0, 0, 0], false).is_err());
    assert_eq!(
        Samples::from_bytes(vicinity::ScalarType::F32, &[0; 8], false)
            .unwrap()
            .len(),
        2
    );
}

/// A huge file whose header declares a small volume is not loaded whole (a 10 GiB sparse `.nii`
/// was OOM-killed, a 10 GiB `.nrrd` cost 10.5 GB before its error): under a 250 MB limit the
/// NIfTI reads its 8³ voxels and the NRRD is refused at once for its extra data.
#[test]
fn huge_files_declaring_small_volumes_are_not_loaded_whole() {
    let dir = tempfile::tempdir().unwrap();
    let data: Vec<u8> = (0..512).map(|i| (i % 5) as u8).collect();
    let v = Volume::new([8, 8, 8], Samples::U8(data), Geometry::default()).unwrap();
    let nii = dir.path().join("sparse.nii");
    vicinity::io::write(&nii, &v, false).unwrap();
    let nrrd = dir.path().join("sparse.nrrd");
    vicinity::io::nrrd::write_volume(&nrrd, &v, false, false).unwrap();
    for p in [&nii, &nrrd] {
        std::fs::OpenOptions::new()
            .write(true)
            .open(p)
            .unwrap()
            .set_len(10 << 30)
            .unwrap();
    }
    let out = dir.path().join("o.nrrd");
    let run = |input: &Path| compute_limited(250_000_000, input, &out);
    let o = run(&nii);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_refused(&run(&nrrd), "more than the 512 that sizes and type declare");
}

/// A DICOM slice padded to 10 GiB is read only through its pixels (the whole file was loaded).
#[test]
fn a_huge_dicom_slice_is_read_only_through_its_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let phantom = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/dicom-head-phantom");
    for f in ["I470", "I480", "I490", "I500"] {
        std::fs::copy(phantom.join(f), dir.path().join(f)).unwrap();
    }
    std::fs::OpenOptions::new()
        .write(true)
        .open(dir.path().join("I480"))
        .unwrap()
        .set_len(10 << 30)
        .unwrap();
    let o = vicinity_limited(
        400_000_000,
        &["info", dir.path().to_str().unwrap(), "--json"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let expected = vicinity::io::read(&phantom).unwrap().dims();
    let json = String::from_utf8_lossy(&o.stdout);
    let dims = format!("\"dims\":[{},{},{}]", expected[0], expected[1], expected[2]);
    assert!(json.contains(&dims), "{json}");
}

/// A fuzzer's find (kept as `fuzz/seeds/dicom/ambiguous-un.dcm`): an element whose VR was
/// mutated reads as UN holding an item. Our length check entered it as a sequence; dicom-rs
/// skipped it as bytes and met a 2.4 GB length behind it, which it allocated. Both readings are
/// now checked, and the file is refused under a 1 GB limit.
#[test]
fn an_element_dicom_rs_could_read_two_ways_is_checked_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    let seed = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/dicom/ambiguous-un.dcm");
    let mut file = vec![0u8; 128];
    file.extend_from_slice(b"DICM");
    file.extend(std::fs::read(seed).unwrap());
    std::fs::write(dir.path().join("slice"), file).unwrap();
    let o = vicinity_limited(1_000_000_000, &["info", dir.path().to_str().unwrap()]);
    assert_refused(&o, "declares 2482438168 bytes");
}

/// Every output gets the mode a new file gets (0666 less the umask), as `cp` or ITK's writers
/// give it: a light volume in a shared folder opens for a colleague or another service (issue
/// 29; every output was 0600 whatever the umask, the exclusive temporary's mode kept through the
/// rename). A light volume, a bricked one, a `.mhd` pair and a sums file, under three umasks.
#[cfg(unix)]
#[test]
fn outputs_take_the_mode_the_umask_gives() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let p = |f: &str| dir.path().join(f).display().to_string();
    let input = headsq().display().to_string();
    let bin = env!("CARGO_BIN_EXE_vicinity");
    for (umask, mode) in [("022", 0o644), ("077", 0o600), ("002", 0o664)] {
        let quick = "--backend cpu --directions 12 -q";
        let script = format!(
            "umask {umask} && {bin} compute {input} -o {} {quick} && \
             {bin} compute {input} -o {} --brick 32,32,32 {quick} && \
             {bin} convert {input} -o {} && \
             {bin} compute {input} --shard 0/2 --sums {} {quick}",
            p("light.nrrd"),
            p("bricked.nii.gz"),
            p("pair.mhd"),
            p("half.sums"),
        );
        let o = Command::new("sh").args(["-c", &script]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for f in [
            "light.nrrd",
            "bricked.nii.gz",
            "pair.mhd",
            "pair.raw",
            "half.sums",
        ] {
            let got = std::fs::metadata(p(f)).unwrap().permissions().mode() & 0o777;
            assert_eq!(got, mode, "{f} under umask {umask}: {got:o}");
            std::fs::remove_file(p(f)).unwrap();
        }
    }
}
