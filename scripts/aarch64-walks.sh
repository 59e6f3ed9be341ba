#!/usr/bin/env bash
# The walk exactness tests (tests/walks.rs: every CPU walk bit-identical to the line walk) built
# for aarch64 and run under qemu-user: what an aarch64 machine (Graviton, Ampere, Apple silicon
# under Linux) runs today, the portable lockstep walk. Issue 33 wants a NEON walk proven the same
# way; this is the harness it will run under. Needs (Debian): gcc-aarch64-linux-gnu and
# qemu-user-static; and `rustup target add aarch64-unknown-linux-gnu`.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64-static -L /usr/aarch64-linux-gnu"
cargo test --release --locked --target aarch64-unknown-linux-gnu --no-default-features \
  --test walks "$@"
