#!/usr/bin/env bash
# Builds vicinity and times the GPU backend on a machine with a real GPU: a 256³ CT phantom at
# 642 and 2562 directions, r = 100 voxel widths, against a device-to-device copy measured in the
# same run. Prints one Markdown table. Extra arguments go to `vicinity gpu-bench`
# (e.g. --with-cpu, --size 128, --any-adapter to accept a software rasteriser).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --bin vicinity
exec ./target/release/vicinity gpu-bench --size 256 --directions 642,2562 "$@"
