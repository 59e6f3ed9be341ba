//! Sums files (a shard's or a brick part's partial sums) and the merge's plan check: whatever a
//! header claims (2⁴⁰ bricks, a billion shards), parsing and checking allocate nothing it does
//! not hold and never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;

fuzz_target!(|data: &[u8]| {
    let path = PathBuf::from("/nonexistent/fuzz.sums");
    let Ok(sums) = vicinity::io::sums::read_bytes(&path, data) else {
        return;
    };
    let other = PathBuf::from("/nonexistent/other.sums");
    let _ = vicinity::io::sums::check_shards(vec![(path.clone(), sums.clone())]);
    let _ = vicinity::io::sums::check_shards(vec![(path, sums.clone()), (other, sums)]);
});
