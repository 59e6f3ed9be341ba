//! What we write, read by the libraries our users open it with: `tests/crosscheck/crosscheck.py`
//! converts every bundled volume and each header edge case to every output format and compares
//! size, spacing, origin, direction and values as SimpleITK, nibabel and pynrrd read them with
//! the input as they read it; and reads the DICOM test files pydicom, pydicom-data and nibabel
//! ship (with a highdicom-made Legacy Converted Enhanced CT and folders of stray files) as
//! SimpleITK, dcm2niix and pydicom read them (`tests/crosscheck/dicom_files.py`).
//!
//! It needs a Python with `tests/crosscheck/requirements.txt` (`VICINITY_PYTHON`, else
//! `python3`). CI installs one; elsewhere the test says it was skipped.

use std::path::Path;
use std::process::Command;

#[test]
fn outputs_line_up_in_simpleitk_nibabel_and_pynrrd() {
    let python = std::env::var("VICINITY_PYTHON").unwrap_or_else(|_| "python3".into());
    let ready = Command::new(&python)
        .args([
            "-c",
            "import SimpleITK, nibabel, nrrd, numpy, pydicom, highdicom, data_store",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the third-party cross-check: {python} lacks SimpleITK, nibabel, pynrrd, pydicom-data or \
             highdicom (set VICINITY_PYTHON to a Python with tests/crosscheck/requirements.txt)"
        );
        eprintln!("skipped: {python} lacks the cross-check's readers (see tests/crosscheck)");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let work = tempfile::tempdir().unwrap();
    let mut command = Command::new(&python);
    command
        .arg(root.join("tests/crosscheck/crosscheck.py"))
        .arg(env!("CARGO_BIN_EXE_vicinity"))
        .arg(work.path())
        .arg(root.join("data"));
    let shared = root.join("../shared/data");
    if shared.is_dir() {
        command.arg(shared);
    }
    let out = command.output().unwrap();
    let table = String::from_utf8_lossy(&out.stdout);
    // The table goes to the test's output (`--nocapture`) for the closing note.
    println!("{table}");
    assert!(
        out.status.success(),
        "{table}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
