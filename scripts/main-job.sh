#!/usr/bin/env bash
# The main job of the README until the models land: phase 2 (voxel consensus) and the held-out
# consistency evaluation on a scene. With no argument it makes a synthetic 16-view scene first;
# with a folder holding geometry.safetensors (or predictions.npz) and predictions.safetensors
# (or a predictions folder) it runs on that.
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(bash scripts/torch-env.sh)"
cargo build --release -q -p geoid-cli
geoid=target/release/geoid
scene=${1:-}
out=${OUT:-out/main-job}
mkdir -p "$out"
if [ -z "$scene" ]; then
  scene="$out/scene"
  "$geoid" synth --out "$scene" --views 16
fi
geometry=$scene/geometry.safetensors
[ -e "$geometry" ] || geometry=$scene/predictions.npz
predictions=$scene/predictions.safetensors
[ -e "$predictions" ] || predictions=$scene/predictions
"$geoid" consensus --geometry "$geometry" --predictions "$predictions" --out "$out/consensus.safetensors"
gt=()
[ -e "$scene/truth.safetensors" ] && gt=(--gt "$scene/truth.safetensors")
"$geoid" eval --consensus "$out/consensus.safetensors" --predictions "$predictions" "${gt[@]}" --json "$out/eval.json"
echo "outputs in $out: consensus.safetensors, consensus.json (summary), eval.json"
