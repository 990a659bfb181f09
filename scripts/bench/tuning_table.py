"""Tabulates the tuning runs of scripts/tune-pixel.sh (or any folder of
`<variant>/<scene>/consistency.json`) against the goal of issue 23: in every row (scene x
geometry x V), held-out MAD of albedo and roughness at least 20 % below the unguided input,
albedo PSNR no more than 0.1 dB and roughness RMSE no more than 0.005 worse.

    python3 scripts/bench/tuning_table.py docs/bench/pixel/tuning > docs/bench/pixel/tuning.md
    python3 scripts/bench/tuning_table.py --full docs/bench/pixel/{tabletop,room,courtyard}
"""

import json
import os
import sys

MAD_CUT = -0.20
PSNR_SLACK = -0.1
RMSE_SLACK = 0.005


def rows_of(path):
    """(scene, geometry, V) -> the modality rows of one consistency.json."""
    r = json.load(open(path))
    scene = os.path.basename(os.path.normpath(r["scene"]))
    out = {}
    for row in r["rows"]:
        out.setdefault((scene, row["geometry"], row["views"]), {})[row["modality"]] = row
    return out


def figures(rows):
    """The four goal figures and metallic RMSE change of one (scene, geometry, V)."""
    def change(m, a, b):
        return rows[m][b]["mean"] / rows[m][a]["mean"] - 1.0

    def delta(m, a, b):
        return rows[m][b]["mean"] - rows[m][a]["mean"]

    return {
        "albedo_mad": change("albedo", "input_mad", "guided_mad"),
        "roughness_mad": change("roughness", "input_mad", "guided_mad"),
        "albedo_psnr": delta("albedo", "input_quality", "guided_quality"),
        "roughness_rmse": delta("roughness", "input_quality", "guided_quality"),
        "metallic_rmse": delta("metallic", "input_quality", "guided_quality"),
    }


def passes(f):
    return (
        f["albedo_mad"] <= MAD_CUT
        and f["roughness_mad"] <= MAD_CUT
        and f["albedo_psnr"] >= PSNR_SLACK
        and f["roughness_rmse"] <= RMSE_SLACK
    )


def main(root):
    variants = {}
    for name in sorted(os.listdir(root)):
        d = os.path.join(root, name)
        if not os.path.isdir(d):
            continue
        rows = {}
        for scene in sorted(os.listdir(d)):
            p = os.path.join(d, scene, "consistency.json")
            if os.path.exists(p):
                rows.update(rows_of(p))
        if rows:
            variants[name] = {k: figures(v) for k, v in sorted(rows.items())}
    print("Tuning of the pixel model's guidance on the validation scenes (mean over subsets; change of")
    print("guided against unguided; goal per row: both MADs <= -20 %, albedo PSNR >= -0.1 dB, roughness")
    print("RMSE <= +0.005). Summary over rows: mean MAD change, worst PSNR / RMSE change, rows that pass.")
    print()
    print("| variant | albedo MAD | roughness MAD | albedo PSNR (worst) | roughness RMSE (worst) | metallic RMSE (mean) | rows passing |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, rows in variants.items():
        fs = list(rows.values())
        mean = lambda k: sum(f[k] for f in fs) / len(fs)  # noqa: E731
        print(
            f"| {name} | {100 * mean('albedo_mad'):+.1f} % | {100 * mean('roughness_mad'):+.1f} % "
            f"| {mean('albedo_psnr'):+.2f} ({min(f['albedo_psnr'] for f in fs):+.2f}) dB "
            f"| {mean('roughness_rmse'):+.4f} ({max(f['roughness_rmse'] for f in fs):+.4f}) "
            f"| {mean('metallic_rmse'):+.4f} | {sum(passes(f) for f in fs)} / {len(fs)} |"
        )
    for name, rows in variants.items():
        print()
        print(f"`{name}`:")
        print()
        print("| scene | geometry | V | albedo MAD | roughness MAD | albedo PSNR | roughness RMSE | metallic RMSE | pass |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---|")
        for (scene, geometry, v), f in rows.items():
            print(
                f"| {scene} | {geometry} | {v} | {100 * f['albedo_mad']:+.1f} % | {100 * f['roughness_mad']:+.1f} % "
                f"| {f['albedo_psnr']:+.2f} | {f['roughness_rmse']:+.4f} | {f['metallic_rmse']:+.4f} "
                f"| {'yes' if passes(f) else 'no'} |"
            )


def full(dirs):
    """The benchmark's table for scene folders of consistency.json: absolute figures, unguided
    -> guided, the input with the consensus written at its targets (what a guided pass that met
    every target would score), and whether the row meets the goal."""
    print("| scene | geometry | V | albedo MAD in → guided | roughness MAD in → guided | metallic MAD in → guided "
          "| albedo PSNR in → guided | albedo PSNR written | roughness RMSE in → guided | roughness RMSE written "
          "| metallic RMSE in → guided | goal |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    met = total = 0
    for d in dirs:
        for (scene, geometry, v), rows in sorted(rows_of(os.path.join(d, "consistency.json")).items(),
                                                 key=lambda kv: (kv[0][0], kv[0][1] != "true", kv[0][2])):
            def pair(m, a, b, digits):
                return f"{rows[m][a]['mean']:.{digits}f} → {rows[m][b]['mean']:.{digits}f}"
            cells = [pair(m, "input_mad", "guided_mad", 4) for m in ("albedo", "roughness", "metallic")]
            def written(m, digits):
                # The input with the consensus written at its targets (reports before 2026-12-24
                # do not have it).
                w = rows[m].get("written_quality")
                return f"{w['mean']:.{digits}f}" if w else "-"
            cells += [pair("albedo", "input_quality", "guided_quality", 2), written("albedo", 2)]
            cells += [pair("roughness", "input_quality", "guided_quality", 4), written("roughness", 4)]
            cells.append(pair("metallic", "input_quality", "guided_quality", 4))
            ok = passes(figures(rows))
            met += ok
            total += 1
            print(f"| {scene} | {geometry} | {v} | " + " | ".join(cells) + f" | {'yes' if ok else 'no'} |")
    print()
    print(f"Rows meeting the goal: {met} / {total}.")


if __name__ == "__main__":
    if sys.argv[1] == "--full":
        full(sys.argv[2:])
    else:
        main(sys.argv[1])
