#!/usr/bin/env bash
# The test command of the README:
#   1. the engine-free build (geoid-core and the `geoid` binary without the `models` feature),
#      with no libtorch anywhere: it must build and pass on a machine with nothing but Rust;
#   2. libtorch 2.11.0 installed (PyPI torch==2.11.0, in a virtual environment outside the
#      repo, reused when present), then every other test of the workspace (geoid-core's
#      were run in step 1, with the same features);
#   3. the model tests again under each other kernel set libtorch has for this CPU
#      (ATEN_CPU_CAPABILITY=default / avx2 / avx512), since float results differ in the last
#      bits between them and the tests must hold on any machine.
set -euo pipefail
cd "$(dirname "$0")/.."
env -u LIBTORCH -u LIBTORCH_USE_PYTORCH -u LIBTORCH_INCLUDE -u LIBTORCH_LIB \
  cargo test -p geoid-core -p geoid-cli --no-default-features --no-fail-fast
eval "$(bash scripts/torch-env.sh)"
cargo test --workspace --exclude geoid-core --no-fail-fast
for cap in $(bash scripts/cpu-capabilities.sh); do
  echo "== model tests under ATEN_CPU_CAPABILITY=$cap"
  ATEN_CPU_CAPABILITY=$cap cargo test -p geoid-models --no-fail-fast
done
