#!/usr/bin/env bash
# The consistency benchmark of geoid's embedded pixel model (`geoid bench consistency --model
# pixel`) on the three rendered scenes, and the ablations of the paper's table 3 on one of them.
# Results go to docs/bench/pixel/ (Markdown, JSON, PNG + SVG per run; ablations.md sums them up).
#
#   bash scripts/bench-pixel.sh                 # both parts below
#   bash scripts/bench-pixel.sh main [SCENES]   # V = 4, 8, 16, 32, k = 5, true + perturbed geometry
#                                               # (default: tabletop room courtyard)
#   bash scripts/bench-pixel.sh median [SCENES] # the same with the paper's median consensus (the
#                                               # pixel model's default is the mean) into
#                                               # docs/bench/pixel/median/
#   bash scripts/bench-pixel.sh ensemble E [SCENES]  # the main run with --ensemble E (E samples
#                                               # per view, both passes) into
#                                               # docs/bench/pixel/ensemble<E>/
#   bash scripts/bench-pixel.sh ablations       # tabletop, perturbed geometry, V = 8, k = 5,
#                                               # one change each against lr 0.05 from 0.2
#
# Run it on a quiet machine: libtorch's threads and a second heavy process slow each other down
# many times over on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(bash scripts/torch-env.sh)"
cargo build --release -q -p geoid-cli
geoid=target/release/geoid
out=docs/bench/pixel
mkdir -p "$out"
what=${1:-all}
[ $# -gt 0 ] && shift
if [ "$what" = ensemble ]; then
  e=${1:?bench-pixel.sh ensemble E [SCENES]: give the ensemble size}
  shift
fi
scenes=${*:-tabletop room courtyard}

if [ "$what" = all ] || [ "$what" = main ]; then
  for scene in $scenes; do
    "$geoid" -q bench consistency --scene "data/scenes/$scene" --model pixel --device cpu \
      --out "$out/$scene"
  done
fi
if [ "$what" = ensemble ]; then
  for scene in $scenes; do
    "$geoid" -q bench consistency --scene "data/scenes/$scene" --model pixel --device cpu \
      --ensemble "$e" --out "$out/ensemble$e/$scene"
  done
  exit 0
fi
if [ "$what" = all ] || [ "$what" = median ]; then
  for scene in $scenes; do
    "$geoid" -q bench consistency --scene "data/scenes/$scene" --model pixel --device cpu \
      --estimator median --out "$out/median/$scene"
  done
fi

# Table 3: one change each against the defaults (median, outlier rejection with k = 3, Adam,
# guidance on the last 80 % of the steps) at lr 0.05 and the median, the model's defaults when
# they were made, spelled out: `defaults` is lr 0.05 from 0.2 at noise scale 1, and today's
# defaults (lr 0.02 on the last half, the mean, noise scale 0.9, chosen in
# docs/bench/pixel/tuning-margin.md) are the main run.
ablate() {
  local name=$1
  shift
  local lr=(--lr 0.05) est=(--estimator median) from=(--guide-from 0.2) noise=(--noise-scale 1)
  [[ " $* " == *" --lr "* ]] && lr=()
  [[ " $* " == *" --estimator "* ]] && est=()
  [[ " $* " == *" --guide-from "* ]] && from=()
  [[ " $* " == *" --noise-scale "* ]] && noise=()
  "$geoid" -q bench consistency --scene data/scenes/tabletop --model pixel --device cpu \
    --geometry perturbed --views 8 --subsets 5 --out "$out/ablations/$name" "${lr[@]}" "${est[@]}" "${from[@]}" "${noise[@]}" "$@" > /dev/null
  echo "$name $*"
}
[ "$what" = main ] || [ "$what" = median ] && exit 0
ablate defaults
ablate mean --estimator mean
ablate no-outlier-rejection --outlier-k inf
ablate guide-all-steps --guide-from 0
ablate guide-last-20 --guide-from 0.8
ablate lr-0.01 --lr 0.01
ablate lr-0.2 --lr 0.2
ablate sgd-1e-4 --optimizer sgd --lr 1e-4
ablate sgd-1e-3 --optimizer sgd --lr 1e-3

{
  echo "Ablations (paper table 3) on tabletop, perturbed geometry, 8 views, 5 subsets: held-out MAD and"
  echo "quality against the truth, mean over subsets (unguided input | guided)."
  echo
  echo "| variant | albedo MAD | roughness MAD | metallic MAD | albedo PSNR | albedo SSIM | roughness RMSE | metallic RMSE |"
  echo "|---|---:|---:|---:|---:|---:|---:|---:|"
  for d in "$out"/ablations/*/; do
    python3 - "$d" <<'EOF'
import json, sys, os
r = json.load(open(os.path.join(sys.argv[1], "consistency.json")))
rows = {x["modality"]: x for x in r["rows"]}
def pair(m, key_in, key_g):
    a, b = rows[m][key_in]["mean"], rows[m][key_g]["mean"]
    return f"{a:.4f} \u2192 {b:.4f}"
cells = [pair(m, "input_mad", "guided_mad") for m in ("albedo", "roughness", "metallic")]
cells.append(pair("albedo", "input_quality", "guided_quality"))
cells.append(pair("albedo", "input_ssim", "guided_ssim"))
cells += [pair(m, "input_quality", "guided_quality") for m in ("roughness", "metallic")]
print("| " + os.path.basename(os.path.normpath(sys.argv[1])) + " | " + " | ".join(cells) + " |")
EOF
  done
} > "$out/ablations.md"
cat "$out/ablations.md"
