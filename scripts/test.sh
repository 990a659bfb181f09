#!/usr/bin/env bash
# The test command of the README: builds and runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --no-fail-fast
