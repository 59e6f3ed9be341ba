//! `vicinity render`, `slices`, `demo` and `report` from the command line: the images they write, and bad
//! input giving one line, exit code 2 and no output file.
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
    ] {
        let r = vicinity(&args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}
