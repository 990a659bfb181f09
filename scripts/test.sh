#!/usr/bin/env bash
# The test command of the README:
#   1. the engine-free build (geoid-core and the `geoid` binary without the `models` feature),
#      with no libtorch anywhere: it must build and pass on a machine with nothing but Rust;
#   2. libtorch 2.11.0 installed (PyPI torch==2.11.0, in a virtual environment outside the
#      repo, reused when present), then every other test of the workspace (geoid-core's
#      were run in step 1, with the same features);
#   3. the model tests again under each other kernel set libtorch has for this CPU
#      (ATEN_CPU_CAPABILITY=default / avx2 / avx512), since float results differ in the last
#      bits between them and the tests must hold on any machine;
#   4. the Python package (crates/geoid-py), built as a wheel and tested with pytest in a fresh
#      virtual environment.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/selections.sh
if cargo tree "${ENGINE_FREE[@]}" -e normal | grep -i torch; then
  echo "the engine-free build depends on a torch crate (above)" >&2
  exit 1
fi
env -u LIBTORCH -u LIBTORCH_USE_PYTORCH -u LIBTORCH_INCLUDE -u LIBTORCH_LIB \
  cargo test "${ENGINE_FREE[@]}" --no-fail-fast
eval "$(bash scripts/torch-env.sh)"
cargo test "${WITH_LIBTORCH[@]}" --no-fail-fast
# The same package selection as step 2, so no dependency is rebuilt with other features: the
# model tests and the model commands' tests, under each other kernel set.
for cap in $(bash scripts/cpu-capabilities.sh); do
  echo "== model tests under ATEN_CPU_CAPABILITY=$cap"
  ATEN_CPU_CAPABILITY=$cap cargo test "${WITH_LIBTORCH[@]}" --no-fail-fast
done

# 4. The Python package: the wheel built with maturin (in a build environment of its own),
#    installed into a fresh virtual environment with nothing but its own dependencies and
#    pytest, and its tests run there against the installed wheel and its `geoid` command.
py=${PYTHON:-python3}
build_venv=${GEOID_PY_BUILD_VENV:-$HOME/.cache/geoid/py-build}
[ -x "$build_venv/bin/maturin" ] || { "$py" -m venv "$build_venv" && "$build_venv/bin/pip" install -q --disable-pip-version-check "maturin>=1.9,<2"; }
rm -rf target/wheels
"$build_venv/bin/maturin" build --release -m crates/geoid-py/Cargo.toml -o target/wheels -i "$py"
test_venv=$(mktemp -d)/venv
"$py" -m venv "$test_venv"
"$test_venv/bin/pip" install -q --disable-pip-version-check target/wheels/geoid-*.whl pytest mypy
(cd crates/geoid-py/tests && "$test_venv/bin/python" -m pytest -p no:cacheprovider -q .)
rm -rf "$(dirname "$test_venv")"
