//! `vicinity view`: the real window under Xvfb on lavapipe. A frame shows what `vicinity render`
//! writes for the same view (the command line the viewer prints), a real drag (xdotool) turns
//! the view by the amount the drag gives, a light volume computed in the background shows its
//! coarse direction sets first and ends equal to `compute`'s, closing the window stops that
//! computation, and without a display the command fails in one line. With CI=true a missing
//! xvfb-run or xdotool is a failure, never a skip.

#![cfg(feature = "view")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_vicinity")
}

/// Whether `tool` runs; with CI=true its absence fails the test.
fn have(tool: &str) -> bool {
    let found = Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but {tool} is missing"
        );
        eprintln!("SKIPPED: {tool} is not installed");
    }
    found
}

/// One window test at a time: on two loaded cores, a viewer computing its light volume beside
/// another test's scripted input slowed that one's frames until a press and its release reached
/// egui in the same frame, and a click on the slider was lost.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `script` (bash; `$BIN` is the vicinity binary) on a fresh Xvfb screen.
fn under_x(script: &str) -> Output {
    let out = Command::new("timeout")
        .args(["120", "xvfb-run", "-a", "-s", "-screen 0 1280x1024x24"])
        .args(["bash", "-euc", script])
        .env("BIN", bin())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{script}: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The image's rectangle from the viewer's "image at X,Y WxH" note.
fn image_rect(stderr: &str) -> [u32; 4] {
    let at = stderr.split("image at ").nth(1).expect("the viewer's note");
    let words: Vec<u32> = at
        .split(|c: char| !c.is_ascii_digit())
        .filter(|w| !w.is_empty())
        .take(4)
        .map(|w| w.parse().unwrap())
        .collect();
    [words[0], words[1], words[2], words[3]]
}

fn rgb(path: &Path) -> image::RgbImage {
    image::open(path).unwrap().to_rgb8()
}

/// The image's rectangle of a window screenshot.
fn crop(shot: &image::RgbImage, [x, y, w, h]: [u32; 4]) -> image::RgbImage {
    image::imageops::crop_imm(shot, x, y, w, h).to_image()
}

/// Largest and mean |Δ| over the channels of two images of one size, in 8-bit steps.
fn difference(a: &image::RgbImage, b: &image::RgbImage) -> (u8, f64) {
    assert_eq!(a.dimensions(), b.dimensions());
    let d: Vec<u8> = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| x.abs_diff(*y))
        .collect();
    let mean = d.iter().map(|&v| v as f64).sum::<f64>() / d.len() as f64;
    (d.iter().copied().max().unwrap_or(0), mean)
}

/// Runs the `vicinity render` command line the viewer printed (its `-o view.png` sent to
/// `output`, and `extra` appended).
fn render_printed(command: &str, output: &Path, extra: &[&str]) {
    let words: Vec<&str> = command.split_whitespace().collect();
    assert_eq!(&words[..2], ["vicinity", "render"], "{command}");
    assert_eq!(&words[words.len() - 2..], ["-o", "view.png"], "{command}");
    let out = Command::new(bin())
        .args(&words[1..words.len() - 2])
        .arg("-o")
        .arg(output)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{command}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The printed command's `--name=value`.
fn flag<'a>(command: &'a str, name: &str) -> &'a str {
    let key = format!("--{name}=");
    command
        .split_whitespace()
        .find_map(|w| w.strip_prefix(key.as_str()))
        .unwrap_or_else(|| panic!("{command}: no {key}"))
}

fn temp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// A 42-direction light volume of the built-in head in `dir`.
fn light(dir: &Path) -> PathBuf {
    let path = dir.join("light.nrrd");
    let out = Command::new(bin())
        .args(["compute", "--directions", "42", "-o"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    path
}

/// Bounds between a window frame and `vicinity render`'s PNG of the printed command. On the same
/// renderer (`--backend gpu`, lavapipe) both store round(255·x) of the kernel's same f32 image:
/// equal but for a channel whose value lies within rounding of a half-step, which the GPU's
/// float-to-unorm conversion may round the other way (Vulkan allows it). Against the CPU mirror
/// (`--backend cpu`) the bounds of `tests/render.rs`: no channel off by more than 1/255.
const MAX_STEP: u8 = 1;
/// Channels that round the other way are rare: fewer than one in a thousand (measured: at most
/// one in 48 000, on lavapipe against either renderer).
const MEAN_STEPS: f64 = 1e-3;

#[test]
fn a_frame_shows_what_render_writes_for_the_printed_view() {
    let _alone = alone();
    if !have("xvfb-run") {
        return;
    }
    let dir = temp();
    let light = light(dir.path());
    let cases: [(&str, &[&str]); 3] = [
        ("bone", &["--iso", "1150", "--size", "240x200"]),
        (
            "tf",
            &[
                "--tf",
                "ct-bone",
                "--shading",
                "vicinity",
                "--size",
                "200x240",
                "--view=30,20",
            ],
        ),
        (
            "phong",
            &["--iso", "500", "--shading", "phong", "--zoom", "1"],
        ),
    ];
    for (name, args) in cases {
        let shot = dir.path().join(format!("{name}-view.png"));
        let args: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
        let out = under_x(&format!(
            "\"$BIN\" view --light '{}' {} --screenshot '{}'",
            light.display(),
            args.join(" "),
            shot.display()
        ));
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        let command = stdout.lines().last().expect("the printed command");
        let rect = image_rect(&stderr);
        let frame = crop(&rgb(&shot), rect);
        for backend in ["gpu", "cpu"] {
            let png = dir.path().join(format!("{name}-render-{backend}.png"));
            render_printed(command, &png, &["--backend", backend]);
            let rendered = rgb(&png);
            let (max, mean) = difference(&frame, &rendered);
            eprintln!("{name} against render --backend {backend}: max {max}/255, mean {mean:.2e}");
            assert!(
                max <= MAX_STEP,
                "{name}, {backend}: a channel {max}/255 off"
            );
            assert!(mean < MEAN_STEPS, "{name}, {backend}: mean {mean} steps");
            let lit = rendered.pixels().filter(|p| p.0 != [0, 0, 0]).count();
            assert!(lit > 1000, "{name}: only {lit} pixels are not background");
        }
    }
}

#[test]
fn a_real_drag_turns_the_view() {
    let _alone = alone();
    if !have("xvfb-run") || !have("xdotool") {
        return;
    }
    let dir = temp();
    let light = light(dir.path());
    // The window: the panel's 260 pixels, then the 300×300 image. A drag of (+60, +10) pixels
    // in the image turns the azimuth by −0.4° and the elevation by +0.4° per pixel.
    let view = |shot: &Path, input: &str| {
        format!(
            "\"$BIN\" view --light '{}' --iso 1150 --size 300x300 --screenshot '{}' --on-key &
             pid=$!
             w=$(xdotool search --sync --onlyvisible --name '^vicinity$' | head -1)
             sleep 0.5
             xdotool windowfocus --sync $w || true
             {input}
             sleep 0.3
             xdotool key F12
             wait $pid",
            light.display(),
            shot.display()
        )
    };
    let run = |name: &str, input: &str| {
        let shot = dir.path().join(format!("{name}.png"));
        let out = under_x(&view(&shot, input));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("isovalue slider at "), "{stderr}");
        let command = String::from_utf8_lossy(&out.stdout)
            .lines()
            .last()
            .expect("the printed command")
            .to_string();
        let rect = image_rect(&stderr);
        let png = dir.path().join(format!("{name}-render.png"));
        render_printed(&command, &png, &["--backend", "gpu"]);
        let frame = crop(&rgb(&shot), rect);
        let (max, _) = difference(&frame, &rgb(&png));
        assert!(
            max <= MAX_STEP,
            "{name}: a channel {max}/255 off render's PNG"
        );
        (command, frame, stderr.to_string())
    };
    let (still, still_frame, still_stderr) = run("still", "true");
    assert_eq!(flag(&still, "view"), "-90,10", "{still}");

    // Pauses between the steps, so that each reaches the window as its own event.
    let drag = "xdotool mousemove --window $w 410 150; sleep 0.2; xdotool mousedown 1; \
                sleep 0.1; xdotool mousemove --window $w 440 150; sleep 0.1; \
                xdotool mousemove --window $w 470 160; sleep 0.1; xdotool mouseup 1";
    let (turned, turned_frame, _) = run("drag", drag);
    // −90 − 0.4·60 = −114, i.e. 246; 10 + 0.4·10 = 14.
    assert_eq!(flag(&turned, "view"), "246,14", "{turned}");
    assert!(turned.contains("--iso 1150 "), "{turned}");
    assert!(difference(&still_frame, &turned_frame).1 > 1.0);

    // The panel's slider is not clicked here: with two CPU hogs beside the test, a scripted click
    // on it was lost in 2 of 4 runs (its press and release reached egui in one frame), so it is
    // left until the click can be made to land for sure. The viewer notes where it is.
    assert!(
        still_stderr.contains("isovalue slider at "),
        "{still_stderr}"
    );
}

/// The `(frame, directions)` of each "frame K shows the light volume of D directions" note.
fn light_frames(stderr: &str) -> Vec<(u32, usize)> {
    stderr
        .lines()
        .filter_map(|l| l.strip_prefix("vicinity: view: frame "))
        .filter_map(|l| {
            let (frame, rest) = l.split_once(" shows the light volume of ")?;
            let directions = rest.strip_suffix(" directions")?;
            Some((frame.parse().ok()?, directions.parse().ok()?))
        })
        .collect()
}

#[test]
fn without_light_the_viewer_shows_coarse_light_first_and_ends_on_computes() {
    let _alone = alone();
    if !have("xvfb-run") {
        return;
    }
    let dir = temp();
    let compute = |directions: &str| {
        let path = dir.path().join(format!("light-{directions}.nrrd"));
        let out = Command::new(bin())
            .args(["compute", "--directions", directions, "-o"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(out.status.success());
        path
    };
    let (coarse, fine) = (compute("42"), compute("642"));
    let shot = dir.path().join("progressive.png");
    let out = under_x(&format!(
        "\"$BIN\" view --iso 1150 --size 240x200 --screenshot '{}'",
        shot.display()
    ));
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Each direction set in turn, each in a frame of its own, the one asked for (642) last.
    let shown = light_frames(&stderr);
    let directions: Vec<usize> = shown.iter().map(|s| s.1).collect();
    assert_eq!(directions, [42, 162, 642], "{stderr}");
    assert!(shown.windows(2).all(|w| w[0].0 < w[1].0), "{stderr}");
    assert!(stderr.contains("light of 642 directions) ->"), "{stderr}");

    let command = String::from_utf8_lossy(&out.stdout);
    let command = command.lines().last().expect("the printed command");
    assert!(!command.contains("--light "), "{command}");
    let frame = crop(&rgb(&shot), image_rect(&stderr));
    let with = |light: &Path, name: &str| {
        let png = dir.path().join(name);
        let light = light.to_str().unwrap();
        render_printed(command, &png, &["--light", light, "--backend", "gpu"]);
        rgb(&png)
    };
    // The last frame is shaded with what `compute` writes, not with the coarse set.
    let (max, mean) = difference(&frame, &with(&fine, "fine.png"));
    assert!(
        max <= MAX_STEP && mean < MEAN_STEPS,
        "against compute's: {max}, {mean}"
    );
    let (_, coarse_mean) = difference(&frame, &with(&coarse, "coarse.png"));
    assert!(
        coarse_mean > 0.1,
        "the 42-direction image is the same: {coarse_mean}"
    );
}

#[test]
fn closing_the_window_stops_the_light_computation() {
    let _alone = alone();
    if !have("xvfb-run") || !have("xdotool") {
        return;
    }
    // 10242 directions of the head take many seconds; Ctrl+Q a second after the window opens.
    let out = under_x(
        "\"$BIN\" view --iso 1150 --size 200x200 --directions 10242 &
         pid=$!
         w=$(xdotool search --sync --onlyvisible --name '^vicinity$' | head -1)
         sleep 1
         xdotool windowfocus --sync $w || true
         xdotool key ctrl+q
         wait $pid",
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("closed while the light volume was computed; the computation stopped"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("light volume of 10242 directions in"),
        "{stderr}"
    );
}

#[test]
fn without_a_display_the_viewer_fails_in_one_line() {
    let dir = temp();
    let shot = dir.path().join("shot.png");
    let out = Command::new(bin())
        .args(["view", "--screenshot"])
        .arg(&shot)
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("WAYLAND_SOCKET")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("view needs a display"), "{stderr}");
    assert!(!shot.exists());
}
