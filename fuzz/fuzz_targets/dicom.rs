//! One DICOM slice, read as a series through dicom-rs and our checks. The bytes go to a file in
//! a per-process directory because the series reader works on directories.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = std::env::var_os("FUZZ_TMP").map_or_else(std::env::temp_dir, PathBuf::from);
        let d = base.join(format!("vicinity-fuzz-dicom-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

fuzz_target!(|data: &[u8]| {
    // Every input is a DICOM file candidate: the magic is supplied, the fuzzer mutates the rest.
    let mut file = vec![0u8; 128];
    file.extend_from_slice(b"DICM");
    file.extend_from_slice(data);
    std::fs::write(dir().join("slice"), &file).unwrap();
    let _ = vicinity::io::dicom::read_series(dir(), None);
});
