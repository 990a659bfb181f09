"""Lays out a split of the training renders as a benchmark scene folder (symbolic links), so
that `geoid predict` and `scripts/bench/pixel_accuracy.py` score the model on it.

`geoid train` holds out every 50th scene folder in sorted order (the 50th, 100th, ...: with all
640 scenes rendered, s00049, s00099, ..., s00599) for its validation loss; `--split validation`
takes those, `--split train` the same number of scenes it trains on (s00000, s00050, ...).

    python3 scripts/training/split_as_scene.py ~/.cache/geoid/training /tmp/heldout
    geoid-torch predict --model pixel --images /tmp/heldout/images --out /tmp/heldout-pred
    python3 scripts/bench/pixel_accuracy.py /tmp/heldout /tmp/heldout-pred

Per view `<scene>_<k>`: `images/<name>.png`, `depth/<name>.png` and `gt/<name>/albedo.exr`,
`roughness.png`, `metallic.png`, each a link to the render's file.
"""

import argparse
import os

VALIDATION_EVERY = 50  # geoid-models' training::dataset::VALIDATION_EVERY


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("renders", help="the folder of render_training.py (s00000, s00001, ...)")
    p.add_argument("out", help="the scene folder to make (must not exist)")
    p.add_argument("--split", choices=("validation", "train"), default="validation")
    a = p.parse_args()
    root = os.path.abspath(a.renders)
    done = sorted(d for d in os.listdir(root) if os.path.isfile(os.path.join(root, d, "done.json")))
    if not done:
        raise SystemExit(f"{root}: no finished scenes (folders with done.json)")
    first = VALIDATION_EVERY - 1 if a.split == "validation" else 0
    scenes = done[first::VALIDATION_EVERY]
    if not scenes:
        raise SystemExit(f"{root}: {len(done)} scenes, fewer than the {VALIDATION_EVERY} a validation scene needs")
    if os.path.exists(a.out):
        raise SystemExit(f"{a.out} exists: give a new folder")
    for d in ("images", "depth", "gt"):
        os.makedirs(os.path.join(a.out, d))
    views = 0
    for s in scenes:
        k = 0
        while os.path.isfile(os.path.join(root, s, f"{k}.png")):
            name = f"{s}_{k}"
            src = lambda suffix: os.path.join(root, s, f"{k}{suffix}")  # noqa: E731
            os.symlink(src(".png"), os.path.join(a.out, "images", f"{name}.png"))
            os.symlink(src("_depth.png"), os.path.join(a.out, "depth", f"{name}.png"))
            gt = os.path.join(a.out, "gt", name)
            os.makedirs(gt)
            os.symlink(src("_albedo.exr"), os.path.join(gt, "albedo.exr"))
            for m in ("roughness", "metallic"):
                os.symlink(src(f"_{m}.png"), os.path.join(gt, f"{m}.png"))
            k += 1
            views += 1
    print(f"{a.out}: {len(scenes)} {a.split} scenes ({scenes[0]} ... {scenes[-1]}), {views} views")


if __name__ == "__main__":
    main()
