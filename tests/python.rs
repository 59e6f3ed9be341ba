//! The Python package (`python/`): runs its pytest suite (`python/tests`), which checks
//! `vicinity.compute` against this build's command line on headsq, every dtype and memory order,
//! errors as exceptions, and Dask bricks and shards on a `distributed.LocalCluster` of two
//! worker processes against the in-memory run; and the napari plugin (`test_napari.py`, under
//! `xvfb-run` when there is no display).
//!
//! It needs a Python (`VICINITY_PACKAGE_PYTHON`, else `VICINITY_PYTHON`, else `python3`) with
//! the package installed (`pip install ./python`, again after changing the Rust code, or the
//! wheel) and `python/tests/requirements.txt`. CI installs the abi3 wheel maturin builds into a
//! fresh environment without a Rust toolchain on its PATH, as a user installs it, and points
//! `VICINITY_PACKAGE_PYTHON` there; elsewhere the test says it was skipped.

use std::path::Path;
use std::process::Command;

#[test]
fn the_python_package_passes_its_tests() {
    let python = std::env::var("VICINITY_PACKAGE_PYTHON")
        .or_else(|_| std::env::var("VICINITY_PYTHON"))
        .unwrap_or_else(|_| "python3".into());
    let ready = Command::new(&python)
        .args([
            "-c",
            "import vicinity._native, pytest, dask.array, distributed",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the Python package's tests: {python} lacks the package or pytest, dask \
             and distributed (pip install ./python -r python/tests/requirements.txt)"
        );
        eprintln!("skipped: {python} lacks the vicinity package or its test requirements");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The napari plugin's tests need napari and a display: a real one, else Xvfb.
    let napari = Command::new(&python)
        .args(["-c", "import napari, pytestqt"])
        .output()
        .is_ok_and(|o| o.status.success());
    let display = std::env::var_os("DISPLAY").is_some();
    let xvfb = Command::new("xvfb-run").arg("--help").output().is_ok();
    if std::env::var_os("CI").is_some() {
        assert!(
            napari && (display || xvfb),
            "CI must run the napari plugin's tests: {python} needs \
             python/tests/napari-requirements.txt (napari {napari}), and xvfb-run or a DISPLAY"
        );
    }
    let mut command = match (napari, display, xvfb) {
        (true, false, true) => {
            let mut c = Command::new("xvfb-run");
            c.args(["-a", "-s", "-screen 0 1280x1024x24"]).arg(&python);
            c
        }
        _ => Command::new(&python),
    };
    command.args([
        "-m",
        "pytest",
        "-q",
        "-p",
        "no:cacheprovider",
        "-W",
        "ignore::UserWarning",
    ]);
    if napari && !display && !xvfb {
        eprintln!("the napari plugin's tests skipped: no DISPLAY and no xvfb-run");
        command
            .arg("--ignore")
            .arg(root.join("python/tests/test_napari.py"));
    }
    let out = command
        .arg(root.join("python/tests"))
        // Not from python/: there `import vicinity` would find the sources, not the package.
        .current_dir(root)
        .env("VICINITY_BIN", env!("CARGO_BIN_EXE_vicinity"))
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    println!("{report}");
    assert!(
        out.status.success(),
        "{report}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
