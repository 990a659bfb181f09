#!/usr/bin/env bash
# The published checkpoints' layouts at full size (issue 20): builds random-weight copies of
# Marigold IID Appearance v1.1 (fp16 variant files only) and RGB<->X (plain names, fp32) with
# their published configs and tokenizer files, plus the reference outputs of diffusers /
# transformers on them (scripts/fixtures/published_random.py, about 3 minutes and 7.4 GB), then
# runs crates/geoid-models/tests/published.rs on them (about 3 minutes). Out of the default
# test run for its size; CI runs it after scripts/test.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/selections.sh
eval "$(GEOID_DEV_TOOLS=1 bash scripts/torch-env.sh)"
work=$(mktemp -d "${TMPDIR:-/tmp}/geoid-published.XXXXXX")
trap 'rm -rf "$work"' EXIT
free_gb=$(df -Pk "$work" | awk 'NR == 2 { print int($4 / 1048576) }')
if [ "$free_gb" -lt 10 ]; then
  echo "WARNING: only ${free_gb} GB free under $work; the published-layout test needs 10 GB and is SKIPPED" >&2
  exit 0
fi
python scripts/fixtures/published_random.py "$work" 2>&1 | grep -v -e '%|' -e accelerate -e '^```' -e '^\.$' || true
test -f "$work/oracle.safetensors"
# The build of scripts/test.sh's step 2, reused as it is: its package selection and all its test
# targets, the two ignored tests picked by name. (`-p geoid-models` or `--test published` build
# another unit graph - features unified over fewer packages, anyhow built for the host alone -
# and rebuild torch-sys and everything above it: 2-5 minutes.) Each test binary of the workspace
# starts once and runs nothing else; the count below makes sure the filter still finds both.
log="$work/published.log"
GEOID_PUBLISHED="$work" cargo test "${WITH_LIBTORCH[@]}" --tests -- --ignored \
  --nocapture as_published_loads_and_matches 2>&1 | tee "$log"
ran=$(grep -c -E 'test [a-z0-9_]+_as_published_loads_and_matches_[a-z_]+ \.\.\. ok' "$log" || true)
if [ "$ran" != 2 ]; then
  echo "the published-layout tests: $ran of 2 ran and passed (see above)" >&2
  exit 1
fi
