"""Loads a `geoid export nerfstudio` folder with nerfstudio's own dataparser and checks it
against the rendered scene it was exported from (independent of geoid's code).

    python scripts/exports/check_nerfstudio.py EXPORT_DIR data/scenes/tabletop

Checks, per view: nerfstudio's camera_to_worlds equals inv([R|t]) of the scene's OpenCV
extrinsic with its y and z axes negated (OpenGL), fx/fy equal K, cx/cy equal K's + 0.5
(nerfstudio puts pixel centres at +0.5); the depth nerfstudio loads (its get_depth_image_from_path
with the dataparser's depth_unit_scale_factor) equals the scene's millimetre depth in metres;
the roughness map is the scene's true roughness to 8 bits; the extra map keys are there.
Poses are loaded as they are written (orientation_method / center_method "none", no scaling),
so the comparison is exact up to float32.
"""

import json
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.data.utils.data_utils import get_depth_image_from_path


def main(export: Path, scene: Path) -> None:
    cams = json.loads((scene / "cameras.json").read_text())
    config = NerfstudioDataParserConfig(
        data=export,
        orientation_method="none",
        center_method="none",
        auto_scale_poses=False,
        eval_mode="all",
    )
    out = config.setup().get_dataparser_outputs(split="train")
    names = [Path(f).stem for f in out.image_filenames]
    assert sorted(names) == sorted(cams), (names, list(cams))
    c = out.cameras
    meta = json.loads((export / "transforms.json").read_text())
    frames = {Path(f["file_path"]).stem: f for f in meta["frames"]}
    depth_files = out.metadata["depth_filenames"]
    scale = out.metadata["depth_unit_scale_factor"]
    assert scale == 1e-3, scale
    worst = {"pose": 0.0, "depth": 0.0, "roughness": 0.0}
    for i, name in enumerate(names):
        cam = cams[name]
        w2c = np.eye(4)
        w2c[:3] = np.array(cam["extrinsic"])
        c2w = np.linalg.inv(w2c) @ np.diag([1.0, -1.0, -1.0, 1.0])
        got = c.camera_to_worlds[i].numpy().astype(np.float64)
        worst["pose"] = max(worst["pose"], float(np.abs(got - c2w[:3]).max()))
        k = np.array(cam["K"])
        for have, want in [
            (c.fx[i], k[0, 0]),
            (c.fy[i], k[1, 1]),
            (c.cx[i], k[0, 2] + 0.5),
            (c.cy[i], k[1, 2] + 0.5),
            (c.width[i], cam["width"]),
            (c.height[i], cam["height"]),
        ]:
            assert abs(float(have) - want) < 1e-4, (name, float(have), want)
        depth = get_depth_image_from_path(
            depth_files[i], int(c.height[i]), int(c.width[i]), scale
        ).numpy()[..., 0]
        truth = np.asarray(Image.open(scene / "depth" / f"{name}.png"), dtype=np.float64) * 1e-3
        worst["depth"] = max(worst["depth"], float(np.abs(depth - truth).max()))
        frame = frames[name]
        for key in ("albedo_file_path", "roughness_file_path", "metallic_file_path"):
            assert (export / frame[key]).is_file(), (name, key)
        ours = np.asarray(Image.open(export / frame["roughness_file_path"]), dtype=np.float64) / 255
        true_r = np.asarray(Image.open(scene / "gt" / name / "roughness.png"), dtype=np.float64) / 65535
        worst["roughness"] = max(worst["roughness"], float(np.abs(ours - true_r).max()))
    print(f"{len(names)} frames through nerfstudio's dataparser; worst differences: {worst}")
    assert worst["pose"] < 1e-5, worst
    assert worst["depth"] < 1e-6, worst
    assert worst["roughness"] <= 0.5 / 255 + 1e-6, worst


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
