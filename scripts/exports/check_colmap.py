"""Reads the COLMAP model of a `geoid export matspray` scene with nerfstudio's copy of COLMAP's
own reader (`nerfstudio/data/utils/colmap_parsing_utils.py`, COLMAP's read_write_model.py) in
both formats, and checks it against the rendered scene it was exported from.

    python scripts/exports/check_colmap.py SCENE_EXPORT data/scenes/tabletop

Checks: the .bin and .txt models agree (cameras exactly, poses to the text's 17 digits, points
to float32); every camera is PINHOLE on the 384x288 photo with fx, fy = K and cx, cy = K's +
0.5 (COLMAP's pixel centres); every image's rotation and translation equal the scene's OpenCV
extrinsic; every image name is a file in images/ and every material file MatSpray looks up
(<name>_basecolor.png, ..) exists.
"""

import json
import sys
from pathlib import Path

import numpy as np

from nerfstudio.data.utils import colmap_parsing_utils as cpu


def main(export: Path, scene: Path) -> None:
    cams = json.loads((scene / "cameras.json").read_text())
    model = export / "sparse" / "0"
    cb, ct = cpu.read_cameras_binary(model / "cameras.bin"), cpu.read_cameras_text(model / "cameras.txt")
    ib, it = cpu.read_images_binary(model / "images.bin"), cpu.read_images_text(model / "images.txt")
    pb, pt = cpu.read_points3D_binary(model / "points3D.bin"), cpu.read_points3D_text(model / "points3D.txt")
    assert sorted(cb) == sorted(ct), "cameras.bin and cameras.txt list other cameras"
    for i, cam in cb.items():
        t = ct[i]
        same = (cam.model, cam.width, cam.height) == (t.model, t.width, t.height)
        assert same and (cam.params == t.params).all(), (cam, t)
    assert sorted(ib) == sorted(it) and sorted(pb) == sorted(pt)
    worst = {"pose": 0.0, "bin_vs_txt": 0.0}
    for i, image in ib.items():
        text = it[i]
        assert image.name == text.name and image.camera_id == text.camera_id
        d = max(np.abs(image.qvec - text.qvec).max(), np.abs(image.tvec - text.tvec).max())
        worst["bin_vs_txt"] = max(worst["bin_vs_txt"], float(d))
        name = Path(image.name).stem
        cam, c = cb[image.camera_id], cams[name]
        k = np.array(c["K"])
        assert cam.model == "PINHOLE" and (cam.width, cam.height) == (c["width"], c["height"]), cam
        want = [k[0, 0], k[1, 1], k[0, 2] + 0.5, k[1, 2] + 0.5]
        assert np.abs(cam.params - want).max() < 1e-9, (cam.params, want)
        e = np.array(c["extrinsic"])
        d = max(np.abs(cpu.qvec2rotmat(image.qvec) - e[:, :3]).max(), np.abs(image.tvec - e[:, 3]).max())
        worst["pose"] = max(worst["pose"], float(d))
        assert (export / "images" / image.name).is_file(), image.name
        key = image.name.split(".")[0]
        for folder, suffix in [("baseColor", "basecolor"), ("roughness", "roughness"), ("metallic", "metallic")]:
            f = export / "train" / f"geoid_{folder}" / f"{key}_{suffix}.png"
            assert f.is_file(), f
    for i, p in pb.items():
        assert np.abs(p.xyz - pt[i].xyz).max() < 1e-5 * max(1.0, np.abs(p.xyz).max()), i
        assert (p.rgb == pt[i].rgb).all(), i
    print(f"{len(ib)} images, {len(pb)} points read with COLMAP's reader; worst differences: {worst}")
    assert worst["pose"] < 1e-6 and worst["bin_vs_txt"] < 1e-12, worst


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
