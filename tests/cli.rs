//! The command line: outputs (light volumes, images, reports), JSON, and bad input giving one
//! line, exit code 2 and no output file.
#![cfg(feature = "cli")]

use std::path::Path;
use std::process::{Command, Output};

fn vicinity(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vicinity"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn data(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn compute_writes_a_light_volume_aligned_with_its_input_and_reports_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("light.nrrd");
    let o = vicinity(&[
        "compute",
        &data("headsq.nrrd"),
        "-o",
        out.to_str().unwrap(),
        "--directions",
        "12",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "backend",
        "adapter",
        "dims",
        "directions",
        "sweeps",
        "radius",
        "seconds",
        "voxel_directions_per_second",
    ] {
        assert!(json.get(key).is_some(), "{key} missing from {json}");
    }
    assert_eq!(json["backend"], "cpu");
    assert_eq!(json["dims"], serde_json::json!([64, 64, 93]));
    assert_eq!(json["directions"], 12);
    assert_eq!(json["sweeps"], 6);
    // 100 voxel widths of w = 1.5 mm.
    assert_eq!(json["radius"], 150.0);
    let light = vicinity::io::read(&out).unwrap();
    let input = vicinity::io::read(Path::new(&data("headsq.nrrd"))).unwrap();
    assert_eq!(light.dims(), input.dims());
    assert_eq!(light.geometry, input.geometry);
    let vicinity::Samples::F32(v) = light.samples() else {
        panic!("float output")
    };
    assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
    // The library gives the same values.
    let params = vicinity::Params {
        directions: 12,
        ..Default::default()
    };
    assert_eq!(&vicinity::compute(&input, &params).unwrap().values, v);
}

#[test]
fn built_in_default_and_raw_input_and_physical_radius() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("default.nrrd");
    let o = vicinity(&[
        "compute",
        "-o",
        out.to_str().unwrap(),
        "--gzip",
        "--directions",
        "12",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(vicinity::io::read(&out).unwrap().dims(), [64, 64, 93]);

    let raw = dir.path().join("v.raw");
    let values: Vec<u8> = (0..6 * 5 * 4).map(|i| (i * 37 % 7) as u8).collect();
    std::fs::write(&raw, &values).unwrap();
    let out = dir.path().join("raw.nrrd");
    let o = vicinity(&[
        "compute",
        raw.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--raw-dims",
        "6,5,4",
        "--raw-type",
        "u8",
        "--raw-spacing",
        "0.5,0.5,2",
        "--radius",
        "3mm",
        "--occlusion",
        "binary",
        "--no-step-heuristic",
        "--json",
        "--directions",
        "42",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["radius"], 3.0);
    assert_eq!(json["radius_voxels"], 6.0);
    assert_eq!(json["occlusion"], "binary");
    assert_eq!(vicinity::io::read(&out).unwrap().spacing(), [0.5, 0.5, 2.0]);
}

/// Bad input: one line on stderr naming the problem (and the file, where there is one), exit
/// code 2, and no output file, not even a partial one.
#[test]
fn bad_input_exits_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let truncated = dir.path().join("truncated.nrrd");
    std::fs::write(
        &truncated,
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n\x01\x02",
    )
    .unwrap();
    let nan = dir.path().join("nan.nrrd");
    let mut nan_bytes =
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 1 1\nendian: little\nencoding: raw\n\n"
            .to_vec();
    nan_bytes.extend(1.0f32.to_le_bytes());
    nan_bytes.extend(f32::NAN.to_le_bytes());
    std::fs::write(&nan, nan_bytes).unwrap();
    let raw = dir.path().join("short.raw");
    std::fs::write(&raw, [0u8; 10]).unwrap();
    let headsq = data("headsq.nrrd");
    // A DICOM series with one slice cut short, and one whose slices belong to two series of two
    // (a volume beside single images would be read without a choice).
    let cut = dir.path().join("cut-series");
    let mixed = dir.path().join("mixed-series");
    for d in [&cut, &mixed] {
        std::fs::create_dir(d).unwrap();
        for f in ["I470", "I480", "I490", "I500"] {
            std::fs::copy(Path::new(&data("dicom-head-phantom")).join(f), d.join(f)).unwrap();
        }
    }
    let slice = std::fs::read(cut.join("I490")).unwrap();
    std::fs::write(cut.join("I490"), &slice[..slice.len() / 2]).unwrap();
    for f in ["I490", "I500"] {
        let mut other = std::fs::read(mixed.join(f)).unwrap();
        let at = other
            .windows(20)
            .position(|w| w == b"23067202722091553970")
            .unwrap();
        other[at + 19] = b'1';
        std::fs::write(mixed.join(f), other).unwrap();
    }
    let mha = dir.path().join("short.mha");
    std::fs::write(
        &mha,
        b"NDims = 3\nDimSize = 2 2 2\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n\x01",
    )
    .unwrap();
    // A 4-D NIfTI of two frames.
    let series = dir.path().join("series.nii");
    let mut nii = vec![0u8; 352];
    nii[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (i, d) in [4i16, 2, 2, 2, 2, 1, 1, 1].iter().enumerate() {
        nii[40 + 2 * i..42 + 2 * i].copy_from_slice(&d.to_le_bytes());
    }
    nii[70..72].copy_from_slice(&2i16.to_le_bytes());
    nii[108..112].copy_from_slice(&352f32.to_le_bytes());
    nii[344..348].copy_from_slice(b"n+1\0");
    nii.extend([5u8; 16]);
    std::fs::write(&series, nii).unwrap();
    let (cut, mixed, mha, series) = (
        cut.to_str().unwrap(),
        mixed.to_str().unwrap(),
        mha.to_str().unwrap(),
        series.to_str().unwrap(),
    );
    let tf_bad = dir.path().join("bad.tf");
    std::fs::write(&tf_bad, "0 0\n100 2\n").unwrap();
    let tf_clear = dir.path().join("clear.tf");
    std::fs::write(&tf_clear, "0 0\n100 0\n").unwrap();
    let (tf_bad, tf_clear) = (tf_bad.to_str().unwrap(), tf_clear.to_str().unwrap());
    let t = truncated.to_str().unwrap();
    let n = nan.to_str().unwrap();
    let r = raw.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec![t], "truncated"),
        (vec![n], "non-finite value NaN at voxel (1, 0, 0)"),
        (vec!["/nonexistent/volume.nrrd"], "/nonexistent/volume.nrrd"),
        (
            vec![r, "--raw-dims", "4,4,4", "--raw-type", "u8"],
            "short.raw",
        ),
        (
            vec![r, "--raw-dims", "4,4", "--raw-type", "u8"],
            "--raw-dims",
        ),
        (
            vec![r, "--raw-dims", "2,5,1", "--raw-type", "u64"],
            "--raw-type",
        ),
        (
            vec![r, "--raw-dims", "2,5,1"],
            "both --raw-dims and --raw-type",
        ),
        (vec![&headsq, "--directions", "100"], "--directions 100"),
        (vec![&headsq, "--radius", "0"], "radius"),
        (vec![&headsq, "--radius", "ten"], "--radius"),
        (vec![&headsq, "--radius=-5mm"], "radius"),
        (vec![&headsq, "--step-distance", "1000"], "step distance"),
        (vec![&headsq, "--step-tangent", "NaN"], "tangent"),
        (vec![cut], "I490: truncated or corrupt: element (7FE0,0010)"),
        (vec![mixed], "choose one with --series"),
        (vec![mixed, "--series", "1.2.3"], "no series 1.2.3"),
        (vec![mha], "short.mha: truncated"),
        (vec![series], "2 frames: choose one with --frame"),
        (vec![series, "--frame", "2"], "--frame 2"),
        (
            vec![&headsq, "--frame", "1"],
            "--frame 1: the file holds 1 frame",
        ),
        (vec![&headsq, "--series", "1.2"], "--series applies only"),
        (vec![&headsq, "--range", "9..1"], "--range"),
        (vec![&headsq, "--range", "one..2"], "--range"),
        (
            vec![&headsq, "--tf", "/nonexistent/bone.tf"],
            "/nonexistent/bone.tf",
        ),
        (vec![&headsq, "--tf", tf_bad], "bad.tf: line 2"),
        (vec![&headsq, "--tf", tf_clear], "transparent everywhere"),
    ];
    for (args, needle) in cases {
        let out = dir.path().join("out.nrrd");
        let mut full = vec!["compute"];
        full.extend(&args);
        full.extend(["-o", out.to_str().unwrap()]);
        if !args.contains(&"--directions") {
            full.extend(["--directions", "12"]);
        }
        let o = vicinity(&full);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(
            stderr.contains(needle),
            "{args:?}: {stderr:?} lacks {needle:?}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!out.exists(), "{args:?} left an output file");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    }
}

#[test]
fn gpu_backend_runs_or_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.nrrd");
    let o = vicinity(&[
        "compute",
        "-o",
        out.to_str().unwrap(),
        "--backend",
        "gpu",
        "--directions",
        "12",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    if o.status.success() {
        let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(json["backend"], "gpu");
        assert!(json["adapter"].as_str().is_some_and(|a| !a.is_empty()));
        assert!(json["overflowed_lines"].is_u64());
        assert!(out.exists());
    } else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI needs an adapter: {stderr}"
        );
        assert_eq!(o.status.code(), Some(1));
        assert!(stderr.contains("no GPU adapter"), "{stderr}");
        assert!(!out.exists());
    }
}

#[test]
fn output_format_follows_the_name_and_info_describes_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let phantom = data("dicom-head-phantom");
    // An unknown output name is refused before any work, with nothing written.
    let bad = dir.path().join("light.vtk");
    let o = vicinity(&["compute", &phantom, "-o", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown output format"));
    assert!(!bad.exists());
    // DICOM in, MetaImage and NIfTI out: each carries the series' place (LPS, as DICOM).
    for name in ["light.mha", "light.nii.gz"] {
        let out = dir.path().join(name);
        let o = vicinity(&[
            "compute",
            &phantom,
            "-o",
            out.to_str().unwrap(),
            "--directions",
            "12",
            "--radius",
            "4",
            "--backend",
            "cpu",
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let o = vicinity(&["info", out.to_str().unwrap(), "--json"]);
        assert!(o.status.success());
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(j["dims"], serde_json::json!([512, 512, 4]), "{name}");
        assert_eq!(j["type"], "f32");
        assert_eq!(j["orientation"], "LPS", "{name}: {j}");
        assert_eq!(
            j["spacing"],
            serde_json::json!([0.451171875, 0.451171875, 1.0])
        );
        let range = j["range"].as_array().unwrap();
        assert!(range[0].as_f64().unwrap() >= 0.0 && range[1].as_f64().unwrap() <= 1.0);
    }
    let o = vicinity(&["info", &phantom]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    for needle in [
        "DICOM directory, 1 series",
        "4 slices of 512×512, CT",
        "sizes: 512×512×4",
        "type: i16",
        "spacing: 0.451171875 × 0.451171875 × 1",
        "origin: (-115.5, -1.85, 740.21)",
        "left-posterior-superior (index axes point LPS)",
        "range: -1024 .. ",
    ] {
        assert!(text.contains(needle), "{needle:?} not in {text}");
    }
    // A truncated slice of another series beside it: the series reads; `info` names the file,
    // its series and why, in text and JSON (issue 29: it aborted the read).
    let beside = tempfile::tempdir().unwrap();
    for f in ["I470", "I480", "I490", "I500"] {
        std::fs::copy(Path::new(&phantom).join(f), beside.path().join(f)).unwrap();
    }
    let mut cut = std::fs::read(Path::new(&phantom).join("I470")).unwrap();
    let tail = b"23067202722091553970";
    let at = cut.windows(20).position(|w| w == tail).unwrap();
    cut[at..at + 20].copy_from_slice(b"00000000000000000009");
    cut.truncate(cut.len() - 1000);
    std::fs::write(beside.path().join("CUT"), cut).unwrap();
    let folder = beside.path().to_str().unwrap();
    let o = vicinity(&["info", folder]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("sizes: 512×512×4"), "{text}");
    assert!(text.contains("unreadable: 1 DICOM file"), "{text}");
    let line = text.lines().find(|l| l.contains("CUT")).unwrap();
    assert!(
        line.contains("truncated") && line.contains("00000000000000000009]"),
        "{line}"
    );
    let o = vicinity(&["info", folder, "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let u = &j["unreadable"][0];
    assert!(u["file"].as_str().unwrap().ends_with("CUT"), "{j}");
    assert!(
        u["series"]
            .as_str()
            .unwrap()
            .ends_with("00000000000000000009"),
        "{j}"
    );
    assert!(u["error"].as_str().unwrap().contains("truncated"), "{j}");
    assert_eq!(j["dims"], serde_json::json!([512, 512, 4]));
    let o = vicinity(&["info", &data("nope.nii")]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn needed_values_from_iso_range_and_tf_report_what_was_computed() {
    let dir = tempfile::tempdir().unwrap();
    let tf = dir.path().join("bone.tf");
    std::fs::write(&tf, "# bone\n0 0\n1100 0\n1200 0.8\n4000 1\n").unwrap();
    let tf = tf.to_str().unwrap().to_string();
    let run = |extra: &[&str]| {
        let out = dir.path().join("l.nrrd");
        let mut args = vec![
            "compute",
            &data("headsq.nrrd"),
            "-o",
            out.to_str().unwrap(),
            "--directions",
            "12",
            "--backend",
            "cpu",
            "--json",
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
        args.extend(extra.iter().map(|s| s.to_string()));
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = vicinity(&refs);
        assert!(
            o.status.success(),
            "{extra:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let light = vicinity::io::read(&out).unwrap();
        (j, light)
    };
    let (full, full_light) = run(&[]);
    assert_eq!(full["voxels_computed"], 380928);
    assert_eq!(full["voxels_skipped"], 0);
    assert!(full["crop_box"].is_null());
    let vicinity::Samples::F32(all) = full_light.samples() else {
        unreachable!()
    };
    for extra in [
        vec!["--iso", "1150"],
        vec!["--iso", "500,1150"],
        vec!["--range", "1100..4000"],
        vec!["--range=-5..10"],
        vec!["--tf", tf.as_str()],
    ] {
        let (j, light) = run(&extra);
        let computed = j["voxels_computed"].as_u64().unwrap() as usize;
        assert_eq!(
            computed + j["voxels_skipped"].as_u64().unwrap() as usize,
            380928
        );
        assert!(computed > 0 && computed < 380928, "{extra:?}: {j}");
        assert!(j["crop_box"].is_array() && j["crop_box_voxels"].as_u64().unwrap() > 0);
        let vicinity::Samples::F32(part) = light.samples() else {
            unreachable!()
        };
        // Every voxel is either the full run's value or a skipped voxel's 1; at most `computed`
        // voxels can differ from 1.
        let differ = part.iter().zip(all).filter(|(p, f)| p != f).count();
        assert!(
            part.iter().zip(all).all(|(p, f)| p == f || *p == 1.0),
            "{extra:?}"
        );
        assert!(differ <= 380928 - computed, "{extra:?}");
    }
}

fn png_size(path: &Path) -> (u32, u32) {
    let image = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (image.width(), image.height())
}

#[test]
fn render_writes_the_figure_and_single_panels() {
    let dir = tempfile::tempdir().unwrap();
    let light = dir.path().join("light.nrrd");
    let o = vicinity(&[
        "compute",
        "--iso",
        "1150",
        "--directions",
        "42",
        "--backend",
        "cpu",
        "-q",
        "-o",
        light.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let figure = dir.path().join("figure.png");
    let o = vicinity(&[
        "render",
        "--light",
        light.to_str().unwrap(),
        "--iso",
        "1150",
        "--size",
        "120x90",
        "--view=-90,10",
        "--roll",
        "180",
        "--backend",
        "cpu",
        "-o",
        figure.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Three panels side by side under a 24-pixel caption strip.
    assert_eq!(png_size(&figure), (360, 114));
    for shading in ["phong", "vicinity", "modulated", "separate"] {
        let out = dir.path().join(format!("{shading}.png"));
        let o = vicinity(&[
            "render",
            "--iso",
            "500",
            "--directions",
            "12",
            "--size",
            "64x48",
            "--shading",
            shading,
            "--backend",
            "cpu",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{shading}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(png_size(&out), (64, 48), "{shading}");
    }
    // Volume rendering through a preset and through a file.
    let tf = dir.path().join("bone.tf");
    std::fs::write(&tf, "# value opacity r g b\n1000 0\n1300 0.8 1 1 0.9\n").unwrap();
    for tf in ["ct-bone", tf.to_str().unwrap()] {
        let out = dir.path().join("dvr.png");
        let o = vicinity(&[
            "render",
            "--tf",
            tf,
            "--directions",
            "12",
            "--size",
            "48x48",
            "--backend",
            "cpu",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{tf}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(png_size(&out), (144, 72));
    }
}

#[test]
fn slices_show_the_light_volume_and_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let light = dir.path().join("light.nrrd");
    let o = vicinity(&[
        "compute",
        "--directions",
        "12",
        "-q",
        "-o",
        light.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let out = dir.path().join("slices.png");
    let o = vicinity(&[
        "slices",
        light.to_str().unwrap(),
        "--input",
        &data("headsq.nrrd"),
        "--height",
        "100",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // headsq is 64×3.2 by 64×3.2 by 93×1.5 mm: axial 100 wide, coronal and sagittal 147 wide;
    // two rows of a 24-pixel caption and 100 pixels.
    assert_eq!(png_size(&out), (100 + 147 + 147, 2 * 124));
}

#[test]
fn demo_writes_both_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = vicinity(&[
        "demo",
        "-o",
        out.to_str().unwrap(),
        "--directions",
        "12",
        "--size",
        "64x64",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for name in ["headsq-skin.png", "headsq-bone.png"] {
        let path = out.join(name);
        assert!(stdout.contains(path.to_str().unwrap()), "{stdout}");
        assert_eq!(png_size(&path), (192, 88));
    }
    assert!(String::from_utf8_lossy(&o.stderr).contains("demo done in"));
}

#[test]
fn bad_render_input_exits_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.png");
    let o = out.to_str().unwrap();
    let small = dir.path().join("small.nrrd");
    std::fs::write(
        &small,
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nendian: little\nencoding: raw\n\n\
          \0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0",
    )
    .unwrap();
    let over = dir.path().join("over.nrrd");
    let mut bytes =
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 64 64 93\nendian: little\nencoding: raw\n\n"
            .to_vec();
    for i in 0..64 * 64 * 93 {
        bytes.extend((if i == 5 { 1.5f32 } else { 0.5f32 }).to_le_bytes());
    }
    std::fs::write(&over, bytes).unwrap();
    // A light volume of headsq's size placed elsewhere (spacing 1, where headsq's is 3.2 × 3.2 ×
    // 1.5): computed from another scan (issue 29: only the sizes were checked).
    let elsewhere = dir.path().join("elsewhere.nrrd");
    let mut bytes =
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 64 64 93\nendian: little\nencoding: raw\n\n"
            .to_vec();
    bytes.extend((0..64 * 64 * 93).flat_map(|_| 0.5f32.to_le_bytes()));
    std::fs::write(&elsewhere, bytes).unwrap();
    let bad_tf = dir.path().join("bad.tf");
    std::fs::write(&bad_tf, "0 0\n10 2\n").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["render", "-o", o], "--iso V or --tf"),
        (
            vec!["render", "--iso", "500", "-o", "out.jpg"],
            "must be a .png",
        ),
        (
            vec!["render", "--iso", "500", "--view", "90", "-o", o],
            "--view",
        ),
        (
            vec!["render", "--iso", "500", "--size", "0x10", "-o", o],
            "image size",
        ),
        (
            vec!["render", "--iso", "500", "--zoom", "0", "-o", o],
            "zoom",
        ),
        (
            vec!["render", "--tf", "ct-nothing", "-o", o],
            "not a preset",
        ),
        (
            vec!["render", "--tf", bad_tf.to_str().unwrap(), "-o", o],
            "line 2",
        ),
        (
            vec![
                "render",
                "--iso",
                "500",
                "--light",
                small.to_str().unwrap(),
                "-o",
                o,
            ],
            "light volume is 2×2×2",
        ),
        (
            vec![
                "render",
                "--iso",
                "500",
                "--light",
                over.to_str().unwrap(),
                "-o",
                o,
            ],
            "not a light value",
        ),
        (
            vec![
                "render",
                "--iso",
                "500",
                "--light",
                elsewhere.to_str().unwrap(),
                "-o",
                o,
            ],
            "light volume's spacing",
        ),
        (
            vec![
                "render",
                small.to_str().unwrap(),
                "--iso",
                "0",
                "--shading",
                "phong",
                "-o",
                o,
            ],
            "",
        ),
        (vec!["slices", "missing.nrrd", "-o", o], "missing.nrrd"),
        (
            vec!["slices", small.to_str().unwrap(), "--height", "2", "-o", o],
            "--height",
        ),
    ];
    for (args, needle) in cases {
        let r = vicinity(&args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        let stderr = stderr
            .lines()
            .filter(|l| !l.contains("XDG_RUNTIME_DIR"))
            .collect::<Vec<_>>()
            .join("\n");
        if needle.is_empty() {
            // A 2×2×2 volume renders: the smallest accepted.
            assert!(r.status.success(), "{args:?}: {stderr}");
            std::fs::remove_file(&out).unwrap();
            continue;
        }
        assert_eq!(r.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?} left an output");
    }
}

#[test]
fn report_writes_csv_markdown_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let o = vicinity(&[
        "report",
        "--directions",
        "12,42",
        "--reference",
        "162",
        "--backends",
        "cpu",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    // Scenes: well, trench, shell (one method each), two planes (two each) = 7 curves; headsq
    // with both methods = 2; two direction counts each.
    assert_eq!(csv.lines().count(), 1 + 2 * (7 + 2), "{csv}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("headsq (iso 1150)") && md.contains("RMS at 312"));
    assert!(png_size(&out.join("report.png")).0 > 0);
    // Redrawn from the CSV alone: the same table rows.
    let again = dir.path().join("again");
    let o = vicinity(&[
        "report",
        "--replot",
        out.join("report.csv").to_str().unwrap(),
        "-o",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = |md: &str| -> Vec<String> {
        md.lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| scene"))
            .map(String::from)
            .collect()
    };
    let md2 = std::fs::read_to_string(again.join("report.md")).unwrap();
    assert_eq!(table(&md), table(&md2));
    let broken = dir.path().join("broken.csv");
    std::fs::write(&broken, "header\n\"well\",continuum,tpu\n").unwrap();
    for (args, needle) in [
        (vec!["report", "--backends", "tpu"], "tpu"),
        (vec!["report", "--directions", "13"], "13"),
        (vec!["report", "--occlusion", "half"], "half"),
        (
            vec!["report", "a.nrrd", "b.nrrd", "--iso", "1,2,3"],
            "3 values for 2 inputs",
        ),
        (vec!["report", &data("headsq.nrrd")], "give --iso"),
        (
            vec!["report", &data("headsq.nrrd"), "--iso", "99999"],
            "no surface",
        ),
        (
            vec!["report", "--replot", broken.to_str().unwrap()],
            "line 2",
        ),
    ] {
        let r = vicinity(&args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

/// `--memory-limit` that the whole run would exceed computes in bricks, keeps the process's peak
/// memory under the estimate the bricks were sized by and that under the limit (as the run
/// reports it from the OS, and as GNU time measures it where installed), and writes the same
/// light volume, byte for byte, as the whole run; `--brick` does too. The input is gzip-compressed, so it is read whole and the bricks are
/// cut from memory (a raw one is read brick by brick: the next test).
#[test]
fn memory_limit_computes_in_bricks_within_the_limit_and_equals_the_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("phantom.nrrd");
    vicinity::io::write(&input, &vicinity::synthetic::phantom(160), true).unwrap();
    let input = input.to_str().unwrap();
    let out = |name: &str| dir.path().join(name).display().to_string();
    let run = |extra: &[&str], output: &str| compute_json(input, output, &QUICK_JSON, extra);
    let whole = run(&[], &out("whole.nrrd"));
    let whole_peak = whole["peak_resident_bytes"].as_u64().unwrap();
    let limit: u64 = 150 << 20;
    assert!(
        whole_peak > limit,
        "the whole run ({whole_peak} B) must exceed the limit to test it"
    );
    let bricked = run(&["--memory-limit", "150MiB"], &out("bricked.nrrd"));
    assert!(bricked["bricks"].as_u64().unwrap() > 1, "{bricked}");
    assert_eq!(bricked["input_read_by_brick"], false, "{bricked}");
    // The peak is within the estimate the bricks were sized by, and that within the limit.
    let peak = bricked["peak_resident_bytes"].as_u64().unwrap();
    let estimate = bricked["memory_estimate_bytes"].as_u64().unwrap();
    assert!(
        peak <= estimate && estimate <= limit,
        "peak {peak} B, estimate {estimate} B, limit {limit} B: {bricked}"
    );
    let read = |p: &str| std::fs::read(p).unwrap();
    assert!(
        read(&out("whole.nrrd")) == read(&out("bricked.nrrd")),
        "bricked output differs"
    );
    run(&["--brick", "50,70,160"], &out("bricks.nrrd"));
    assert!(
        read(&out("whole.nrrd")) == read(&out("bricks.nrrd")),
        "--brick output differs"
    );
    // The OS's own figure, from outside the process.
    let timed = out("timed.nrrd");
    let mut args = vec!["compute", input, "-o", &timed, "--memory-limit", "150MiB"];
    args.extend(QUICK_JSON);
    if let Some(peak) = gnu_time_peak(&args) {
        assert!(peak <= limit, "GNU time: peak {peak} B over the limit");
    }
}

/// A short CPU run with its JSON summary: the arguments the brick tests share.
const QUICK_JSON: [&str; 7] = [
    "--directions",
    "12",
    "--radius",
    "8",
    "--backend",
    "cpu",
    "--json",
];

/// A short quiet CPU run, long enough in reach for bricks to need halos.
const QUICK_QUIET: [&str; 7] = [
    "--directions",
    "42",
    "--radius",
    "12",
    "--backend",
    "cpu",
    "-q",
];

/// `vicinity compute INPUT -o OUTPUT` with `common` and `extra` arguments, which must succeed;
/// its `--json` report.
fn compute_json(input: &str, output: &str, common: &[&str], extra: &[&str]) -> serde_json::Value {
    let args = [&["compute", input, "-o", output][..], common, extra].concat();
    let o = vicinity(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The peak resident memory GNU time measures for a `vicinity` run with `args`, in bytes (None
/// where /usr/bin/time is absent).
fn gnu_time_peak(args: &[&str]) -> Option<u64> {
    if !Path::new("/usr/bin/time").exists() {
        eprintln!("/usr/bin/time is absent: the run's own peak figure was checked only");
        return None;
    }
    let mut all = vec!["-f", "%M", env!("CARGO_BIN_EXE_vicinity")];
    all.extend(args);
    let o = Command::new("/usr/bin/time").args(&all).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    let kb: u64 = stderr.lines().last().unwrap().trim().parse().unwrap();
    Some(kb << 10)
}

/// A raw input under `--memory-limit` is read brick by brick and the output written brick by
/// brick: the peak stays under the limit *and* under what the input and the output alone would
/// take (so neither was held whole), at least 8 bricks, and the output is byte-identical to the
/// whole run's.
#[test]
fn a_raw_input_is_read_and_written_brick_by_brick_under_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("phantom.nrrd");
    let n = 288;
    vicinity::io::write(&input, &vicinity::synthetic::phantom(n), false).unwrap();
    let input = input.to_str().unwrap();
    let out = |name: &str| dir.path().join(name).display().to_string();
    let run = |extra: &[&str], output: &str| compute_json(input, output, &QUICK_JSON, extra);
    run(&[], &out("whole.nrrd"));
    let limit: u64 = 120 << 20;
    let input_and_output = (n * n * n * (2 + 4)) as u64;
    assert!(
        input_and_output > limit,
        "the input and output alone must exceed the limit"
    );
    let bricked = run(&["--memory-limit", "120MiB"], &out("bricked.nrrd"));
    eprintln!("{bricked}");
    assert_eq!(bricked["input_read_by_brick"], true, "{bricked}");
    assert!(bricked["bricks"].as_u64().unwrap() >= 8, "{bricked}");
    let peak = bricked["peak_resident_bytes"].as_u64().unwrap();
    assert!(
        peak <= limit,
        "peak {peak} B over the limit {limit} B: {bricked}"
    );
    let read = |p: &str| std::fs::read(p).unwrap();
    assert!(
        read(&out("whole.nrrd")) == read(&out("bricked.nrrd")),
        "bricked output differs"
    );
    let timed = out("timed.nrrd");
    let mut args = vec!["compute", input, "-o", &timed, "--memory-limit", "120MiB"];
    args.extend(QUICK_JSON);
    if let Some(peak) = gnu_time_peak(&args) {
        assert!(peak <= limit, "GNU time: peak {peak} B over the limit");
    }
    // Nothing but the input and the outputs is left in the folder (no temporary files).
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["bricked.nrrd", "phantom.nrrd", "timed.nrrd", "whole.nrrd"]
    );
}

/// Every input layout read by brick (NIfTI `.nii`, MetaImage `.mha` and `.mhd`, a big-endian
/// headerless file, a NIfTI 4-D frame) and every output format written by brick, compressed too,
/// give the whole run's light volume: byte for byte where uncompressed, the same values and
/// geometry read back where compressed.
#[test]
fn every_layout_and_output_format_computes_by_brick_as_whole() {
    let dir = tempfile::tempdir().unwrap();
    let volume = vicinity::io::read(Path::new(&data("headsq.nrrd"))).unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    for name in ["in.nii", "in.mha", "in.mhd"] {
        vicinity::io::write(Path::new(&p(name)), &volume, false).unwrap();
    }
    std::fs::write(p("in.raw"), volume.samples().to_bytes(true)).unwrap();
    let compute = |input: &[&str], output: &str, extra: &[&str]| {
        let mut args = vec!["compute"];
        args.extend(input);
        args.extend(["-o", output]);
        args.extend(QUICK_QUIET);
        args.extend(extra);
        let o = vicinity(&args);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let (nii, mha, mhd, raw) = (p("in.nii"), p("in.mha"), p("in.mhd"), p("in.raw"));
    let raw_layout = [
        "--raw-dims",
        "64,64,93",
        "--raw-type",
        "i16",
        "--raw-endian",
        "big",
    ];
    let cases: Vec<Vec<&str>> = vec![
        vec![&nii],
        vec![&mha],
        vec![&mhd],
        [&[raw.as_str()][..], &raw_layout].concat(),
    ];
    let brick = ["--brick", "20,30,40"];
    for (i, input) in cases.iter().enumerate() {
        for (output, gzip) in [
            ("o.nrrd", false),
            ("o.nii", false),
            ("o.mhd", false),
            ("o.nrrd", true),
            ("o.nii.gz", false),
            ("o.mha", true),
        ] {
            let whole = p(&format!("whole{i}-{output}"));
            let bricked = p(&format!("bricked{i}-{output}"));
            let z: &[&str] = if gzip { &["--gzip"] } else { &[] };
            compute(input, &whole, z);
            compute(input, &bricked, &[brick.as_slice(), z].concat());
            let what = format!("{input:?} -> {output} gzip {gzip}");
            let a = vicinity::io::read(Path::new(&whole)).unwrap();
            let b = vicinity::io::read(Path::new(&bricked)).unwrap();
            assert_eq!(a.samples(), b.samples(), "{what}");
            assert_eq!(a.geometry, b.geometry, "{what}");
            if !gzip && !output.ends_with(".gz") {
                let bytes = |f: &str| std::fs::read(f).unwrap();
                if output.ends_with(".mhd") {
                    // The headers differ only in the data file they name.
                    let named = |f: &str| {
                        String::from_utf8(bytes(f))
                            .unwrap()
                            .replace("bricked", "whole")
                    };
                    assert_eq!(named(&whole), named(&bricked), "{what}");
                    let raw = |f: &str| bytes(&f.replace(".mhd", ".raw"));
                    assert!(raw(&whole) == raw(&bricked), "{what}: data files differ");
                } else {
                    assert!(bytes(&whole) == bytes(&bricked), "{what}: bytes differ");
                }
            }
        }
    }
}

/// The GPU (lavapipe in CI) computes bricks read from the file as well: within 1e-5 of the CPU's
/// whole run, as a whole GPU run is.
#[test]
fn bricks_read_by_brick_run_on_the_gpu_too() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.nii");
    vicinity::io::write(
        &input,
        &vicinity::io::read(Path::new(&data("headsq.nrrd"))).unwrap(),
        false,
    )
    .unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    let run = |extra: &[&str], output: &str| {
        let mut args = vec!["compute", input.to_str().unwrap(), "-o", output];
        args.extend(["--directions", "42", "--radius", "12", "--json"]);
        args.extend(extra);
        vicinity(&args)
    };
    assert!(run(&["--backend", "cpu"], &p("cpu.nrrd")).status.success());
    let o = run(&["--backend", "gpu", "--brick", "20,30,40"], &p("gpu.nrrd"));
    if !o.status.success() {
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI needs an adapter: {stderr}"
        );
        assert!(stderr.contains("no GPU adapter"), "{stderr}");
        return;
    }
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["input_read_by_brick"], true, "{json}");
    assert_eq!(json["backend"], "gpu", "{json}");
    let (a, b) = (
        nrrd_values(Path::new(&p("cpu.nrrd"))),
        nrrd_values(Path::new(&p("gpu.nrrd"))),
    );
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(worst <= 1e-5, "GPU bricks differ from the CPU by {worst}");
}

/// A raw NRRD of `dims` u8 voxels, zero but for `set`, written sparse (no disk used).
fn sparse_big_nrrd(path: &Path, dims: [u64; 3], set: &[([u64; 3], u8)]) {
    use std::io::Write;
    let header = format!(
        "NRRD0004\ntype: uint8\ndimension: 3\nsizes: {} {} {}\nencoding: raw\n\n",
        dims[0], dims[1], dims[2]
    );
    let file = std::fs::File::create(path).unwrap();
    (&file).write_all(header.as_bytes()).unwrap();
    file.set_len(header.len() as u64 + dims.iter().product::<u64>())
        .unwrap();
    for &([x, y, z], v) in set {
        let at = header.len() as u64 + (z * dims[1] + y) * dims[0] + x;
        std::os::unix::fs::FileExt::write_all_at(&file, &[v], at).unwrap();
    }
}

/// A volume of 1100 × 1000 × 1000 (past the 2³⁰ voxels of a whole read): `info` describes it
/// from its layout, reading it a slab at a time for the range.
#[test]
fn info_describes_a_volume_past_the_whole_read_limit() {
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.nrrd");
    sparse_big_nrrd(
        &big,
        [1100, 1000, 1000],
        &[([1099, 999, 999], 7), ([3, 500, 2], 200)],
    );
    let o = vicinity(&["info", big.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["dims"], serde_json::json!([1100, 1000, 1000]));
    assert_eq!(json["range"], serde_json::json!([0.0, 200.0]));
    let o = vicinity(&["info", big.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("by brick only"));
}

/// End to end past 2³⁰ voxels (run by hand: `cargo test --release --test cli -- --ignored`; it
/// writes two 4.4 GB light volumes and takes minutes): two different brick plans of a
/// 1030 × 1024 × 1024 volume give byte-identical light volumes of the whole grid.
#[test]
#[ignore = "writes 9 GB and takes minutes"]
fn a_run_past_the_whole_run_limit_is_the_same_for_any_plan() {
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.nrrd");
    let mut set = Vec::new();
    for k in 0..400u64 {
        let (x, y, z) = (k * 2579 % 1030, k * 7919 % 1024, k * 104729 % 1024);
        for d in 0..6 {
            set.push(([x.saturating_sub(d), y, z], 100 + (k % 100) as u8));
        }
    }
    sparse_big_nrrd(&big, [1030, 1024, 1024], &set);
    let p = |name: &str| dir.path().join(name).display().to_string();
    let run = |brick: &str, output: &str| {
        let o = vicinity(&[
            "compute",
            big.to_str().unwrap(),
            "-o",
            output,
            "--brick",
            brick,
            "--directions",
            "12",
            "--radius",
            "3",
            "--backend",
            "cpu",
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    };
    run("1030,1024,256", &p("a.nrrd"));
    run("515,512,1024", &p("b.nrrd"));
    let same = Command::new("cmp")
        .args([p("a.nrrd"), p("b.nrrd")])
        .status()
        .unwrap();
    assert!(same.success(), "the two plans differ");
}

/// Bad input read by brick: a NaN deep in the volume (found only when its brick is read) and a
/// truncated file (found before the run) give one line naming the file, exit 2, and leave no
/// output and no temporary file.
#[test]
fn bad_input_read_by_brick_is_refused_without_leaving_files() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [40usize, 30, 50];
    let mut values = vec![1f32; dims.iter().product()];
    values[((45 * 30) + 20) * 40 + 33] = f32::NAN;
    let nan = dir.path().join("nan.nrrd");
    let volume = vicinity::Volume::from_samples(dims, vicinity::Samples::F32(values)).unwrap();
    vicinity::io::write(&nan, &volume, false).unwrap();
    let short = dir.path().join("short.nii");
    vicinity::io::write(&short, &volume, false).unwrap();
    let len = std::fs::metadata(&short).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&short)
        .unwrap()
        .set_len(len - 4)
        .unwrap();
    for (input, needle) in [
        (&nan, "non-finite value NaN at voxel (33, 20, 45)"),
        (&short, "truncated"),
    ] {
        let output = dir.path().join("light.nrrd");
        let o = vicinity(&[
            "compute",
            input.to_str().unwrap(),
            "-o",
            output.to_str().unwrap(),
            "--brick",
            "16,16,16",
            "--directions",
            "12",
            "--backend",
            "cpu",
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        let name = input.file_name().unwrap().to_str().unwrap();
        assert!(stderr.contains(name) && stderr.contains(needle), "{stderr}");
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left.len(), 2, "{left:?}");
    }
}

/// Bricks as the tasks of a job array: every `--part I/N` of a `--brick` plan, each split into
/// `--shard`s, run as separate processes in shuffled order and merged, give the whole run's light
/// volume byte for byte (each brick's sums are the whole run's there); a wrong part count, a
/// missing, repeated or foreign part, and parts mixed with whole-grid shards are refused with
/// one line, exit 2 and no output.
#[test]
fn brick_parts_run_as_a_job_array_merge_to_the_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("headsq.nrrd");
    vicinity::io::write(
        &input,
        &vicinity::io::read(Path::new(&data("headsq.nrrd"))).unwrap(),
        false,
    )
    .unwrap();
    let input = input.to_str().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    let run = |extra: &[&str]| {
        let mut args = vec!["compute", input];
        args.extend(QUICK_QUIET);
        args.extend(extra);
        vicinity(&args)
    };
    assert!(run(&["-o", &p("whole.nrrd")]).status.success());
    // 3 × 2 × 2 = 12 bricks of at most 24 × 40 × 50, each in 2 shards; in a shuffled order.
    // Task k of the 24 is brick t / 2, shard t % 2 with t = 7k mod 24 (7 is prime to 24).
    let tasks: Vec<(usize, usize)> = (0..24).map(|k| (7 * k % 24 / 2, 7 * k % 24 % 2)).collect();
    let mut files = Vec::new();
    for (b, s) in tasks {
        let file = p(&format!("part{b}-{s}.sums"));
        let (part, shard) = (format!("{b}/12"), format!("{s}/2"));
        let o = run(&[
            "--brick", "24,40,50", "--part", &part, "--shard", &shard, "--sums", &file,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        files.push(file);
    }
    let merge = |files: &[String], output: &str| {
        let mut args = vec!["merge"];
        args.extend(files.iter().map(String::as_str));
        args.extend(["-o", output]);
        vicinity(&args)
    };
    let o = merge(&files, &p("merged.nrrd"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = |f: &str| std::fs::read(f).unwrap();
    assert!(
        bytes(&p("whole.nrrd")) == bytes(&p("merged.nrrd")),
        "merged parts differ"
    );

    // Refusals.
    let foreign = p("foreign.sums");
    let o = run(&[
        "--brick", "32,32,93", "--part", "1/4", "--shard", "1/2", "--sums", &foreign,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let whole_shard = p("shard.sums");
    assert!(run(&["--shard", "0/2", "--sums", &whole_shard])
        .status
        .success());
    let one_line = |o: &Output, needle: &str, what: &str| {
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{what}: {stderr}");
        assert!(stderr.contains(needle), "{what}: {stderr}");
    };
    let o = run(&[
        "--brick",
        "24,40,50",
        "--part",
        "0/8",
        "--sums",
        &p("x.sums"),
    ]);
    one_line(&o, "cuts this grid into 12 bricks", "wrong count");
    let o = run(&[
        "--brick",
        "24,40,50",
        "--sums",
        &p("x.sums"),
        "--shard",
        "0/2",
    ]);
    one_line(&o, "--part", "a brick without a part");
    let missing = &files[1..];
    let mut repeated = files.clone();
    repeated.push(files[3].clone());
    let mut mixed = files.clone();
    mixed.push(foreign.clone());
    let mut with_shard = files.clone();
    with_shard.push(whole_shard.clone());
    for (set, needle, what) in [
        (missing.to_vec(), "missing: brick", "missing"),
        (repeated, "each shard once", "repeated"),
        (mixed, "another brick plan", "another plan"),
        (with_shard, "another brick plan", "parts and shards"),
    ] {
        let out = p("refused.nrrd");
        one_line(&merge(&set, &out), needle, what);
        assert!(!Path::new(&out).exists(), "{what}");
    }
}

#[test]
fn a_memory_limit_too_small_or_malformed_is_refused_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("light.nrrd");
    for limit in ["1MiB", "12XB", "-5G", "0"] {
        let o = vicinity(&[
            "compute",
            &data("headsq.nrrd"),
            "-o",
            output.to_str().unwrap(),
            "--memory-limit",
            limit,
        ]);
        assert_eq!(o.status.code(), Some(2), "{limit}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{limit}: {stderr}");
        assert!(!output.exists(), "{limit}");
    }
}

/// Light values of a float32 NRRD we wrote (raw data after the header).
fn nrrd_values(path: &Path) -> Vec<f32> {
    let light = vicinity::io::read(path).unwrap();
    (0..light.len())
        .map(|i| light.samples().get_f64(i) as f32)
        .collect()
}

/// Direction shards run as separate processes (in any order, as a job array would) and merged
/// give the whole run's light volume (f64 sums added in another order: within 1e-6, and the
/// count of voxels that differ at all is reported); wrong, missing, repeated, truncated and
/// foreign files are refused with one line and exit 2, and nothing is written.
#[test]
fn shards_merge_into_the_whole_run_and_bad_shards_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    let head = data("headsq.nrrd");
    let common = [
        "--directions",
        "162",
        "--radius",
        "30",
        "--backend",
        "cpu",
        "-q",
    ];
    let run = |args: &[&str]| {
        let mut all = args.to_vec();
        all.extend(common);
        let o = vicinity(&all);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["compute", &head, "-o", &path("whole.nrrd")]);
    for i in [3, 0, 2, 1] {
        let shard = format!("{i}/4");
        run(&[
            "compute",
            &head,
            "--shard",
            &shard,
            "--sums",
            &path(&format!("s{i}.sums")),
        ]);
    }
    let o = vicinity(&[
        "merge",
        &path("s2.sums"),
        &path("s0.sums"),
        &path("s3.sums"),
        &path("s1.sums"),
        "-o",
        &path("merged.nrrd"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let whole = nrrd_values(Path::new(&path("whole.nrrd")));
    let merged = nrrd_values(Path::new(&path("merged.nrrd")));
    let differ = whole.iter().zip(&merged).filter(|(a, b)| a != b).count();
    for (a, b) in whole.iter().zip(&merged) {
        assert!((a - b).abs() <= 1e-6, "merged {b} vs whole {a}");
    }
    eprintln!("{differ} of {} voxels differ at all", whole.len());

    // A shard of another run (another radius), a truncated one, one that is not a sums file.
    let o = vicinity(&[
        "compute",
        &head,
        "--shard",
        "0/4",
        "--sums",
        &path("other.sums"),
        "--directions",
        "162",
        "--radius",
        "20",
        "--backend",
        "cpu",
        "-q",
    ]);
    assert!(o.status.success());
    let bytes = std::fs::read(path("s1.sums")).unwrap();
    std::fs::write(path("short.sums"), &bytes[..bytes.len() - 8]).unwrap();
    let mut nan = bytes.clone();
    let at = nan.len() - 8;
    nan[at..].copy_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(path("nan.sums"), &nan).unwrap();
    let [s0, s1, s2, s3] = ["s0", "s1", "s2", "s3"].map(|s| path(&format!("{s}.sums")));
    let out = path("bad.nrrd");
    let cases: [(Vec<String>, &str); 7] = [
        (vec![s0.clone(), s1.clone(), s2.clone()], "missing: 3"),
        (
            vec![s0.clone(), s1.clone(), s1.clone(), s2.clone(), s3.clone()],
            "each shard once",
        ),
        (
            vec![path("other.sums"), s1.clone(), s2.clone(), s3.clone()],
            "another set of parameters",
        ),
        (
            vec![s0.clone(), path("short.sums"), s2.clone(), s3.clone()],
            "truncated",
        ),
        (
            vec![s0.clone(), path("nan.sums"), s2.clone(), s3.clone()],
            "not negative",
        ),
        (
            vec![s0.clone(), head.clone(), s2.clone(), s3.clone()],
            "not a vicinity sums file",
        ),
        (
            vec![s0.clone(), s1.clone(), s2.clone(), path("absent.sums")],
            "absent.sums",
        ),
    ];
    for (files, words) in cases {
        let mut args: Vec<&str> = vec!["merge"];
        args.extend(files.iter().map(String::as_str));
        args.extend(["-o", &out]);
        let o = vicinity(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{words}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(words), "expected {words:?}: {stderr}");
        assert!(!Path::new(&out).exists());
    }
    // No output over a shard (named like a volume here, so only the input check can refuse it),
    // and no shard index past the count.
    let named = path("s0.nrrd");
    std::fs::copy(&s0, &named).unwrap();
    let o = vicinity(&["merge", &named, &s1, &s2, &s3, "-o", &named]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&named).unwrap(), std::fs::read(&s0).unwrap());
    let o = vicinity(&[
        "compute",
        &head,
        "--shard",
        "4/4",
        "--sums",
        &path("x.sums"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!Path::new(&path("x.sums")).exists());
}

/// `gpu-trace` needs no GPU. At 16³ the line kernel's lanes of an x-axis sweep are 16 voxels (32
/// bytes of packed ranks) apart, so each rank load touches one sector per lane (the lockstep
/// kernel's read the y-fastest copy: 2 sectors); a z-axis sweep's lanes read 32 consecutive
/// ranks, 64 bytes, 2 sectors. The host figures are those of the run.
#[test]
fn gpu_trace_reports_the_model_as_json() {
    let o = vicinity(&[
        "gpu-trace",
        "--size",
        "16",
        "--sweeps",
        "3",
        "--directions",
        "42",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let kernels = out["kernels"].as_array().unwrap();
    let names: Vec<&str> = kernels
        .iter()
        .map(|k| k["kernel"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["lockstep", "line"]);
    for report in kernels {
        let class = |name: &str| {
            report["classes"]
                .as_array()
                .unwrap()
                .iter()
                .find(|c| c["class"] == name)
                .unwrap_or_else(|| panic!("no {name} row in {report}"))
                .clone()
        };
        // The lockstep kernel sweeps along x over the y-fastest copy.
        let x = if report["kernel"] == "line" {
            32.0
        } else {
            2.0
        };
        assert_eq!(class("x axis")["rank_sectors_per_request"], x);
        assert_eq!(class("z axis")["rank_sectors_per_request"], 2.0);
        assert_eq!(report["run_sweeps"], 21);
        // A dispatch per pass: the lockstep kernel walks both senses in one pass per sweep (as
        // on hardware, which the model models), the line kernel one per sense; lines of 16
        // voxels hold at most 16 − K − 1 stack entries, so no ring can overflow and no fallback
        // is recorded.
        let passes = if report["kernel"] == "line" { 42 } else { 21 };
        assert_eq!(report["host"]["dispatches"], passes);
        assert_eq!(report["host"]["clears"], 0);
        assert!(
            class("direction mix (3 sweeps)")["global_bytes"]
                .as_f64()
                .unwrap()
                > 0.0
        );
    }
    // Normals as planes: a z-axis sweep reads 4 sectors per component, not 12.
    let normal = |k: usize| {
        kernels[k]["classes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["class"] == "z axis")
            .unwrap()["normal_sectors_per_request"]
            .clone()
    };
    assert_eq!((normal(0), normal(1)), (4.0.into(), 12.0.into()));
}

/// `gpu-bench` checks the GPU against the CPU before it times anything and reports each stage;
/// the passes' device time (timestamps, which lavapipe grants) lies within the host's time for
/// the sweeps.
#[test]
fn gpu_bench_checks_then_reports_stages_as_json() {
    if vicinity::Engine::shared(vicinity::Backend::Gpu).is_err() {
        assert_ne!(
            std::env::var("CI").as_deref(),
            Ok("true"),
            "CI=true but no GPU"
        );
        eprintln!("SKIPPED: no GPU adapter");
        return;
    }
    let headsq = data("headsq.nrrd");
    let o = vicinity(&[
        "gpu-bench",
        "--any-adapter",
        "--size",
        "16",
        "--directions",
        "12",
        "--model-sweeps",
        "1",
        "--check-size",
        "12",
        "--check-volume",
        &headsq,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let checks = report["checks"].as_array().unwrap();
    assert_eq!(checks.len(), 2);
    assert!(checks
        .iter()
        .all(|c| c["max_abs_diff"].as_f64().unwrap() <= 1e-5));
    let row = &report["rows"][0];
    let kernel = row["kernel_s"]
        .as_f64()
        .expect("lavapipe grants timestamps");
    assert!(
        kernel > 0.0 && kernel <= row["sweeps_s"].as_f64().unwrap(),
        "{row}"
    );
    assert_eq!(row["overflowed_walks"], 0);
    assert!(report["model"][0]["requested_bytes"].as_f64().unwrap() > 30.0);
}

/// `vicinity bench` names the CPU, the instruction set it detected and every walk available
/// (issue 33), as this test's own feature detection finds them.
#[test]
fn bench_names_the_instruction_set_and_every_walk_available() {
    let o = vicinity(&[
        "bench",
        "--size",
        "16",
        "--sweeps",
        "1",
        "--repeat",
        "1",
        "--oracle-voxels",
        "10",
        "--cthead",
        "/nonexistent/cthead.nrrd",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    #[cfg(target_arch = "x86_64")]
    let (isa, walks) = {
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        let avx512 = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq");
        // SSE2 is x86-64's baseline: every x86-64 CPU has it.
        let mut walks = vec!["scalar", "lockstep-portable", "lockstep-sse2"];
        walks.extend(avx2.then_some("lockstep-avx2"));
        walks.extend(avx512.then_some("lockstep-avx512"));
        let isa = if avx512 {
            "avx512"
        } else if avx2 {
            "avx2"
        } else {
            "sse2"
        };
        (isa, walks)
    };
    // NEON is aarch64's baseline.
    #[cfg(target_arch = "aarch64")]
    let (isa, walks) = ("neon", vec!["scalar", "lockstep-portable", "lockstep-neon"]);
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    let (isa, walks) = ("portable", vec!["scalar", "lockstep-portable"]);
    assert_eq!(json["isa"], isa);
    assert_eq!(json["walks_available"], serde_json::json!(walks));
    assert_eq!(json["best_walk"], format!("lockstep-{isa}"));
    // By default r-independence is measured with the detected walk (the oracle's rows name no
    // walk: the top-level field does).
    assert_eq!(json["measured_walk"], json["best_walk"]);
    for row in json["radius"].as_array().unwrap() {
        assert_eq!(row["walk"], json["best_walk"], "{row}");
    }
    assert!(
        json["cpu"].as_str().is_some_and(|c| !c.is_empty()),
        "{}",
        json["cpu"]
    );
}

/// `bench --stages` times each stage of every lockstep walk asked for (and of no other walk):
/// every stage a group always runs took time, and the stages' thread time, summed, fits within
/// the pass's wall time on every thread. The last walk listed is the one whose r-independence
/// and oracle speed are measured.
#[test]
fn bench_stages_account_for_each_lockstep_walk() {
    let o = vicinity(&[
        "bench",
        "--size",
        "24",
        "--sweeps",
        "2",
        "--repeat",
        "1",
        "--oracle-voxels",
        "10",
        "--walks",
        "scalar,lockstep-portable",
        "--stages",
        "--cthead",
        "/nonexistent/cthead.nrrd",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["measured_walk"], "lockstep-portable");
    let radius = json["radius"].as_array().unwrap();
    assert_eq!(radius.len(), 2, "{radius:?}");
    for row in radius {
        assert_eq!(row["walk"], "lockstep-portable", "{row}");
    }
    let threads = json["threads"].as_f64().unwrap();
    let rows = json["stages"].as_array().unwrap();
    let volumes: Vec<&str> = rows.iter().map(|r| r["volume"].as_str().unwrap()).collect();
    assert_eq!(volumes, ["phantom 128³", "phantom 24³"]);
    for row in rows {
        assert_eq!(row["walk"], "lockstep-portable", "{row}");
        let stages = row["stage_seconds"].as_object().unwrap();
        let mut names: Vec<&str> = stages.keys().map(String::as_str).collect();
        names.sort();
        let mut expected = [
            "copy-in",
            "window and queue",
            "table levels",
            "keep pass and searches",
            "terms",
        ];
        expected.sort();
        assert_eq!(names, expected, "{row}");
        let seconds = |name: &str| stages[name].as_f64().unwrap();
        for always in ["copy-in", "window and queue", "terms"] {
            assert!(seconds(always) > 0.0, "{always}: {row}");
        }
        let total: f64 = stages.values().map(|s| s.as_f64().unwrap()).sum();
        let wall = row["wall_seconds"].as_f64().unwrap();
        assert!(
            total <= wall * threads,
            "{total} s of stages in {wall} s × {threads} threads"
        );
    }
}
