#!/usr/bin/env bash
# The Ray tests (crates/geoid-py/tests/test_distributed.py): geoid.distributed on a local Ray
# cluster of 2 CPUs started by the test, driving this checkout's `geoid` (the test profile's build) with the
# embedded pixel model. About a minute on the 2-core machine once built.
#
#   bash scripts/test-ray.sh
#
# Ray 2.61.0 lives in a virtual environment outside the repository (GEOID_RAY_VENV, default
# ~/.cache/geoid/ray-venv), reused when present. The Python package is the wheel in
# target/wheels when scripts/test.sh has just built it (GEOID_WHEEL names another), else one
# built here with maturin, as scripts/test.sh builds it.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/selections.sh
py=${PYTHON:-python3}
venv=${GEOID_RAY_VENV:-$HOME/.cache/geoid/ray-venv}
[ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
"$venv/bin/python" -c 'import ray, numpy, pytest' 2>/dev/null ||
  "$venv/bin/pip" install -q --disable-pip-version-check "ray==2.61.0" numpy pytest
eval "$(bash scripts/torch-env.sh)"
# The test profile's build (opt-level 2, in target/debug/), which scripts/test.sh has just made
# for the command tests, so that nothing is compiled again here: the same package selection as
# its step 2 (another one unifies the dependencies' features differently and rebuilds them).
cargo build -q --profile test "${WITH_LIBTORCH[@]}" --bins
wheel=${GEOID_WHEEL:-$(ls target/wheels/geoid-*.whl 2>/dev/null | head -1 || true)}
if [ -z "$wheel" ]; then
  build_venv=${GEOID_PY_BUILD_VENV:-$HOME/.cache/geoid/py-build}
  [ -x "$build_venv/bin/maturin" ] || { "$py" -m venv "$build_venv" && "$build_venv/bin/pip" install -q --disable-pip-version-check "maturin>=1.9,<2"; }
  "$build_venv/bin/maturin" build --release -m crates/geoid-py/Cargo.toml -o target/wheels -i "$py"
  wheel=$(ls target/wheels/geoid-*.whl | head -1)
fi
"$venv/bin/pip" install -q --disable-pip-version-check --force-reinstall --no-deps "$wheel"
# The venv's own console script `geoid` is the engine-free one; the tests run this build's.
(cd crates/geoid-py/tests && GEOID="$PWD/../../../target/debug/geoid" \
  "$venv/bin/python" -m pytest -p no:cacheprovider -q test_distributed.py)
