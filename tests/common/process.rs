//! Running the command-line binary from a test.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs the binary, killing it after `limit` (a hang is a failure, not a stuck CI).
pub fn vicinity_within(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vicinity"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            panic!("{args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Runs the binary under `prlimit --as=BYTES`: an allocation the fix avoided aborts it.
pub fn vicinity_limited(address_space: u64, args: &[&str]) -> Output {
    Command::new("prlimit")
        .arg(format!("--as={address_space}"))
        .arg(env!("CARGO_BIN_EXE_vicinity"))
        .args(args)
        .output()
        .unwrap()
}
