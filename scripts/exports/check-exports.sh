#!/usr/bin/env bash
# Exports the committed tabletop scene (true geometry, true maps) with `geoid export nerfstudio`
# and `geoid export matspray`, and reads them back with nerfstudio's own code: its dataparser
# (scripts/exports/check_nerfstudio.py) and its copy of COLMAP's model reader, both formats
# (scripts/exports/check_colmap.py).
#
# nerfstudio is installed without its dependencies (`pip install --no-deps nerfstudio viser`,
# plus what its dataparser's imports need: viser.transforms, and tensorboard through its
# writer utilities) into the CPU torch environment of scripts/torch-env.sh: its full
# dependency set (gsplat, nerfacc, open3d, ...) wants CUDA builds and the dataparser needs none
# of it. About a minute with the environment and the build cached (the first install adds
# about 2 minutes).
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/selections.sh
eval "$(bash scripts/torch-env.sh)"
python -c 'import nerfstudio.data.dataparsers.nerfstudio_dataparser' 2>/dev/null || {
  pip install -q --disable-pip-version-check --no-deps nerfstudio==1.1.5 viser==0.2.7
  pip install -q --disable-pip-version-check jaxtyping rich tyro imageio opencv-python-headless \
    pillow msgspec websockets tensorboard
}
# The engine-free build of scripts/test.sh's step 1 (its profile and package selection), which
# cargo reuses rather than compiling again.
env -u LIBTORCH_USE_PYTORCH cargo build -q --profile test "${ENGINE_FREE[@]}"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
scene=data/scenes/tabletop
target/debug/geoid export nerfstudio --geometry "$scene" --predictions "$scene/gt" \
  --images "$scene/images" --out "$out/ns"
python scripts/exports/check_nerfstudio.py "$out/ns" "$scene"
target/debug/geoid export matspray --geometry "$scene" --predictions "$scene/gt" \
  --images "$scene/images" --out "$out/ms"
python scripts/exports/check_colmap.py "$out/ms" "$scene"
