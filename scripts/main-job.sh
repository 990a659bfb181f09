#!/usr/bin/env bash
# The main job of the README.
#
#   bash scripts/main-job.sh IMAGES      # the whole method on a folder of photos: VGGT-1B geometry,
#                                        # Marigold IID predictions, consensus, guided predictions,
#                                        # held-out consistency (weights from the Hugging Face Hub or
#                                        # its cache; pass more `geoid run` options after the folder)
#   bash scripts/main-job.sh SCENE       # a folder with geometry.safetensors (or predictions.npz)
#                                        # and predictions.safetensors (or a predictions folder):
#                                        # phase 2 and the evaluation on those
#   bash scripts/main-job.sh             # offline: `geoid demo` - the whole method on the committed
#                                        # tabletop scene (perturbed true geometry) with geoid's
#                                        # embedded pixel model trained on procedural renders:
#                                        # held-out MAD and quality against the truth, unguided vs
#                                        # guided, for 4, 8 and 16 views (about a minute on 2 cores)
#
# Installs libtorch (PyPI torch==2.11.0) into a venv outside the repo when missing. Outputs go
# to OUT (default out/main-job).
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(bash scripts/torch-env.sh)"
cargo build --release -q -p geoid-cli
geoid=target/release/geoid
out=${OUT:-out/main-job}
mkdir -p "$out"
arg=${1:-}
[ $# -gt 0 ] && shift

scene_job() {
  local scene=$1
  local geometry=$scene/geometry.safetensors
  [ -e "$geometry" ] || geometry=$scene/predictions.npz
  local predictions=$scene/predictions.safetensors
  [ -e "$predictions" ] || predictions=$scene/predictions
  "$geoid" consensus --geometry "$geometry" --predictions "$predictions" --out "$out/consensus.safetensors"
  local gt=()
  [ -e "$scene/truth.safetensors" ] && gt=(--gt "$scene/truth.safetensors")
  "$geoid" eval --consensus "$out/consensus.safetensors" --predictions "$predictions" "${gt[@]}" --json "$out/eval.json"
}

if [ -z "$arg" ]; then
  "$geoid" demo --out "$out/demo"
elif [ -e "$arg/geometry.safetensors" ] || [ -e "$arg/predictions.npz" ]; then
  scene_job "$arg"
  echo "outputs in $out: consensus.safetensors, consensus.json (summary), eval.json"
else
  "$geoid" run "$arg" --out "$out/run" "$@"
  echo "outputs in $out/run: guided/ (per-view EXR + PNG), unguided/, consensus.safetensors, summary.json"
fi
