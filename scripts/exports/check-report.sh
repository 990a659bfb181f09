#!/usr/bin/env bash
# The report page in headless Chromium: the report test writes a page with a hostile view name
# (quotes, markup, ampersand), truth rows and error maps into a folder, and
# scripts/exports/check_report.py loads it (every image loads, lies in the grid, the screenshot
# is the window's size and not blank). Skipped, successfully, where no Chromium is installed
# (Debian: apt-get install -y chromium), so CI machines without it pass. About 20 s with the
# build of scripts/test.sh cached (it runs in that build, with the torch environment).
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/selections.sh
browser=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}
if [ -z "$browser" ]; then
  echo "check-report: no chromium on PATH; skipped" >&2
  exit 0
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# The package selection of scripts/test.sh's step 2, whose build cargo reuses (the filter leaves
# one test of geoid-method's and none of the other crates').
eval "$(bash scripts/torch-env.sh)"
GEOID_REPORT_OUT="$out" cargo test -q "${WITH_LIBTORCH[@]}" \
  --lib report::tests::truth_rows_error_maps_and_escaped_names
python3 scripts/exports/check_report.py "$out" "$browser"
