"""Phase 2 (voxel consensus, eq. 1-2, targets) in plain NumPy/SciPy: the baseline that
`geoid consensus` is compared against (issue 17: >= 40x). The same equations as
`docs/method.md` phase 2, vectorised the way a careful NumPy user would write them:

confidence filter (quantile 0.35 of the pooled confidences) -> median NN distance of a seeded
sample of 50k query points against the FULL cloud (scipy cKDTree) -> voxels of side 2.5 d~,
n_min = 2 distinct views -> 20 % held out -> per voxel and channel the weighted median
(w = c ln(1 + |V|)) and 1.4826 MAD -> eq. 2 for every voxel in every view (nearest-pixel
depth, |z - D| / D < 0.05) -> outlier rejection (k = 3, sigma floor 0.01) and weights
ln(1 + |V|) / max(mean sigma, floor) -> targets merged per prediction pixel (the `pixel` form).

It is not byte-for-byte the Rust result (its NN query sample and held-out split are drawn with
NumPy's RNG, not geoid's hashes), so d~, the voxel count and the target counts agree closely
rather than exactly; it prints them for that check.

    python consensus_numpy.py GEOMETRY.safetensors PREDICTIONS.safetensors [--out FILE] [--json OUT]

Needs numpy, scipy and safetensors (e.g. a venv in ~/.cache/geoid/np-bench).
"""

import argparse
import json
import os
import time

import numpy as np
from safetensors.numpy import load_file, save_file
from scipy.spatial import cKDTree

TAU_C, ALPHA, N_MIN, HOLDOUT, EPS, K, FLOOR, NN = 0.35, 2.5, 2, 0.2, 0.05, 3.0, 0.01, 50_000
MAD_SCALE = 1.4826
MODALITIES = [("albedo", 3), ("roughness", 1), ("metallic", 1)]


def affine(src, dst):
    """geoid's ViewGrid::affine_to: grid point of `src` -> grid point of `dst` (same image)."""
    ax, ay = dst["scale_x"] / src["scale_x"], dst["scale_y"] / src["scale_y"]
    bx = (0.5 - src["offset_x"]) * ax - 0.5 + dst["offset_x"]
    by = (0.5 - src["offset_y"]) * ay - 0.5 + dst["offset_y"]
    return ax, bx, ay, by


def bilinear(img, u, v):
    """Bilinear read of `img` [H, W, C] at (u, v), border replicated."""
    h, w = img.shape[:2]
    u = np.clip(u, 0, w - 1)
    v = np.clip(v, 0, h - 1)
    x0 = u.astype(np.int64)
    y0 = v.astype(np.int64)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = (u - x0)[:, None].astype(np.float32)
    fy = (v - y0)[:, None].astype(np.float32)
    top = img[y0, x0] + (img[y0, x1] - img[y0, x0]) * fx
    bottom = img[y1, x0] + (img[y1, x1] - img[y1, x0]) * fx
    return top + (bottom - top) * fy


def group_median(group, values, starts, counts):
    """Plain median of `values` per group (groups 0..G-1, `group` sorted ascending)."""
    order = np.lexsort((values, group))
    s = values[order]
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    return 0.5 * (s[lo].astype(np.float64) + s[hi])


def weighted_median(group, values, weights, starts, counts):
    """Smallest value per group whose cumulative weight reaches half the group's weight."""
    order = np.lexsort((weights, values, group))
    v, w = values[order], weights[order].astype(np.float64)
    cum = np.cumsum(w)
    before = np.concatenate([[0.0], cum])[starts]
    total = np.add.reduceat(w, starts)
    reached = cum - np.repeat(before, counts) >= 0.5 * np.repeat(total, counts)
    # First index in each group where the half weight is reached.
    idx = np.flatnonzero(reached)
    first = idx[np.searchsorted(idx, starts)]
    return v[first]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("geometry")
    ap.add_argument("predictions")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the voxels, consensus and targets (safetensors)")
    ap.add_argument("--json")
    a = ap.parse_args()
    seconds = {}
    t = time.perf_counter()

    def lap(name):
        nonlocal t
        now = time.perf_counter()
        seconds[name] = now - t
        t = now

    g = load_file(a.geometry)
    p = load_file(a.predictions)
    from safetensors import safe_open

    with safe_open(a.geometry, "np") as f:
        gviews = json.loads(f.metadata()["views"])
    with safe_open(a.predictions, "np") as f:
        pviews = json.loads(f.metadata()["views"])
    lap("load")

    pts, conf = g["world_points"], g["world_points_conf"]
    s, h, w = conf.shape
    finite = np.isfinite(pts).all(-1) & np.isfinite(conf)
    thr = np.quantile(conf[finite], TAU_C)
    keep = finite & (conf >= thr)
    view, pix = np.nonzero(keep.reshape(s, -1))
    pos = pts.reshape(s, -1, 3)[view, pix]
    c = conf.reshape(s, -1)[view, pix]
    lap("filter")

    rng = np.random.default_rng(a.seed)
    q = rng.choice(len(pos), size=min(NN, len(pos)), replace=False)
    tree = cKDTree(pos)
    dist, _ = tree.query(pos[q], k=2, workers=-1)
    d_nn = float(np.median(dist[:, 1]))
    delta = ALPHA * d_nn
    lap("voxel_size")

    # One int64 key per point (21 bits per axis), so that grouping is a 1-D unique.
    key = np.floor(pos / delta).astype(np.int64) + (1 << 20)
    packed = (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]
    # Grouping by a sort (NumPy 2's hash-based unique with inverse is several times slower).
    by_key = np.argsort(packed)
    sk = packed[by_key]
    first = np.concatenate([[True], sk[1:] != sk[:-1]])
    upacked = sk[first]
    inv = np.empty(len(packed), np.int64)
    inv[by_key] = np.cumsum(first) - 1
    uniq = np.stack([upacked >> 42, (upacked >> 21) & 0x1FFFFF, upacked & 0x1FFFFF], 1) - (1 << 20)
    vk = np.sort(inv * s + view)
    pairs = vk[np.concatenate([[True], vk[1:] != vk[:-1]])]
    n_views_all = np.bincount(pairs // s, minlength=len(uniq))
    good = n_views_all >= N_MIN
    remap = np.full(len(uniq), -1, np.int64)
    remap[good] = np.arange(good.sum())
    vox = remap[inv]
    m = vox >= 0
    obs_vox, obs_view, obs_pix, obs_c = vox[m], view[m], pix[m], c[m]
    index = uniq[good]
    n_views = n_views_all[good]
    nv = len(index)
    heldout = np.zeros(nv, bool)
    heldout[rng.choice(nv, size=int(round(HOLDOUT * nv)), replace=False)] = True
    order = np.argsort(obs_vox, kind="stable")
    obs_vox, obs_view, obs_pix, obs_c = (x[order] for x in (obs_vox, obs_view, obs_pix, obs_c))
    counts = np.bincount(obs_vox, minlength=nv)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    lap("voxels")

    # Samples of every modality at every observation, mapped geometry grid -> prediction grid.
    gx, gy = (obs_pix % w).astype(np.float64), (obs_pix // w).astype(np.float64)
    stacked = np.concatenate(
        [p[name].reshape(s, p[name].shape[1], p[name].shape[2], ch) for name, ch in MODALITIES],
        axis=-1,
    )
    samples = np.empty((len(obs_vox), 5), np.float32)
    for i in range(s):
        sel = obs_view == i
        ax, bx, ay, by = affine(gviews[i], pviews[i])
        samples[sel] = bilinear(stacked[i], gx[sel] * ax + bx, gy[sel] * ay + by)
    wt = (obs_c * np.log1p(n_views[obs_vox])).astype(np.float32)
    cons = np.empty((nv, 5), np.float32)
    sigma = np.empty((nv, 5), np.float32)
    for ch in range(5):
        y = samples[:, ch]
        cons[:, ch] = weighted_median(obs_vox, y, wt, starts, counts)
        dev = np.abs(y - cons[obs_vox, ch])
        sigma[:, ch] = MAD_SCALE * group_median(obs_vox, dev, starts, counts)
    lap("consensus")

    centre = (index + 0.5) * delta
    slots = [(0, 3), (3, 1), (4, 1)]
    band = K * np.maximum(sigma, FLOOR)
    tw = [np.log1p(n_views) / np.maximum(sigma[:, a : a + n].mean(1), FLOOR) for a, n in slots]
    totals = {name: 0 for name, _ in MODALITIES}
    outliers = {name: 0 for name, _ in MODALITIES}
    voxel_targets = {name: 0 for name, _ in MODALITIES}
    visible_pairs = 0
    targets = {}
    depth = g["depth"].reshape(s, h, w)
    for i in range(s):
        e = g["extrinsic"][i].astype(np.float64)
        kk = g["intrinsic"][i].astype(np.float64)
        cam = centre @ e[:, :3].T + e[:, 3]
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (kk[0, 0] * cam[:, 0] + kk[0, 1] * cam[:, 1]) / z + kk[0, 2]
            v = (kk[1, 1] * cam[:, 1]) / z + kk[1, 2]
        ru, rv = np.rint(u), np.rint(v)
        inb = (z > 0) & (ru >= 0) & (ru < w) & (rv >= 0) & (rv < h)
        idx = np.flatnonzero(inb)
        d = depth[i, rv[idx].astype(np.int64), ru[idx].astype(np.int64)].astype(np.float64)
        ok = np.isfinite(d) & (d > 0) & (np.abs(z[idx] - d) < EPS * d)
        vis = idx[ok]
        visible_pairs += len(vis)
        vis = vis[~heldout[vis]]
        ax, bx, ay, by = affine(gviews[i], pviews[i])
        pu, pv = u[vis] * ax + bx, v[vis] * ay + by
        ph, pw = stacked.shape[1:3]
        px = np.rint(pv).astype(np.int64) * pw + np.rint(pu).astype(np.int64)
        y = bilinear(stacked[i], pu, pv)
        out = ~(np.abs(y - cons[vis]) <= band[vis])
        for (name, _), (a0, n), wk in zip(MODALITIES, slots, tw):
            bad = out[:, a0 : a0 + n].any(1)
            outliers[name] += int(bad.sum())
            good_ = ~bad
            voxel_targets[name] += int(good_.sum())
            at, wv = px[good_], wk[vis][good_]
            wsum = np.bincount(at, weights=wv, minlength=pw * ph)
            hit = np.flatnonzero(wsum > 0)
            value = np.stack(
                [
                    np.bincount(at, weights=wv * cons[vis[good_], a0 + cc], minlength=pw * ph)[hit]
                    / wsum[hit]
                    for cc in range(n)
                ],
                axis=1,
            )
            count = np.bincount(at, minlength=pw * ph)[hit]
            targets[f"{name}_{i}_pixel"] = hit.astype(np.uint32)
            targets[f"{name}_{i}_value"] = value.astype(np.float32)
            targets[f"{name}_{i}_weight"] = wsum[hit].astype(np.float32)
            targets[f"{name}_{i}_voxels"] = count.astype(np.uint32)
            totals[name] += len(hit)
    lap("visibility_targets")

    if a.out:
        targets["voxel_index"] = index.astype(np.int32)
        targets["voxel_heldout"] = heldout.astype(np.uint8)
        for (name, _), (a0, n) in zip(MODALITIES, slots):
            targets[f"{name}_consensus"] = np.ascontiguousarray(cons[:, a0 : a0 + n])
            targets[f"{name}_sigma"] = np.ascontiguousarray(sigma[:, a0 : a0 + n])
        save_file(targets, a.out)
        os.fsync(os.open(a.out, os.O_RDONLY))
    lap("write")

    summary = {
        "points_kept": int(len(pos)),
        "median_nn_distance": d_nn,
        "voxel_size": delta,
        "voxels": int(nv),
        "visible_pairs": int(visible_pairs),
        "targets": {
            k: {"total": totals[k], "voxel_targets": voxel_targets[k], "outliers": outliers[k]}
            for k in totals
        },
        "seconds": seconds,
        "total_seconds": sum(seconds.values()),
    }
    print(json.dumps(summary, indent=1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
