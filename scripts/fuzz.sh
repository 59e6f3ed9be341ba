#!/usr/bin/env bash
# Fuzzes every reader with cargo-fuzz (libFuzzer + AddressSanitizer) for SECONDS each (default 20:
# the CI smoke; give 600 or more for a campaign). Corpora grow in fuzz/corpus/ (not committed),
# seeded from the committed fuzz/seeds/. Findings land in fuzz/artifacts/ and fail the script.
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]
#
# cargo-fuzz needs nightly compiler flags; RUSTC_BOOTSTRAP=1 lets the stable toolchain take them.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds="${1:-20}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(nrrd nifti metaimage dicom sums)
export RUSTC_BOOTSTRAP=1
command -v cargo-fuzz >/dev/null || cargo install --locked cargo-fuzz@0.13.2
cargo fuzz build -O
# The DICOM target writes each input to a file: keep that in memory where possible.
export FUZZ_TMP="${FUZZ_TMP:-$( [ -d /dev/shm ] && echo /dev/shm || echo "${TMPDIR:-/tmp}" )}"
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  cp -n seeds/"$t"/* "corpus/$t/" 2>/dev/null || true
  echo "== $t: ${seconds} s"
  # -rss_limit_mb: a reader may allocate what the header declares once it has checked the file
  # holds it; 2 GiB is far above anything these small inputs justify.
  cargo fuzz run -O "$t" "corpus/$t" -- -max_total_time="$seconds" -rss_limit_mb=2048 \
    -max_len=65536 -print_final_stats=1 2>&1 | grep -E "^(stat::number_of_executed_units|stat::peak_rss_mb|#[0-9]+ +DONE)|ERROR|panicked|SUMMARY" || true
  if ls artifacts/"$t"/* >/dev/null 2>&1; then
    echo "fuzz: $t left findings in fuzz/artifacts/$t" >&2
    exit 1
  fi
done
