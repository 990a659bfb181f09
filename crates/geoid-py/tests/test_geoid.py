"""The Python package on the built wheel: the same results as the CLI on the same inputs, NumPy
in and out, and bad input refused with the CLI's messages."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from safetensors_reader import tensors_and_metadata

import geoid
from conftest import run_geoid


def test_consensus_file_equals_the_clis(scene, tmp_path):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    c = geoid.consensus(geo, preds)
    c.save(tmp_path / "py.safetensors")
    run_geoid(
        "-q", "consensus", "--geometry", str(scene / "geometry.safetensors"),
        "--predictions", str(scene / "predictions.safetensors"), "--out", str(tmp_path / "cli.safetensors"),
    )
    # Byte for byte: the file holds what was computed, the run's seconds and peak memory go to
    # the JSON beside it.
    assert (tmp_path / "py.safetensors").read_bytes() == (tmp_path / "cli.safetensors").read_bytes()
    a, ma = tensors_and_metadata(tmp_path / "py.safetensors")
    assert {"voxel_index", "albedo_consensus", "extrinsic"} <= a.keys()
    assert json.loads(ma["summary"])["seconds"]["consensus"] == 0.0
    assert json.loads((tmp_path / "cli.json").read_text())["seconds"]["consensus"] > 0.0
    assert len(c) == json.loads((tmp_path / "cli.json").read_text())["voxels"]
    # A loaded consensus takes the run's measurements from the .json beside it, and saving it
    # again keeps them.
    loaded = geoid.Consensus.load(tmp_path / "cli.safetensors")
    cli_summary = json.loads((tmp_path / "cli.json").read_text())
    assert loaded.summary["seconds"] == cli_summary["seconds"]
    loaded.save(tmp_path / "again.safetensors")
    assert json.loads((tmp_path / "again.json").read_text())["seconds"] == cli_summary["seconds"]
    assert (tmp_path / "again.safetensors").read_bytes() == (tmp_path / "cli.safetensors").read_bytes()


def test_arrays_in_equal_the_file(scene):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    s = geo.num_views
    assert geo.world_points.shape == (s, *geo.shape, 3) and geo.world_points.dtype == np.float32
    again = geoid.Geometry(geo.world_points, geo.conf, geo.depth, geo.extrinsic, geo.intrinsic, names=geo.names)
    maps = {m: preds[m] for m in preds.modalities}
    assert maps["albedo"].shape[-1] == 3 and maps["roughness"].shape[-1] == 1
    p2 = geoid.Predictions(maps, names=preds.names)
    a = geoid.consensus(geo, preds, seed=3)
    b = geoid.consensus(again, p2, seed=3)
    assert len(a) == len(b) > 100
    va, vb = a.voxels(), b.voxels()
    for k in va:
        np.testing.assert_array_equal(va[k], vb[k], err_msg=k)
    ta, tb = a.targets("albedo"), b.targets("albedo")
    assert len(ta) == s
    for x, y in zip(ta, tb):
        np.testing.assert_array_equal(x.pixel, y.pixel)
        np.testing.assert_array_equal(x.value, y.value)
        assert x.pixel.shape == (len(x.weight), 2) and x.value.shape == (len(x.weight), 3)
        assert np.all(x.weight > 0)


def test_grids_map_predictions_of_another_size(scene):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    base = geoid.consensus(geo, preds)
    # The same maps at twice the size (each pixel repeated 2 x 2), declared as such: with pixel
    # centres at integers, big = 2 * small + 0.5, so twice the scale and 2 x offset + 0.5.
    big = {m: np.ascontiguousarray(preds[m].repeat(2, axis=1).repeat(2, axis=2)) for m in preds.modalities}
    g = preds.grids[0]
    assert g["name"] == geo.grids[0]["name"] and g["image_width"] == geo.grids[0]["image_width"]
    w, h = g["image_width"], g["image_height"]
    grids = [
        geoid.grid(w, h, 2 * p["scale_x"], 2 * p["scale_y"], 2 * p["offset_x"] + 0.5, 2 * p["offset_y"] + 0.5)
        for p in preds.grids
    ]
    up = geoid.consensus(geo, geoid.Predictions(big, names=preds.names, grids=grids))
    assert len(up) == len(base)
    # The targets live on the larger grid: up to twice the coordinates (+0.5) of the base's.
    tb, tu = base.targets("albedo")[0], up.targets("albedo")[0]
    assert tu.pixel[:, 0].max() > 1.5 * tb.pixel[:, 0].max()
    assert tu.pixel[:, 0].max() <= big["albedo"].shape[2] and tu.pixel[:, 1].max() <= big["albedo"].shape[1]
    # The consensus values: bilinear reads of repeated pixels, close to the original's.
    va, vu = base.voxels()["albedo"], up.voxels()["albedo"]
    assert np.abs(va - vu).mean() < 0.02
    with pytest.raises(ValueError, match="3 grids for 4 views"):
        geoid.Predictions(big, grids=grids[:3])
    with pytest.raises(ValueError, match="4 view names for 3 grids"):
        geoid.Predictions(big, names=preds.names, grids=grids[:3])
    with pytest.raises(ValueError, match="grid of view `img_000`: scales must be positive"):
        geoid.Predictions(big, names=preds.names, grids=[geoid.grid(w, h, 0.0, 2.0)] * 4)


def test_non_contiguous_arrays_are_read_in_c_order(scene):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    wp = np.asfortranarray(geo.world_points)
    assert not wp.flags.c_contiguous
    g2 = geoid.Geometry(wp, geo.conf, geo.depth, geo.extrinsic, geo.intrinsic)
    np.testing.assert_array_equal(g2.world_points, geo.world_points)


def test_c_contiguous_arrays_are_used_in_place_and_copied_on_request(scene):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    wp, albedo = geo.world_points, preds["albedo"]
    lent = geoid.Geometry(wp, geo.conf, geo.depth, geo.extrinsic, geo.intrinsic, names=geo.names)
    copied = geoid.Geometry(wp, geo.conf, geo.depth, geo.extrinsic, geo.intrinsic, names=geo.names, copy=True)
    lent_maps = geoid.Predictions({"albedo": albedo}, names=preds.names)
    before = geoid.consensus(lent, lent_maps, seed=1)
    # The lent geometry and maps read the caller's memory; the copy does not.
    old = float(wp[0, 0, 0, 0])
    wp[0, 0, 0, 0] = 123.0
    albedo[1, 2, 3, 0] = 0.75
    assert lent.world_points[0, 0, 0, 0] == 123.0
    assert copied.world_points[0, 0, 0, 0] == old
    assert lent_maps["albedo"][1, 2, 3, 0] == 0.75
    wp[0, 0, 0, 0] = old
    # The core holds the arrays: dropping the caller's names keeps the memory alive.
    del wp, albedo
    import gc

    gc.collect()
    again = geoid.consensus(lent, geoid.Predictions({"albedo": preds["albedo"]}, names=preds.names), seed=1)
    assert len(before) == len(again) > 100
    np.testing.assert_array_equal(before.voxels()["albedo"], again.voxels()["albedo"])
    fortran = np.asfortranarray(geo.depth)
    with pytest.raises(ValueError, match=r"`depth` is not a C-contiguous.*np.ascontiguousarray\(depth\)"):
        geoid.Geometry(geo.world_points, geo.conf, fortran, geo.extrinsic, geo.intrinsic, copy=False)
    with pytest.raises(ValueError, match=r'`maps\["albedo"\]` is not a C-contiguous'):
        geoid.Predictions({"albedo": preds["albedo"][:, ::2]}, copy=False)


LENT_MEMORY = """
import resource, sys
import numpy as np
import geoid

s, h, w = 32, 512, 512
wp = np.full((s, h, w, 3), 0.5, np.float32)
conf = np.full((s, h, w), 2.0, np.float32)
depth = np.full((s, h, w), 1.0, np.float32)
ext = np.tile(np.eye(3, 4, dtype=np.float32), (s, 1, 1))
k = np.array([[100, 0, w / 2], [0, 100, h / 2], [0, 0, 1]], np.float32)
intr = np.tile(k, (s, 1, 1))
peak = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
base = peak()
g = geoid.Geometry(wp, conf, depth, ext, intr, depth_conf=conf, copy=None if sys.argv[1] == "none" else True)
print(peak() - base)
"""


@pytest.mark.parametrize("copy,low,high", [("none", 0, 16e6), ("true", 190e6, 400e6)])
def test_lending_saves_the_copy_of_the_geometry(copy, low, high):
    """Peak memory of building a geometry from 201 MB of arrays (depth_conf passed as conf):
    nothing beyond the arrays when they are lent (0.4 MB measured), one more copy of every
    array when copied (201.7 MB measured)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", LENT_MEMORY, copy], capture_output=True, text=True, check=True)
    grown = int(out.stdout.split()[-1])
    assert low <= grown <= high, f"copy={copy}: peak grew by {grown / 1e6:.1f} MB"


def test_settings_are_the_clis_and_change_the_result(scene):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    assert geoid.DEFAULTS["tau_c"] == 0.35 and geoid.DEFAULTS["alpha"] == 2.5
    assert geoid.DEFAULTS["outlier_k"] == 3.0 and geoid.DEFAULTS["targets"] == "pixel"
    base = geoid.consensus(geo, preds)
    coarse = geoid.consensus(geo, preds, alpha=5.0)
    assert coarse.voxel_size == pytest.approx(2 * base.voxel_size)
    no_outliers = geoid.consensus(geo, preds, outlier_k=math.inf, estimator="mean")
    assert no_outliers.settings["estimator"] == "mean"
    assert no_outliers.summary["targets"]["albedo"]["outliers"] == 0
    with pytest.raises(TypeError, match="unknown consensus setting `tau`"):
        geoid.consensus(geo, preds, tau=0.3)
    with pytest.raises(ValueError, match="consensus setting `targets`"):
        geoid.consensus(geo, preds, targets="pixels")


def test_evaluate_matches_geoid_eval(scene, tmp_path):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    truth = geoid.Predictions.read(scene / "truth.safetensors")
    c = geoid.consensus(geo, preds)
    c.save(tmp_path / "c.safetensors")
    c2 = geoid.Consensus.load(tmp_path / "c.safetensors")
    assert len(c2) == len(c) and c2.names == c.names
    r = geoid.evaluate(c2, preds, truth=truth)
    run_geoid(
        "-q", "eval", "--consensus", str(tmp_path / "c.safetensors"),
        "--predictions", str(scene / "predictions.safetensors"),
        "--gt", str(scene / "truth.safetensors"), "--json", str(tmp_path / "e.json"),
    )
    cli = json.loads((tmp_path / "e.json").read_text())
    assert r == cli
    assert r["albedo"]["voxels_scored"] > 10 and "albedo_psnr" in r["quality"]
    # The truth is consistent: far lower MAD than the perturbed predictions.
    t = geoid.evaluate(c2, truth)
    assert "quality" not in t
    assert t["albedo"]["mad"] < 0.5 * r["albedo"]["mad"]
    with pytest.raises(ValueError, match="unknown voxel set"):
        geoid.evaluate(c2, preds, voxels="some")


def test_read_truth_scores_a_rendered_scene_on_its_surface_as_geoid_eval(tmp_path):
    """A rendered scene's gt/ read with read_truth is NaN where the depth sees no surface and
    the truth elsewhere, and evaluate with it equals `geoid eval --gt`; read keeps the
    renderer's zeros, which score differently."""
    scene = Path(__file__).resolve().parents[3] / "data" / "scenes" / "tabletop"
    gt = scene / "gt"
    run_geoid("-q", "scene", "--scene", str(scene), "--out", str(tmp_path / "s"), "--simulate")
    sim = tmp_path / "s" / "simulated"
    run_geoid(
        "-q", "consensus", "--geometry", str(tmp_path / "s" / "geometry.safetensors"),
        "--predictions", str(sim), "--out", str(tmp_path / "c.safetensors"),
    )
    truth, raw = geoid.Predictions.read_truth(gt), geoid.Predictions.read(gt)
    assert truth.names == raw.names and truth.modalities == raw.modalities
    for m in truth.modalities:
        t, r = truth[m], raw[m]
        off = np.isnan(t).all(axis=-1)
        # The tabletop's background is 8.1 % of its pixels; there the true maps are zero
        # (all but a few edge pixels, 0.02 %, where the antialiased maps catch some surface).
        assert 0.07 < off.mean() < 0.09, m
        assert (r[off] == 0.0).all(axis=-1).mean() > 0.999, m
        assert not np.isnan(t[~off]).any(), m
        np.testing.assert_array_equal(t[~off], r[~off], err_msg=m)
    c = geoid.Consensus.load(tmp_path / "c.safetensors")
    preds = geoid.Predictions.read(sim)
    run_geoid(
        "-q", "eval", "--consensus", str(tmp_path / "c.safetensors"), "--predictions", str(sim),
        "--gt", str(gt), "--json", str(tmp_path / "e.json"),
    )
    cli = json.loads((tmp_path / "e.json").read_text())
    assert geoid.evaluate(c, preds, truth=truth) == cli
    assert geoid.evaluate(c, preds, truth=raw)["quality"] != cli["quality"]


def test_bad_input_raises_clear_exceptions(scene, tmp_path):
    geo = geoid.Geometry.read(scene / "geometry.safetensors")
    wp, conf, d, e, k = geo.world_points, geo.conf, geo.depth, geo.extrinsic, geo.intrinsic
    with pytest.raises(TypeError, match="`world_points` has dtype float64"):
        geoid.Geometry(wp.astype(np.float64), conf, d, e, k)
    with pytest.raises(ValueError, match=r"`conf` has shape \[4, 48, 63\]"):
        geoid.Geometry(wp, conf[:, :, :-1].copy(), d, e, k)
    with pytest.raises(ValueError, match="3 view names for 4 views"):
        geoid.Geometry(wp, conf, d, e, k, names=["a", "b", "c"])
    bad = e.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="camera of view `view_001` has non-finite entries"):
        geoid.Geometry(wp, conf, d, bad, k)
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        geoid.Geometry.read(tmp_path / "nope.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}      ")
    with pytest.raises(ValueError, match="junk.safetensors"):
        geoid.Geometry.read(junk)
    preds = geoid.Predictions.read(scene / "predictions.safetensors")
    albedo = preds["albedo"]
    with pytest.raises(ValueError, match="has 1 channels, albedo has 3"):
        geoid.Predictions({"albedo": albedo[..., :1].copy()})
    with pytest.raises(ValueError, match="unknown modality `normal`"):
        geoid.Predictions({"normal": albedo})
    with pytest.raises(ValueError, match="holds 3 views, another modality 4"):
        geoid.Predictions({"albedo": albedo, "roughness": preds["roughness"][:3].copy()})
    # Predictions of fewer views than the geometry's: refused, naming the views they lack.
    other = geoid.Predictions({"albedo": albedo[:3].copy()}, names=["a", "b", "c"])
    with pytest.raises(ValueError, match=r"has no predictions for view\(s\) \["):
        geoid.consensus(geo, other)
    with pytest.raises(ValueError, match="summary goes next to the file"):
        geoid.consensus(geo, preds).save(tmp_path / "c.json")


def test_the_wheel_installs_the_engine_free_command():
    r = run_geoid("--help")
    assert "consensus" in r.stdout and "eval" in r.stdout
    r = run_geoid("consensus", "--geometry", "/nonexistent.safetensors", "--predictions", "x", check=False)
    assert r.returncode == 1 and "/nonexistent.safetensors" in r.stderr
    r = run_geoid("consensus", "--bogus", check=False)
    assert r.returncode == 2
