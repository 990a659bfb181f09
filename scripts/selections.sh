# The two package selections of the test builds, sourced by every script that runs cargo on
# them (scripts/test.sh steps 1 and 2, the published-layout, Ray, exports and report checks)
# and read by scripts/check-features.py. Cargo unifies features per build, so a command with
# another selection compiles the shared dependencies (and torch-sys) again: keep to these two.
#
#   source scripts/selections.sh; cargo test "${ENGINE_FREE[@]}"
#
# ENGINE_FREE: geoid-core and the `geoid` binary without libtorch (step 1 of scripts/test.sh).
# WITH_LIBTORCH: everything else, with libtorch (step 2; geoid-core's tests ran in step 1).
# shellcheck disable=SC2034
ENGINE_FREE=(-p geoid-core -p geoid-cli --no-default-features)
# shellcheck disable=SC2034
WITH_LIBTORCH=(--workspace --exclude geoid-core)
