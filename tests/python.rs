//! The Python package (`python/`): runs its pytest suite (`python/tests`), which checks
//! `vicinity.compute` against this build's command line on headsq, every dtype and memory order,
//! errors as exceptions, and Dask bricks and shards on a `distributed.LocalCluster` of two
//! worker processes against the in-memory run.
//!
//! It needs a Python (`VICINITY_PYTHON`, else `python3`) with the package installed
//! (`pip install ./python`, again after changing the Rust code) and
//! `python/tests/requirements.txt`. CI installs both; elsewhere the test says it was skipped.

use std::path::Path;
use std::process::Command;

#[test]
fn the_python_package_passes_its_tests() {
    let python = std::env::var("VICINITY_PYTHON").unwrap_or_else(|_| "python3".into());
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
    let out = Command::new(&python)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "-W",
            "ignore::UserWarning",
        ])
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
