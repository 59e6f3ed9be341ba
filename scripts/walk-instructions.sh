#!/usr/bin/env bash
# Instructions each CPU walk executes per voxel-direction, counted under qemu-user, for an
# instruction set whose speed cannot be measured here (issue 33: aarch64). qemu logs each
# translated block's instructions once (-d in_asm) and each block as it runs (-d exec, with
# chaining off so that every run is logged); the example `sweep_count` runs one sweep, then
# three, and the difference of the two counts is two sweeps' worth, everything else (reading,
# the field, start-up) cancelling out. One thread, a CT phantom of EDGE³ (default 32), r = 100.
#
#   scripts/walk-instructions.sh [aarch64|x86_64] [walk…]
#
# Needs qemu-user-static; for aarch64 also gcc-aarch64-linux-gnu and
# `rustup target add aarch64-unknown-linux-gnu` (Debian; see scripts/aarch64-walks.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
arch=${1:-aarch64}
shift || true
walks=("$@")
[ ${#walks[@]} -gt 0 ] || walks=(scalar lockstep-portable)
edge=${EDGE:-32}
target=$arch-unknown-linux-gnu
runner=(qemu-"$arch"-static)
if [ "$arch" = aarch64 ]; then
  export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
  runner+=(-L /usr/aarch64-linux-gnu)
fi
cargo build -q --release --locked --target "$target" --no-default-features --example sweep_count
bin=target/$target/release/examples/sweep_count
logs=$(mktemp -d)
trap 'rm -rf "$logs"' EXIT

# Instructions executed, from one qemu log: blocks by start address (in_asm: "IN:" then one
# "0x…:" line per instruction) and each run of a block ("Trace …: … [cs_base/pc/flags/…]");
# prints the total and how many of them are SIMD (aarch64: on v or q registers; x86: on xmm,
# ymm or zmm).
count() {
  python3 - "$1" <<'EOF'
import re, sys
sizes, runs, block = {}, {}, None
trace = re.compile(r"^Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/")
insn = re.compile(r"^0x([0-9a-f]+):")
simd = re.compile(r"\b(v\d+\.|q\d+\b|[xyz]mm\d+)")
with open(sys.argv[1], errors="replace") as log:
    for line in log:
        m = trace.match(line)
        if m:
            pc = int(m.group(1), 16)
            runs[pc] = runs.get(pc, 0) + 1
            continue
        if line.startswith("IN:"):
            block = None
            continue
        m = insn.match(line)
        if m:
            if block is None:
                block = int(m.group(1), 16)
                sizes[block] = [0, 0]
            sizes[block][0] += 1
            sizes[block][1] += bool(simd.search(line))
missing = sum(c for pc, c in runs.items() if pc not in sizes)
assert missing == 0, f"{missing} block runs with no block logged"
print(sum(sizes[pc][0] * c for pc, c in runs.items()), sum(sizes[pc][1] * c for pc, c in runs.items()))
EOF
}

echo "instructions per voxel-direction under qemu-$arch (one thread, CT phantom ${edge}³, r = 100, one direction off the axes and diagonals):"
for walk in "${walks[@]}"; do
  declare -A total=() vector=()
  for n in 1 3; do
    RAYON_NUM_THREADS=1 "${runner[@]}" -d in_asm,exec,nochain -D "$logs/$n.log" \
      "$bin" "$walk" "$edge" "$n" > /dev/null
    read -r "total[$n]" "vector[$n]" < <(count "$logs/$n.log")
    rm -f "$logs/$n.log"
  done
  voxels=$((edge * edge * edge))
  python3 -c "d, v = ${total[3]} - ${total[1]}, ${vector[3]} - ${vector[1]}; print(f'  $walk: {d / (2 * 2 * $voxels):.1f}, {100 * v / d:.0f}% of them SIMD ({d} instructions over 2 sweeps of 2 senses, $voxels voxels)')"
done
