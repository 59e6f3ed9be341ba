//! The second hostile trial (issue 32): each attack that broke a guarantee, kept as a test that
//! failed before its fix. Lost or wrong results first, then inputs that hung or aborted.
#![cfg(feature = "cli")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::process::{vicinity_limited, vicinity_within};

const QUICK: [&str; 5] = ["--backend", "cpu", "--directions", "12", "-q"];

/// Runs the binary, killing it after 60 s (a hang is a failure, not a stuck CI).
fn vicinity(args: &[&str]) -> Output {
    vicinity_within(args, Duration::from_secs(60))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2 with one line of error on stderr holding every one of `words`.
fn refused(o: &Output, words: &[&str]) {
    let err = stderr(o);
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| !l.contains("XDG_RUNTIME_DIR"))
        .collect();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(lines.len(), 1, "one line: {err}");
    for w in words {
        assert!(lines[0].contains(w), "{w:?} not in {:?}", lines[0]);
    }
}

fn headsq() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/headsq.nrrd")
        .display()
        .to_string()
}

/// The sums files of `shards` direction shards of headsq.
fn shards(dir: &Path, shards: usize) -> Vec<PathBuf> {
    (0..shards)
        .map(|i| {
            let path = dir.join(format!("{i}.sums"));
            let shard = format!("{i}/{shards}");
            let input = headsq();
            let mut args = vec!["compute", &input, "--shard", &shard];
            let p = path.display().to_string();
            args.extend(["--sums", &p]);
            args.extend(QUICK);
            let o = vicinity(&args);
            assert!(o.status.success(), "{}", stderr(&o));
            path
        })
        .collect()
}

/// Overwrites the two sums of voxel `voxel` of a sums file.
fn set_sums(path: &Path, voxel: usize, sums: [f64; 2]) {
    let mut bytes = std::fs::read(path).unwrap();
    let start = bytes.windows(2).position(|w| w == b"\n\n").unwrap() + 2 + 16 * voxel;
    bytes[start..start + 8].copy_from_slice(&sums[0].to_le_bytes());
    bytes[start + 8..start + 16].copy_from_slice(&sums[1].to_le_bytes());
    std::fs::write(path, bytes).unwrap();
}

fn merge(files: &[PathBuf], output: &Path) -> Output {
    let names: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
    let mut args: Vec<&str> = vec!["merge"];
    args.extend(names.iter().map(String::as_str));
    let out = output.display().to_string();
    args.extend(["-o", &out]);
    vicinity(&args)
}

/// Item 3: `--shard I/N` (or `--part`) without `--sums` used to compute the whole volume and
/// exit 0, so a job array that forgot `--sums` ran the whole job N times.
/// Runs `compute headsq -o OUT` (radius `radius`) under `strace`, the process killed (SIGKILL, as
/// the OOM killer or a power cut would end it) at the `when`-th call of `syscall`. None where
/// strace is not installed (CI installs it: there its absence fails).
fn killed_at(syscall: &str, when: usize, dir: &Path, radius: &str) -> Option<Output> {
    let strace = Command::new("strace").arg("-V").output();
    if strace.is_err() {
        assert!(std::env::var_os("CI").is_none(), "strace is not installed");
        eprintln!("strace is not installed: the kill-injection trial is not run");
        return None;
    }
    let inject = format!("inject={syscall}:signal=KILL:when={when}");
    let (input, out) = (headsq(), dir.join("o.mhd").display().to_string());
    let mut args = vec!["compute", &input, "-o", &out, "--radius", radius];
    args.extend(QUICK);
    Command::new("strace")
        .args(["-f", "-qq", "-o", "/dev/null", "-e", &inject])
        .arg(env!("CARGO_BIN_EXE_vicinity"))
        .args(&args)
        .output()
        .ok()
}

/// Item 1: replacing a `.mhd` pair is crash-atomic. Killed at every rename, link, unlink and
/// fsync the publish makes, in turn, the header at the output path names a whole data file
/// holding the old light volume or the new one, bit for bit (before, a kill between the data
/// file's rename and the header's left the old header naming a missing file, or beside the new
/// data).
#[test]
fn a_pair_killed_at_any_step_of_its_publish_is_the_old_pair_or_the_new() {
    let work = tempfile::tempdir().unwrap();
    let compute = |dir: &Path, radius: &str| {
        let (input, out) = (headsq(), dir.join("o.mhd").display().to_string());
        let mut args = vec!["compute", &input, "-o", &out, "--radius", radius];
        args.extend(QUICK);
        let o = vicinity(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        vicinity::io::read(&dir.join("o.mhd")).unwrap()
    };
    let new = compute(work.path(), "6");
    let (mut old_seen, mut new_seen) = (0, 0);
    for syscall in [
        "rename",
        "renameat",
        "renameat2",
        "link",
        "linkat",
        "unlink",
        "unlinkat",
        "fsync",
    ] {
        for when in 1..=4 {
            let dir = tempfile::tempdir().unwrap();
            let old = compute(dir.path(), "3");
            assert_ne!(old.samples(), new.samples());
            let Some(o) = killed_at(syscall, when, dir.path(), "6") else {
                return;
            };
            let what = format!("killed at {syscall} #{when}");
            let now = vicinity::io::read(&dir.path().join("o.mhd"))
                .unwrap_or_else(|e| panic!("{what}: the pair is broken: {e}"));
            if now.samples() == old.samples() {
                assert!(
                    !o.status.success(),
                    "{what}: exit 0 but the old pair stands"
                );
                old_seen += 1;
            } else {
                assert!(
                    now.samples() == new.samples(),
                    "{what}: neither old nor new"
                );
                new_seen += usize::from(!o.status.success());
            }
        }
    }
    // The kills fell both before and after the commit (else the trial proved nothing).
    assert!(
        old_seen >= 2 && new_seen >= 1,
        "old {old_seen}, new {new_seen}"
    );
}

/// Item 1: a new data file takes a free name, so it never replaces a file; replacing a pair
/// removes the old data file only where the old header named it by this writer's names, and
/// refuses where that file is an input.
#[test]
fn a_pair_replaces_no_data_file_it_did_not_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = |f: &str| dir.path().join(f);
    let run = |input: &Path, extra: &[&str]| {
        let (input, out) = (
            input.display().to_string(),
            p("o.mhd").display().to_string(),
        );
        let mut args = vec!["compute", &input, "-o", &out];
        args.extend(QUICK);
        args.extend(extra);
        vicinity(&args)
    };
    // A user's file at o.raw, no header: the pair is o.mhd + o.1.raw and o.raw is untouched.
    std::fs::write(p("o.raw"), "precious").unwrap();
    let o = run(Path::new(&headsq()), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(p("o.raw")).unwrap(), "precious");
    let header = std::fs::read_to_string(p("o.mhd")).unwrap();
    assert!(header.ends_with("ElementDataFile = o.1.raw\n"), "{header}");
    // Replaced again: the new data file is o.2.raw (o.raw is taken), and o.1.raw is removed.
    let o = run(Path::new(&headsq()), &["--radius", "4"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["o.2.raw", "o.mhd", "o.raw"]);
    // A header (ITK's, a user's) naming another volume's data file: replacing it keeps that file.
    std::fs::write(p("scan.raw"), "scan").unwrap();
    std::fs::write(
        p("o.mhd"),
        "NDims = 3\nDimSize = 2 2 1\nElementType = MET_UCHAR\nElementDataFile = scan.raw\n",
    )
    .unwrap();
    let o = run(Path::new(&headsq()), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(p("scan.raw")).unwrap(), "scan");
    // The old pair's data file is this run's input: refused before any work, both kept.
    let input = p("o.2.raw");
    std::fs::write(
        p("o.mhd"),
        "NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = o.2.raw\n",
    )
    .unwrap();
    let size = std::fs::metadata(&input).unwrap().len();
    let dims = format!("{},1,1", size);
    let o = run(&input, &["--raw-dims", &dims, "--raw-type", "u8"]);
    refused(&o, &["o.2.raw", "is an input of this run"]);
    assert_eq!(std::fs::metadata(&input).unwrap().len(), size);
}

/// Item 5: the parts of a bricked run computed from two volumes of one size (a task re-run on an
/// updated scan) are refused by `merge`, naming both files: neighbouring parts compare digests of
/// the samples their grown bricks share (before, they merged with exit 0).
#[test]
fn parts_of_another_volume_of_the_same_size_do_not_merge() {
    let dir = tempfile::tempdir().unwrap();
    let p = |f: &str| dir.path().join(f);
    // The "updated scan": headsq with one voxel changed, at brick 0's corner beside bricks 1–7.
    let mut updated = vicinity::io::read(Path::new(&headsq())).unwrap();
    let vicinity::Samples::I16(v) = updated.samples() else {
        panic!("headsq is int16")
    };
    let mut v = v.clone();
    let at = 31 + 64 * (31 + 64 * 46);
    v[at] = v[at].wrapping_add(100);
    let geometry = updated.geometry.clone();
    updated = vicinity::Volume::from_samples([64, 64, 93], vicinity::Samples::I16(v)).unwrap();
    updated.geometry = geometry;
    vicinity::io::write(&p("updated.nrrd"), &updated, false).unwrap();
    let part = |input: &str, brick: usize| {
        let (part, out) = (format!("{brick}/8"), p(&format!("{brick}.sums")));
        let out = out.display().to_string();
        let mut args = vec!["compute", input, "--brick", "32,32,47", "--part", &part];
        args.extend(["--sums", &out]);
        args.extend(QUICK);
        let o = vicinity(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        PathBuf::from(out)
    };
    let old = headsq();
    let new = p("updated.nrrd").display().to_string();
    let mut files: Vec<PathBuf> = (0..8).map(|b| part(&old, b)).collect();
    let o = merge(&files, &p("light.nrrd"));
    assert!(o.status.success(), "{}", stderr(&o));
    // Brick 5 re-run on the updated scan: its samples differ from brick 0's in their overlap.
    files[5] = part(&new, 5);
    let o = merge(&files, &p("mixed.nrrd"));
    refused(&o, &["5.sums", "0.sums", "bricks 0 and 5", "overlap"]);
    assert!(!p("mixed.nrrd").exists());
}

#[test]
fn a_shard_without_sums_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("light.nrrd");
    let (o, input) = (out.display().to_string(), headsq());
    for extra in [["--shard", "0/2"], ["--part", "0/2"]] {
        let mut args = vec!["compute", &input, "-o", &o];
        args.extend(extra);
        args.extend(["--brick", "32,32,32"]);
        args.extend(QUICK);
        refused(&vicinity(&args), &[extra[0], "--sums"]);
        assert!(!out.exists());
    }
}

/// Item 2: sums that are each finite but whose totals overflow merged into an all-NaN light
/// volume with exit 0; a first sum above the second was clamped to 1.
#[test]
fn sums_that_cannot_be_one_runs_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let files = shards(dir.path(), 2);
    let out = dir.path().join("light.nrrd");
    let good = merge(&files, &out);
    assert!(good.status.success(), "{}", stderr(&good));
    std::fs::remove_file(&out).unwrap();

    // Each file finite, their total beyond f64.
    for f in &files {
        set_sums(f, 7, [1.7e308, 1.7e308]);
    }
    refused(
        &merge(&files, &out),
        &["0.sums", "voxel 7", "not the shards of one run"],
    );
    assert!(!out.exists());

    // Σ L·c above Σ L_max·c: no direction gives that.
    set_sums(&files[0], 7, [2.0, 1.0]);
    refused(
        &merge(&files, &out),
        &["0.sums", "voxel 7", "Σ L·c ≤ Σ L_max·c"],
    );
    assert!(!out.exists());
}

/// Item 9 and the messages: a FIFO given as a sums file hung `merge` forever, a directory exited
/// 1, and a pipe "held 18446744073709551293 bytes".
#[test]
fn only_regular_files_are_read_as_sums() {
    let dir = tempfile::tempdir().unwrap();
    let files = shards(dir.path(), 2);
    let out = dir.path().join("light.nrrd");
    let fifo = dir.path().join("fifo.sums");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let folder = dir.path().join("folder.sums");
    std::fs::create_dir(&folder).unwrap();
    for odd in [&fifo, &folder] {
        let name = odd.file_name().unwrap().to_str().unwrap();
        let set = [files[0].clone(), odd.clone()];
        refused(&merge(&set, &out), &[name, "not a regular file"]);
        assert!(!out.exists());
    }
}

/// Rewrites the header of a sums file (its data part kept).
fn edit_header(path: &Path, edit: impl Fn(&str) -> String) {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(2).position(|w| w == b"\n\n").unwrap();
    let header = edit(std::str::from_utf8(&bytes[..end]).unwrap());
    std::fs::write(path, [header.as_bytes(), &bytes[end..]].concat()).unwrap();
}

/// Item 4: a space name was written into headers unchecked (a newline in it made a NRRD that
/// pynrrd refuses), a sums header's `space: evil` merged into a file `info` refuses, and a
/// duplicate sums header key was accepted (the last one won).
#[test]
fn a_space_must_be_a_nrrd_space_and_a_header_key_comes_once() {
    let dir = tempfile::tempdir().unwrap();
    let mut volume = vicinity::synthetic::phantom(6);
    volume.geometry.space = Some("left-posterior-superior\nkinds: evil".into());
    let path = dir.path().join("odd.nrrd");
    let err = vicinity::io::write(&path, &volume, false).err().unwrap();
    assert!(err.to_string().contains("not a NRRD space"), "{err}");
    assert!(!path.exists());
    volume.geometry.space = Some("RAS".into());
    vicinity::io::write(&path, &volume, false).unwrap();

    let files = shards(dir.path(), 2);
    let out = dir.path().join("light.nrrd");
    let with_space = |h: &str, space: &str| {
        let kept: Vec<&str> = h.lines().filter(|l| !l.starts_with("space: ")).collect();
        format!("{}\nspace: {space}", kept.join("\n"))
    };
    for f in &files {
        edit_header(f, |h| with_space(h, "evil"));
    }
    refused(
        &merge(&files, &out),
        &["0.sums", "\"evil\" is not a NRRD space"],
    );
    for f in &files {
        edit_header(f, |h| with_space(h, "right-anterior-superior"));
    }
    let ok = merge(&files, &out);
    assert!(ok.status.success(), "{}", stderr(&ok));
    std::fs::remove_file(&out).unwrap();
    edit_header(&files[1], |h| format!("{h}\nshard: 0/2"));
    refused(&merge(&files, &out), &["1.sums", "two \"shard\" lines"]);
    assert!(!out.exists());
}

/// Item 6: a brick plan was built as one vector: `--brick 1,1,1` on a 1024³ input aborted
/// allocating 103 GB before the first brick, and a crafted 400-byte sums file aborted `merge`
/// the same way. Plans are counted and made a brick at a time now.
#[test]
fn a_plan_of_a_billion_bricks_holds_no_memory() {
    let dir = tempfile::tempdir().unwrap();
    // A sparse 1 GiB raw file: 1024³ samples of zero, none of them on disk.
    let raw = dir.path().join("big.raw");
    common::zeros_file(&raw, 1 << 30);
    let (input, sums) = (raw.display().to_string(), dir.path().join("one.sums"));
    let out = sums.display().to_string();
    let part = format!("{}/{}", 12_345_678, 1u64 << 30);
    let args = [
        "compute",
        &input,
        "--raw-dims",
        "1024,1024,1024",
        "--raw-type",
        "u8",
        "--brick",
        "1,1,1",
        "--part",
        &part,
        "--sums",
        &out,
        "--radius",
        "2",
        "--backend",
        "cpu",
        "--directions",
        "12",
        "-q",
    ];
    let o = vicinity_limited(2 << 30, &args);
    assert!(o.status.success(), "{}", stderr(&o));

    // Its sums file claims 2³⁰ bricks: merging it alone names the first missing ones.
    let o = merge(std::slice::from_ref(&sums), &dir.path().join("light.nrrd"));
    refused(
        &o,
        &[
            "1 of 1073741824 parts given",
            "missing: brick 0/1073741824",
            "more",
        ],
    );
    // A crafted header claiming 2⁴⁰ bricks of a 2⁴⁰-voxel grid: refused as quickly.
    edit_header(&sums, |h| {
        h.lines()
            .map(|l| match l.split_once(": ").map(|(k, _)| k) {
                Some("dims") => "dims: 1048576 1048576 1".to_string(),
                Some("part") => format!("part: 0/{} 1 1 1", 1u64 << 40),
                Some("box") => "box: 0 0 0 0 0 0".to_string(),
                _ => l.to_string(),
            })
            .collect::<Vec<_>>()
            .join("\n")
    });
    let names = [
        sums.display().to_string(),
        "-o".into(),
        dir.path().join("l.nrrd").display().to_string(),
    ];
    let o = vicinity_limited(1 << 30, &["merge", &names[0], &names[1], &names[2]]);
    refused(&o, &["1 of 1099511627776 parts given"]);
}

/// The messages: clap's "required arguments were not provided" was cut to one line without
/// the arguments' names, and `.MHD`/`.MHA`/`.Nii` outputs were written though ITK and nibabel
/// cannot open them by that name.
#[test]
fn messages_name_what_is_missing_and_outputs_have_names_readers_open() {
    refused(&vicinity(&["merge"]), &["--output", "<SUMS>"]);
    let dir = tempfile::tempdir().unwrap();
    let input = headsq();
    for name in [
        "light.MHD",
        "light.Mha",
        "light.Nii",
        "light.nii.GZ",
        "light.NRRD",
    ] {
        let out = dir.path().join(name);
        let o = out.display().to_string();
        let mut args = vec!["compute", &input, "-o", &o];
        args.extend(QUICK);
        refused(&vicinity(&args), &[name, "lowercase"]);
        assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
    }
}

/// Item 12: the memory check read only MemAvailable and the root cgroup-v2 file, missing
/// cgroup v1 and nested cgroups (a job's limit sits in its own cgroup, often below the root).
#[test]
fn the_memory_check_reads_every_cgroup_above_the_process() {
    use vicinity::engine::cgroup_headroom;
    let root = tempfile::tempdir().unwrap();
    let write = |dir: &str, files: &[(&str, u64)]| {
        let d = root.path().join(dir);
        std::fs::create_dir_all(&d).unwrap();
        for (name, value) in files {
            std::fs::write(d.join(name), format!("{value}\n")).unwrap();
        }
    };
    let gib = 1u64 << 30;
    // v1, nested: the job's own limit (2 GiB, 0.5 used) under a parent's (8 GiB, 7 used).
    write(
        "memory/slurm/job_7",
        &[
            ("memory.limit_in_bytes", 2 * gib),
            ("memory.usage_in_bytes", gib / 2),
        ],
    );
    write(
        "memory/slurm",
        &[
            ("memory.limit_in_bytes", 8 * gib),
            ("memory.usage_in_bytes", 7 * gib),
        ],
    );
    write(
        "memory",
        &[
            ("memory.limit_in_bytes", 9223372036854771712),
            ("memory.usage_in_bytes", gib),
        ],
    );
    let v1 = "12:memory:/slurm/job_7\n11:cpu,cpuacct:/slurm/job_7\n0::/";
    assert_eq!(cgroup_headroom(root.path(), v1), Some(gib));
    // v2, nested, in the unified mount: the tighter of the job's and its parent's.
    write(
        "user.slice/job",
        &[("memory.max", 4 * gib), ("memory.current", 3 * gib)],
    );
    let v2 = "0::/user.slice/job";
    assert_eq!(cgroup_headroom(root.path(), v2), Some(gib));
    std::fs::write(root.path().join("user.slice/job/memory.max"), "max\n").unwrap();
    assert_eq!(cgroup_headroom(root.path(), v2), None, "no limit set");
    // A container sees its own cgroup as the mount's root: its limit is read there.
    let container = "4:memory:/docker/abc\n";
    assert_eq!(
        cgroup_headroom(root.path(), container),
        None,
        "root unlimited"
    );
    let root_limit = root.path().join("memory/memory.limit_in_bytes");
    std::fs::write(root_limit, format!("{}\n", 3 * gib)).unwrap();
    assert_eq!(cgroup_headroom(root.path(), container), Some(2 * gib));
}

/// Item 12: `--memory-limit` was not honoured on elongated grids (16 × 16 × 2²⁴ under 200 MiB
/// peaked at 1.16 GB): a brick's line tables span the whole grid's axes and were not counted.
/// Now they are, and a limit they alone exceed is refused before anything runs.
#[test]
fn a_brick_counts_the_line_tables_of_an_elongated_grid() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("long.raw");
    common::zeros_file(&raw, (16 * 16) << 24);
    let (input, out) = (
        raw.display().to_string(),
        dir.path().join("light.nrrd").display().to_string(),
    );
    let args = [
        "compute",
        &input,
        "--raw-dims",
        "16,16,16777216",
        "--raw-type",
        "u8",
        "-o",
        &out,
        "--memory-limit",
        "200MiB",
        "--radius",
        "2",
        "--backend",
        "cpu",
        "--directions",
        "12",
        "-q",
    ];
    refused(&vicinity(&args), &["memory limit of 200", "too small"]);
    assert!(!Path::new(&out).exists());
}

/// The messages: a grid beyond 2⁴⁰ voxels was refused citing the 2³⁰ limit of a volume held
/// whole, as if a bricked run could not take one between the two.
#[test]
fn a_grid_too_large_is_refused_citing_the_limit_that_applies() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("one.raw");
    std::fs::write(&raw, [0u8]).unwrap();
    let (input, out) = (
        raw.display().to_string(),
        dir.path().join("light.nrrd").display().to_string(),
    );
    let run = |dims: &str| {
        let args = [
            "compute",
            &input,
            "--raw-dims",
            dims,
            "--raw-type",
            "u8",
            "-o",
            &out,
            "-q",
        ];
        vicinity(&args)
    };
    refused(
        &run("16384,16384,8192"),
        &["exceed the limit of 1099511627776 voxels of any run"],
    );
    refused(
        &run("16384,16384,2048"),
        &[
            "1073741824 voxels of a volume held whole",
            "bricked run takes up to 1099511627776",
        ],
    );
}

/// Item 13: `info` on a file too large to read whole scans it by slabs for its range, which
/// takes minutes on a TiB: on a terminal it draws the scan's progress (before: nothing until the
/// end), with `-q` or off a terminal it draws nothing. The terminal is `script`'s pseudo-terminal.
#[test]
fn info_shows_the_progress_of_a_long_scan_on_a_terminal() {
    if Command::new("script").arg("--version").output().is_err() {
        assert!(std::env::var_os("CI").is_none(), "script is not installed");
        eprintln!("script (util-linux) is not installed: the terminal trial is not run");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // A sparse raw file of 1024 × 1024 × 1025 zeros: past the 2³⁰ voxels of a whole read.
    let raw = dir.path().join("big.raw");
    common::zeros_file(&raw, 1024 * 1024 * 1025);
    let header = dir.path().join("big.nhdr");
    std::fs::write(
        &header,
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1024 1024 1025\nencoding: raw\ndata file: big.raw\n",
    )
    .unwrap();
    let on_terminal = |extra: &str| {
        let command = format!(
            "{} info {} {extra}",
            env!("CARGO_BIN_EXE_vicinity"),
            header.display()
        );
        let o = Command::new("script")
            .args(["-qec", &command, "/dev/null"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let shown = on_terminal("");
    assert!(shown.contains("scanning for the range: "), "{shown}");
    assert!(shown.contains("/1,074,790,400 voxels"), "{shown}");
    assert!(shown.contains("range: 0 .. 0"), "{shown}");
    let quiet = on_terminal("-q");
    assert!(!quiet.contains("scanning"), "{quiet}");
    assert!(quiet.contains("range: 0 .. 0"), "{quiet}");
    let o = vicinity(&["info", header.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("scanning"), "{}", stderr(&o));
}

/// Messages: a 64 MiB limit was refused on a 32³ volume whose CPU run peaks at 8 MB (every run
/// was charged 64 MiB of fixed cost). The CPU's fixed cost is its own now: the run goes ahead
/// whole, its peak under the limit; `auto`, which loads the GPU drivers to probe them, is charged
/// a driver's and refused, naming `--backend cpu`.
#[test]
fn a_small_volume_runs_on_the_cpu_under_a_small_limit() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("v32.raw");
    let bytes: Vec<u8> = (0..32 * 32 * 32).map(|i| (i * 37 % 251) as u8).collect();
    std::fs::write(&raw, bytes).unwrap();
    let (input, out) = (raw.display().to_string(), dir.path().join("o.nrrd"));
    let out = out.display().to_string();
    let run = |backend: &str| {
        let mut args = vec![
            "compute",
            &input,
            "--raw-dims",
            "32,32,32",
            "--raw-type",
            "u8",
        ];
        args.extend(["-o", &out, "--memory-limit", "64MiB", "--json"]);
        args.extend(["--directions", "12", "--backend", backend]);
        vicinity(&args)
    };
    let o = run("cpu");
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["bricks"], 1, "{report}");
    let peak = report["peak_resident_bytes"].as_u64().unwrap();
    assert!(peak <= 64 << 20, "peak {peak} B over 64 MiB: {report}");
    std::fs::remove_file(&out).unwrap();
    refused(&run("auto"), &["64.0 MiB is too small", "--backend cpu"]);
    assert!(!Path::new(&out).exists());
}

/// Item 12: under an address-space limit (`ulimit -v`) the CPU path aborted allocating, and the
/// GPU path said "no GPU adapter found" with advice to install a driver. The memory check counts
/// what the limit leaves: the CPU run is refused before allocating (exit 1, one line naming
/// `--memory-limit`); a GPU run is refused by it, or, where the driver cannot load, told so.
#[test]
fn an_address_space_limit_is_counted_and_named() {
    let dir = tempfile::tempdir().unwrap();
    // A sparse raw file of 256³ zeros: 16 MB to read, about 750 MiB to compute.
    let raw = dir.path().join("v.raw");
    common::zeros_file(&raw, 1 << 24);
    let (input, out) = (raw.display().to_string(), dir.path().join("o.nrrd"));
    let out = out.display().to_string();
    let run = |dims: &str, backend: &str| {
        let mut args = vec!["compute", &input, "--raw-dims", dims, "--raw-type", "u8"];
        args.extend(["-o", &out, "-q", "--directions", "12", "--backend", backend]);
        vicinity_limited(250_000_000, &args)
    };
    let one_line = |o: &Output| {
        let err = stderr(o);
        // Mesa's own notices aside (its EGL loader, failing under the limit, says so).
        let mesa = |l: &str| l.contains("XDG_RUNTIME_DIR") || l.starts_with("libEGL warning");
        let lines: Vec<&str> = err.lines().filter(|l| !l.is_empty() && !mesa(l)).collect();
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert_eq!(lines.len(), 1, "{err}");
        lines[0].to_string()
    };
    let line = one_line(&run("256,256,256", "cpu"));
    assert!(line.contains("address-space limit"), "{line}");
    assert!(line.contains("--memory-limit"), "{line}");
    // 8³ of the same file on the GPU: lavapipe needs more address space than the limit leaves.
    common::zeros_file(&raw, 512);
    let line = one_line(&run("8,8,8", "gpu"));
    assert!(!line.contains("install a Vulkan driver"), "{line}");
    assert!(
        line.contains("ulimit -v") || line.contains("address-space limit"),
        "{line}"
    );
    assert!(!Path::new(&out).exists());
}

/// Item 10: SIGINT or SIGTERM during a lavapipe run segfaulted in 10–20 % of the trial's tries
/// (`process::exit` ran static destructors while Mesa's compiler thread was live); the handler
/// `_exit`s now. That crash did not reproduce on this project's machines (0 of 140 tries with
/// the old exit, interrupts 0.02–1.5 s into a run), so this is the property kept, not a replay:
/// twelve interrupts spread over a GPU run's start (device, shader compile, sweeps), each exit
/// 130, no output, no temporary file.
#[test]
fn interrupts_during_a_gpu_run_exit_130_every_time() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.nrrd");
    let mut interrupted = 0;
    for (i, millis) in (0..12u64).map(|i| (i, 20 + 60 * i)) {
        let child = Command::new(env!("CARGO_BIN_EXE_vicinity"))
            .args(["compute", &headsq(), "-o", out.to_str().unwrap()])
            .args(["--backend", "gpu", "--directions", "162", "-q"])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(millis));
        let signal = if i % 2 == 0 { "-INT" } else { "-TERM" };
        let sent = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let o = child.wait_with_output().unwrap();
        let what = format!("{signal} after {millis} ms: {}", stderr(&o));
        // A run that finished before the signal is no trial of it.
        if o.status.success() {
            std::fs::remove_file(&out).unwrap();
            continue;
        }
        assert_eq!(o.status.code(), Some(130), "{what}");
        assert!(!out.exists(), "{what}");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert!(left.is_empty(), "{what}: {left:?}");
        interrupted += 1;
    }
    // A headsq GPU run on lavapipe takes over a second: every signal fell inside one.
    assert_eq!(interrupted, 12);
}
