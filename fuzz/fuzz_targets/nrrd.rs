//! NRRD headers and payloads (attached; detached `data file:` names resolve beside a path that
//! does not exist, so they fail cleanly).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = vicinity::io::nrrd::read_bytes(Path::new("/nonexistent/fuzz.nrrd"), data);
});
