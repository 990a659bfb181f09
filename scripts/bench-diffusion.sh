#!/usr/bin/env bash
# geoid's UNet and VAE decoder next to diffusers' on the same machine in one session: the two
# alternate (ROUNDS times each, RUNS timed calls per round after a warm-up) so that drift of the
# machine hits both; prints medians and the ratio geoid / diffusers and writes the rows to
# OUT (default docs/bench/diffusion-<device>.json). Extra arguments go to both benchmarks,
# e.g. --device cuda --sizes 768,512 --batches 1,8 --precisions f16,bf16.
set -euo pipefail
cd "$(dirname "$0")/.."
eval "$(GEOID_DEV_TOOLS=1 bash scripts/torch-env.sh)"
cargo build --release -q -p geoid-cli
rounds=${ROUNDS:-3}
runs=${RUNS:-3}
# The device (default cpu) goes to both benchmarks explicitly; the other arguments as given.
device=cpu
args=()
while [ $# -gt 0 ]; do
  if [ "$1" = --device ]; then
    [ $# -ge 2 ] || { echo "--device needs a value" >&2; exit 2; }
    device=$2
    shift 2
  else
    args+=("$1")
    shift
  fi
done
args+=(--device "$device")
out=${OUT:-docs/bench/diffusion-${device%%:*}.json}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for ((r = 0; r < rounds; r++)); do
  target/release/geoid -q bench diffusion --runs "$runs" --json "$work/geoid-$r.json" "${args[@]}"
  python scripts/bench/diffusers_bench.py --runs "$runs" --json "$work/diffusers-$r.json" "${args[@]}" 2> >(grep -v "kept in float32" >&2)
done
python - "$work" "$rounds" "$out" <<'PY'
import json, statistics, sys, platform, os
work, rounds, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
import torch, diffusers
def load(impl):
    rows = {}
    for r in range(rounds):
        for row in json.load(open(f"{work}/{impl}-{r}.json")):
            key = (row["component"], row["precision"], row["size"], row["batch"])
            rows.setdefault(key, []).extend(row["all_seconds"])
    return rows
g, d = load("geoid"), load("diffusers")
table = []
print(f"{'component':<10} {'prec':<4} {'size':>5} {'batch':>5} {'geoid s':>9} {'diffusers s':>11} {'ratio':>6}")
for key in g:
    gs, ds = statistics.median(g[key]), statistics.median(d[key])
    table.append(dict(component=key[0], precision=key[1], size=key[2], batch=key[3],
                      geoid_median_seconds=gs, diffusers_median_seconds=ds, ratio=gs / ds,
                      geoid_seconds=g[key], diffusers_seconds=d[key]))
    print(f"{key[0]:<10} {key[1]:<4} {key[2]:>5} {key[3]:>5} {gs:>9.3f} {ds:>11.3f} {gs / ds:>6.2f}")
meta = dict(machine=platform.node(), cpus=os.cpu_count(), torch=torch.__version__,
            diffusers=diffusers.__version__, threads=torch.get_num_threads(),
            cuda=torch.cuda.get_device_name(0) if torch.cuda.is_available() else None)
os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
json.dump(dict(meta=meta, rows=table), open(out, "w"), indent=2)
print(f"written to {out}")
PY
