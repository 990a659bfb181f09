"""One picture of a modality across runs: per view a row of the photo, each run's map and the
true map, side by side at the photo's size, so a change a table can only average (speckle, a
frame, a colour cast) is seen.

    python3 -m pip install numpy pillow OpenEXR
    python3 scripts/bench/side_by_side.py --scene data/scenes/tabletop --views v0473a4 v096b1f \
        --run "noise 1" /tmp/demo/v8/guided --run "noise 0.9" geoid-demo/v8/guided \
        --out docs/bench/pixel/noise-scale.png

A run is a predictions folder (one subfolder per view with `<modality>.exr`, as `geoid
predict`, `guide` and `run` write them); albedo is linear there and in the scene's truth, and is
shown sRGB-encoded like the photo. Roughness and metallic are shown as grey levels.
"""

import argparse
import os

import Imath
import numpy as np
import OpenEXR
from PIL import Image, ImageDraw


def read_exr(path):
    f = OpenEXR.InputFile(path)
    dw = f.header()["dataWindow"]
    w, h = dw.max.x - dw.min.x + 1, dw.max.y - dw.min.y + 1
    pt = Imath.PixelType(Imath.PixelType.FLOAT)
    names = [c for c in "RGB" if c in f.header()["channels"]] or list(f.header()["channels"])
    return np.stack([np.frombuffer(f.channel(c, pt), np.float32).reshape(h, w) for c in names], -1)


def to_srgb(linear):
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def tile(values, size, srgb):
    """An 8-bit RGB image of `values` (H x W x C, linear) at `size` (W, H)."""
    if values.shape[-1] == 1:
        values = np.repeat(values, 3, -1)
    shown = to_srgb(values) if srgb else np.clip(values, 0.0, 1.0)
    img = Image.fromarray((shown * 255 + 0.5).astype(np.uint8))
    return img.resize(size, Image.BILINEAR)


def truth(scene, view, modality):
    gt = os.path.join(scene, "gt", view)
    exr = os.path.join(gt, f"{modality}.exr")
    if os.path.exists(exr):
        return read_exr(exr)
    png = np.asarray(Image.open(os.path.join(gt, f"{modality}.png")), np.float32)
    scale = 65535.0 if png.max() > 255 else 255.0
    return (png / scale)[..., None] if png.ndim == 2 else png[..., :3] / scale


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", required=True, help="a rendered scene folder (images/, gt/)")
    ap.add_argument("--views", nargs="+", required=True, help="view names, one row each")
    ap.add_argument("--run", nargs=2, action="append", metavar=("LABEL", "DIR"), required=True)
    ap.add_argument("--modality", default="albedo", choices=["albedo", "roughness", "metallic"])
    ap.add_argument("--width", type=int, default=256, help="width of each tile in pixels")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    srgb = a.modality == "albedo"
    labels = ["photo"] + [label for label, _ in a.run] + ["truth"]
    rows = []
    for view in a.views:
        photo = Image.open(os.path.join(a.scene, "images", f"{view}.png")).convert("RGB")
        size = (a.width, round(a.width * photo.height / photo.width))
        row = [photo.resize(size, Image.BILINEAR)]
        for _, d in a.run:
            row.append(tile(read_exr(os.path.join(d, view, f"{a.modality}.exr")), size, srgb))
        row.append(tile(truth(a.scene, view, a.modality), size, srgb))
        rows.append(row)
    w, h = rows[0][0].size
    head = 18
    sheet = Image.new("RGB", (w * len(labels), head + h * len(rows)), "white")
    draw = ImageDraw.Draw(sheet)
    for k, label in enumerate(labels):
        draw.text((k * w + 4, 3), label, fill="black")
    for r, row in enumerate(rows):
        for k, img in enumerate(row):
            sheet.paste(img, (k * w, head + r * h))
    sheet.save(a.out, optimize=True)


if __name__ == "__main__":
    main()
