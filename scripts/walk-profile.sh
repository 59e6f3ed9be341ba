#!/usr/bin/env bash
# Instructions each CPU walk executes per voxel-direction on this machine's own instruction set,
# counted exactly by valgrind's callgrind (seconds, where scripts/walk-instructions.sh's qemu-user
# count takes minutes), with the source lines of src/cpu that execute the most of them. A count
# is deterministic, so a change that moves it by 1 % is seen on a host whose load moves timings by
# 20 % (issue 33); it is not a time: a spill or a cache miss costs more than an add.
#
# The example `sweep_count` runs two sweeps, then four, and the difference of the two counts is
# two sweeps' worth, everything else (the phantom, the field, start-up) cancelling out. One
# thread, a CT phantom of EDGE³ (default 48), r = 100, one direction off the axes and diagonals.
# LINES (default 0) source lines of src/cpu are listed per walk, the most executed first, from
# the four-sweep run (the set-up's lines lie outside src/cpu and are not listed).
#
#   scripts/walk-profile.sh [walk…]
#   BIN=/tmp/sweep_count-old scripts/walk-profile.sh [walk…]
#
# Needs valgrind (Debian: apt-get install valgrind). Valgrind runs AVX2 code, not AVX-512.
set -euo pipefail
cd "$(dirname "$0")/.."
walks=("$@")
[ ${#walks[@]} -gt 0 ] || walks=(scalar lockstep-portable)
edge=${EDGE:-48}
lines=${LINES:-0}
# BIN counts a build kept from another commit instead (for an A/B of two commits).
bin=${BIN:-target/release/examples/sweep_count}
[ -n "${BIN:-}" ] || cargo build -q --release --locked --example sweep_count
logs=$(mktemp -d)
trap 'rm -rf "$logs"' EXIT

echo "instructions per voxel-direction under callgrind (one thread, CT phantom ${edge}³, r = 100, one direction off the axes and diagonals):"
for walk in "${walks[@]}"; do
  declare -A total=()
  for n in 2 4; do
    RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file="$logs/$n.out" \
      "$bin" "$walk" "$edge" "$n" > /dev/null 2> "$logs/$n.err"
    total[$n]=$(sed -n 's/^==[0-9]*== Collected : \([0-9]*\)$/\1/p' "$logs/$n.err")
  done
  voxels=$((edge * edge * edge))
  python3 -c "d = ${total[4]} - ${total[2]}; print(f'  $walk: {d / (2 * 2 * $voxels):.1f} ({d} instructions over 2 sweeps of 2 senses, $voxels voxels)')"
  if [ "$lines" -gt 0 ]; then
    callgrind_annotate --inclusive=no --auto=yes --context=1000000 --show-percs=no \
      "$logs/4.out" > "$logs/annotated"
    python3 - "$lines" "$logs/annotated" <<'EOF'
import re, sys
# Per-line counts from callgrind_annotate's annotated sources: "N code" or ". code" lines, the
# file from each "-- Auto-annotated source:" header and the line number from "-- line N" marks.
rows, path, line = [], None, 0
for text in open(sys.argv[2]):
    m = re.match(r"-- Auto-annotated source: (\S+)", text)
    if m:
        path, line = m.group(1), 0
        continue
    if path is None:
        continue
    m = re.match(r"-- line (\d+)", text)
    if m:
        line = int(m.group(1)) - 1
        continue
    m = re.match(r"^\s*([0-9,]+|\.) (.*)$", text)
    if not m:
        continue
    line += 1
    # (Paths are relative to the repository root, or absolute.)
    source = path.split("/src/")[-1].removeprefix("src/")
    code = m.group(2).strip()
    # (Not the summary's lines, the calls' inclusive counts or the unattributed remainder.)
    if code.startswith("=>") or "events annotated" in code or "unidentified" in code:
        continue
    if m.group(1) != "." and source.startswith("cpu/"):
        rows.append((int(m.group(1).replace(",", "")), source, line, code))
for count, path, line, code in sorted(rows, reverse=True)[: int(sys.argv[1])]:
    print(f"    {count:>11}  src/{path}:{line}  {code[:80]}")
EOF
  fi
done
