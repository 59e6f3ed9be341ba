//! MetaImage headers with LOCAL data, plain or zlib.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use vicinity::io::ReadOptions;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("/nonexistent/fuzz.mha");
    let _ = vicinity::io::metaimage::read_bytes(path, data, &ReadOptions::default());
});
