#!/usr/bin/env bash
# The walk exactness tests (tests/walks.rs: every CPU walk bit-identical to the line walk) built
# for aarch64 and run under qemu-user: what an aarch64 machine (Graviton, Ampere, Apple silicon
# under Linux) runs, the portable lockstep walk, which NEON (aarch64's baseline) vectorises. CI
# runs it (.ci/run). Needs (Debian): gcc-aarch64-linux-gnu and
# qemu-user-static; and `rustup target add aarch64-unknown-linux-gnu`.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64-static -L /usr/aarch64-linux-gnu"
# No debug info: CI builds this cold, and it is only run (CARGO_PROFILE_RELEASE_DEBUG).
CARGO_PROFILE_RELEASE_DEBUG=false cargo test --release --locked --target aarch64-unknown-linux-gnu --no-default-features \
  --test walks "$@"
