#!/usr/bin/env bash
# Runs every cargo-fuzz target of fuzz/ (one per file reader of geoid-core) for N seconds each
# (default 5: the CI smoke run) from its committed seed corpus, on stable Rust without a
# sanitizer (the readers are safe Rust: libFuzzer looks for panics, hangs over 10 s and
# allocations past 2 GB, i.e. sizes taken from a file before they were checked). Installs
# cargo-fuzz when it is missing. A longer run: bash scripts/fuzz-smoke.sh 600
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-5}
command -v cargo-fuzz >/dev/null || cargo install -q cargo-fuzz --locked --version 0.13.2
cargo fuzz build -s none -O
log=$(mktemp)
trap 'rm -f "$log"' EXIT
for t in $(cargo fuzz list); do
  work=$(mktemp -d)
  cp -r "fuzz/corpus/$t/." "$work/"
  echo "== fuzz $t for ${seconds}s"
  if ! cargo fuzz run -s none -O "$t" "$work" -- -max_total_time="$seconds" -rss_limit_mb=2048 \
    -timeout=10 -print_final_stats=1 >"$log" 2>&1; then
    tail -40 "$log"
    echo "fuzz target $t failed: the input is under fuzz/artifacts/$t" >&2
    exit 1
  fi
  grep -E "^(Done|stat::peak_rss_mb)" "$log" || true
  rm -rf "$work"
done
