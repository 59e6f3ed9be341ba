//! NIfTI-1 and NIfTI-2 single files, plain or gzip, every frame choice the header allows.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use vicinity::io::ReadOptions;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("/nonexistent/fuzz.nii");
    let _ = vicinity::io::nifti::read_bytes(path, data.to_vec(), &ReadOptions::default());
    let frame = ReadOptions {
        frame: Some(1),
        ..ReadOptions::default()
    };
    let _ = vicinity::io::nifti::read_bytes(path, data.to_vec(), &frame);
});
