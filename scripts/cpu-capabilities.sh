#!/usr/bin/env bash
# The kernel sets (ATEN_CPU_CAPABILITY) that libtorch can use on this CPU besides the one it
# picks by itself, one per line: the model tests run once more under each, so that a bound that
# holds for one machine's kernels only fails here and not on the next machine.
#
#   bash scripts/cpu-capabilities.sh          # e.g. "default" on an AVX2-only CPU
#   bash scripts/cpu-capabilities.sh --all    # every set this CPU supports, the native one too
#
# Needs the torch environment's python on the PATH (eval "$(bash scripts/torch-env.sh)").
set -euo pipefail
flags=$(grep -m1 '^flags' /proc/cpuinfo || true)
has() { for f in "$@"; do [[ " $flags " == *" $f "* ]] || return 1; done; }
caps=(default)
has avx2 fma && caps+=(avx2)
has avx512f avx512bw avx512vl avx512dq && caps+=(avx512)
native=$(python -c 'import torch; print(torch.backends.cpu.get_cpu_capability().lower())')
for c in "${caps[@]}"; do
  if [ "${1:-}" = --all ] || [ "$c" != "$native" ]; then echo "$c"; fi
done
