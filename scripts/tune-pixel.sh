#!/usr/bin/env bash
# Chooses the embedded pixel model's guidance defaults on the validation scenes
# (data/validation/: study, patio - rendered like the benchmark's, never scored as results),
# so the defaults are not fitted to the three benchmark scenes.
#
#   bash scripts/tune-pixel.sh [VARIANT...]    # default: every variant below
#   GEOID_TUNING_OUT=docs/bench/pixel/tuning-margin bash scripts/tune-pixel.sh ...   # elsewhere
#
# Each variant is one `geoid bench consistency --model pixel` per validation scene (V = 8, 16,
# 2 subsets, true and perturbed geometry; every setting spelled out, so that a variant means the
# same whatever the defaults become) into docs/bench/pixel/tuning/<variant>/<scene>/;
# docs/bench/pixel/tuning.md tabulates them (scripts/bench/tuning_table.py) against the goal:
# held-out MAD of albedo and roughness >= 20 % below unguided, albedo PSNR no more than 0.1 dB
# and roughness RMSE no more than 0.005 worse, in every row.
#
# Run it on a quiet machine: libtorch's threads and a second heavy process slow each other down
# many times over on 2 cores (the figures are the same, only the time changes).
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(bash scripts/torch-env.sh)"
# GEOID_BIN: a geoid-torch binary to tune with instead of building this checkout's.
geoid=${GEOID_BIN:-}
if [ -z "$geoid" ]; then
  cargo build --release -q -p geoid-cli
  geoid=target/release/geoid-torch
fi
# A variant already in the folder is not run again: a new pipeline needs a new folder.
out=${GEOID_TUNING_OUT:-docs/bench/pixel/tuning}
mkdir -p "$out"

declare -A variants=(
  [lr-0.05]="--lr 0.05 --guide-from 0.2 --estimator median --noise-scale 1"
  [lr-0.02]="--lr 0.02 --guide-from 0.2 --estimator median --noise-scale 1"
  [lr-0.01]="--lr 0.01 --guide-from 0.2 --estimator median --noise-scale 1"
  [lr-0.005]="--lr 0.005 --guide-from 0.2 --estimator median --noise-scale 1"
  [lr-0.01-mean]="--lr 0.01 --guide-from 0.2 --estimator mean --noise-scale 1"
  [lr-0.005-mean]="--lr 0.005 --guide-from 0.2 --estimator mean --noise-scale 1"
  [lr-0.01-mean-from-0.5]="--lr 0.01 --guide-from 0.5 --estimator mean --noise-scale 1"
  [lr-0.02-mean-from-0.5]="--lr 0.02 --guide-from 0.5 --estimator mean --noise-scale 1"
  [lr-0.01-no-outlier-rejection]="--lr 0.01 --guide-from 0.2 --outlier-k inf --estimator median --noise-scale 1"
  [lr-0.01-from-0.5]="--lr 0.01 --guide-from 0.5 --estimator median --noise-scale 1"
  [sgd-0.003]="--optimizer sgd --lr 0.003 --guide-from 0.2 --estimator median --noise-scale 1"
  [sgd-0.01]="--optimizer sgd --lr 0.01 --guide-from 0.2 --estimator median --noise-scale 1"
  [lr-0.05-align-gain]="--lr 0.05 --guide-from 0.2 --align-gain --estimator median --noise-scale 1"
  [lr-0.01-align-gain]="--lr 0.01 --guide-from 0.2 --align-gain --estimator median --noise-scale 1"
  [lr-0.02-mean-from-0.5-noise-0.8]="--lr 0.02 --guide-from 0.5 --estimator mean --noise-scale 0.8"
  [lr-0.01-mean-from-0.5-noise-0.8]="--lr 0.01 --guide-from 0.5 --estimator mean --noise-scale 0.8"
  [lr-0.02-mean-from-0.6-noise-0.8]="--lr 0.02 --guide-from 0.6 --estimator mean --noise-scale 0.8"
  [lr-0.02-mean-from-0.5-noise-0.9]="--lr 0.02 --guide-from 0.5 --estimator mean --noise-scale 0.9"
)
names=("$@")
[ ${#names[@]} -eq 0 ] && names=("${!variants[@]}")
for name in "${names[@]}"; do
  flags=${variants[$name]:?"unknown variant $name (one of: ${!variants[*]})"}
  for scene in study patio; do
    [ -f "$out/$name/$scene/consistency.json" ] && continue
    # shellcheck disable=SC2086
    "$geoid" -q bench consistency --scene "data/validation/$scene" --model pixel --device cpu \
      --views 8,16 --subsets 2 --out "$out/$name/$scene" $flags > /dev/null
    echo "$name $scene done"
  done
done
python3 scripts/bench/tuning_table.py "$out" > "$out.md"
cat "$out.md"
