#!/usr/bin/env bash
# Fails if a binary calls a SIMD intrinsic as a function instead of inlining it. An intrinsic
# (core::arch's `_mm256_cmpgt_epi32`, say) inlines only into code compiled with its target
# feature; a closure does not inherit its caller's `#[target_feature]`, so an intrinsic inside
# `fold(|..| ..)` or `array::from_fn` in an AVX2 walk is left as a call of a few instructions,
# each a stack round trip of its registers. That happened twice in the lockstep walk (issue 33;
# the last cost 6 % of the AVX2 walk's instructions) and shows in no test, since the result is
# exact either way. The CPU detection's own calls (`__cpuid`, `__xgetbv`, in std_detect and
# compiler_builtins) are allowed.
#
#   scripts/check-inlined.sh [BINARY]    (default target/release/vicinity)
#
# Needs objdump (binutils, which Debian's gcc brings).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/vicinity}
[ -f "$bin" ] || { echo "check-inlined: $bin: no such binary (build it first)" >&2; exit 2; }
calls=$(objdump -d --no-show-raw-insn "$bin" | awk '
  /^[0-9a-f]+ <.*>:$/ { fn = $2 }
  /\tcall .*core_arch/ && $NF !~ /__cpuid|__xgetbv/ { print fn " calls " $NF }' | sort | uniq -c)
if [ -n "$calls" ]; then
  echo "check-inlined: $bin calls SIMD intrinsics out of line (count, caller, intrinsic):" >&2
  echo "$calls" >&2
  exit 1
fi
echo "check-inlined: $bin inlines every SIMD intrinsic"
