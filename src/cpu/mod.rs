//! The CPU backend: the exact sweep and the brute-force oracle that checks it.

pub mod oracle;
pub mod sweep;
