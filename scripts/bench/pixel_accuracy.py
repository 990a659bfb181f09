"""What the errors of a predictor's maps are made of, against a rendered scene's true maps.

The consistency benchmark scores quality as albedo PSNR and roughness / metallic RMSE. This
splits those figures into what a better model would have to fix: for albedo, the PSNR after the
one per-channel gain that best fits the truth (the share of the error that is a global
brightness / white-balance bias, which no single photo can pin down) and the correlation of
luminance; for roughness and metallicity, the RMSE beside those of constant predictions (the
scene's true mean, and zero for metallicity) and the correlation with the truth. A map that
is uncorrelated with the truth and no better than a constant has learned nothing that
guidance could make consistent in a useful way. Albedo has two such yardsticks beside it: the
photo itself taken as albedo (sRGB-decoded: no model at all, the shading left in) and the
scene's mean true albedo everywhere (an oracle constant, which no predictor is given).

    python3 -m pip install numpy pillow OpenEXR safetensors
    geoid predict --model pixel --images data/scenes/room/images --out /tmp/room-pred
    python3 scripts/bench/pixel_accuracy.py data/scenes/room /tmp/room-pred [more SCENE PRED ...]

Pixels are those with a surface (depth > 0); every view of the predictions is scored. Prints a
Markdown table, one row per scene.
"""

import argparse
import json
import os
import struct

import Imath
import numpy as np
import OpenEXR
from PIL import Image
from safetensors.numpy import load_file


def read_exr_rgb(path):
    f = OpenEXR.InputFile(path)
    dw = f.header()["dataWindow"]
    w, h = dw.max.x - dw.min.x + 1, dw.max.y - dw.min.y + 1
    pt = Imath.PixelType(Imath.PixelType.FLOAT)
    return np.stack([np.frombuffer(f.channel(c, pt), np.float32).reshape(h, w) for c in "RGB"], -1)


def read_png16(path):
    return np.asarray(Image.open(path), dtype=np.float64) / 65535.0


def view_names(pred_file):
    with open(pred_file, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
    return [v["name"] for v in json.loads(header["__metadata__"]["views"])]


def gathered(scene, pred_dir):
    """Predicted and true values at every surface pixel of every view, per modality."""
    pred_file = os.path.join(pred_dir, "predictions.safetensors")
    pred = load_file(pred_file)
    out = {m: ([], []) for m in ("albedo", "roughness", "metallic")}
    photos = []
    for i, name in enumerate(view_names(pred_file)):
        surface = np.asarray(Image.open(os.path.join(scene, "depth", f"{name}.png"))) > 0
        gt = os.path.join(scene, "gt", name)
        truth = {
            "albedo": read_exr_rgb(os.path.join(gt, "albedo.exr")),
            "roughness": read_png16(os.path.join(gt, "roughness.png")),
            "metallic": read_png16(os.path.join(gt, "metallic.png")),
        }
        for m, (p, t) in out.items():
            if truth[m].shape[:2] != pred[m][i].shape[:2]:
                raise SystemExit(
                    f"{name}: {m} predicted at {pred[m][i].shape[:2]}, true at "
                    f"{truth[m].shape[:2]}: predict at the scene's image size"
                )
            p.append(pred[m][i][surface].astype(np.float64))
            t.append(truth[m][surface])
        photo = np.asarray(Image.open(os.path.join(scene, "images", f"{name}.png")).convert("RGB"))
        if photo.shape[:2] != surface.shape:
            raise SystemExit(f"{name}: photo of {photo.shape[:2]}, depth of {surface.shape}")
        photos.append(srgb_to_linear(photo[surface] / 255.0))
    g = {m: (np.concatenate(p), np.concatenate(t)) for m, (p, t) in out.items()}
    g["photo"] = np.concatenate(photos)
    return g


def srgb_to_linear(x):
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def psnr(a, b):
    return -10.0 * np.log10(np.mean((a - b) ** 2))


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def corr(a, b):
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def row(scene, pred_dir):
    g = gathered(scene, pred_dir)
    pa, ta = g["albedo"]
    gain = (pa * ta).sum(0) / np.maximum((pa * pa).sum(0), 1e-12)
    pr, tr = g["roughness"]
    pm, tm = g["metallic"]
    return [
        os.path.basename(os.path.normpath(scene)),
        f"{psnr(pa, ta):.2f}",
        f"{psnr(pa * gain, ta):.2f}",
        f"{psnr(g['photo'], ta):.2f}",
        f"{psnr(np.broadcast_to(ta.mean(0), ta.shape), ta):.2f}",
        " / ".join(f"{x:.2f}" for x in gain),
        f"{corr(pa.mean(1), ta.mean(1)):.2f}",
        f"{rmse(pr, tr):.3f}",
        f"{rmse(np.full_like(tr, tr.mean()), tr):.3f}",
        f"{corr(pr, tr):.2f}",
        f"{rmse(pm, tm):.3f}",
        f"{rmse(np.zeros_like(tm), tm):.3f}",
        f"{corr(pm, tm):.2f}",
    ]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pairs", nargs="+", metavar="SCENE PRED", help="scene folder, predictions folder, ...")
    a = ap.parse_args()
    if len(a.pairs) % 2:
        ap.error("give scene and predictions folders in pairs")
    head = [
        "scene",
        "albedo PSNR",
        "after the best gain",
        "photo as albedo",
        "mean true albedo (oracle)",
        "gain R / G / B",
        "luminance corr.",
        "roughness RMSE",
        "constant (true mean)",
        "corr.",
        "metallic RMSE",
        "zero",
        "corr.",
    ]
    print("| " + " | ".join(head) + " |")
    print("|---|" + "---:|" * (len(head) - 1))
    for scene, pred in zip(a.pairs[::2], a.pairs[1::2]):
        print("| " + " | ".join(row(scene, pred)) + " |")


if __name__ == "__main__":
    main()
