#!/usr/bin/env bash
# Full run against --iso runs (skin and bone) on real scans, CPU and GPU side by side in one run:
# seconds, speed-up, fraction of voxels computed and of the volume the sweeps walked.
#
#   scripts/subset-bench.sh [DIRECTIONS] [BACKENDS] [RADIUS]   (defaults: 162, cpu, 30 voxels)
#
# Volumes (skipped when absent): the CTs ../shared/data/cthead.nrrd (skin 600, bone 1500),
# headsq.nrrd (skin 500, bone 1150), lidc2-chest.nrrd (ribs and spine 130), stent.nrrd (bone
# and stent 300), and data/bonsai.nii.gz (foliage 40, trunk and pot 180). The GPU backend uses
# any adapter, so on a machine without one it runs on Mesa lavapipe. VICINITY_BIN runs another
# build of the tool (default: this checkout's release build).
set -euo pipefail
cd "$(dirname "$0")/.."
directions="${1:-162}"
backends="${2:-cpu}"
radius="${3:-30}"
bin="${VICINITY_BIN:-}"
if [ -z "$bin" ]; then
  cargo build --release --quiet
  bin=target/release/vicinity
fi
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
field() { sed -E "s/.*\"$1\":([^,}]*).*/\1/" <<<"$2"; }
echo "| volume | view | backend | seconds | speed-up | voxels computed | box walked |"
echo "|---|---|---|---|---|---|---|"
for spec in ../shared/data/cthead.nrrd:600:1500 ../shared/data/headsq.nrrd:500:1150 \
  ../shared/data/lidc2-chest.nrrd:130 ../shared/data/stent.nrrd:300 data/bonsai.nii.gz:40:180; do
  IFS=: read -r path skin bone <<<"$spec"
  [ -e "$path" ] || { echo "skipping $path (absent)" >&2; continue; }
  for backend in $backends; do
    full=""
    views=(full "iso $skin")
    [ -z "$bone" ] || views+=("iso $bone")
    for view in "${views[@]}"; do
      args=()
      [ "$view" = full ] || args=(--iso "${view#iso }")
      json=$("$bin" compute "$path" -o "$out/l.nrrd" --directions "$directions" \
        --radius "$radius" --backend "$backend" --json --quiet "${args[@]}" 2>/dev/null)
      seconds=$(field seconds "$json")
      voxels=$(field voxels "$json")
      computed=$(field voxels_computed "$json")
      box=$(field crop_box_voxels "$json")
      [ "$box" = null ] && box=$voxels
      [ -n "$full" ] || full=$seconds
      awk -v n="$(basename "$path")" -v v="$view" -v b="$backend" -v s="$seconds" -v f="$full" \
        -v c="$computed" -v t="$voxels" -v x="$box" 'BEGIN {
          printf "| %s | %s | %s | %.2f | %.2f× | %.1f%% | %.1f%% |\n", n, v, b, s, f / s, 100 * c / t, 100 * x / t }'
    done
  done
done
