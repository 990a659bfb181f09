#!/usr/bin/env bash
# The test command of the README: installs libtorch 2.11.0 (PyPI torch==2.11.0, in a virtual
# environment outside the repo, reused when present), then builds and runs every test of the
# workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(bash scripts/torch-env.sh)"
cargo test --workspace --no-fail-fast
