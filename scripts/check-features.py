#!/usr/bin/env python3
"""Fails when a dependency is built with other features by the engine-free build than by the
workspace build with libtorch: cargo would then compile it, and every crate above it, twice in
every CI run and in every developer's `bash scripts/test.sh`. The fix is to name the missing
features in crates/geoid-workspace-hack/Cargo.toml ([dependencies] for crates compiled for
the target, [build-dependencies] for those of build scripts and proc macros).

    python3 scripts/check-features.py

The two builds are those of scripts/test.sh (its steps 1 and 2), whose package selections
scripts/selections.sh defines for every script of CI (clippy's check builds are apart). Reads
`cargo tree` only (no compilation).
"""

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

SELECTIONS = Path(__file__).with_name("selections.sh")


def selection(name):
    """The cargo arguments of a package selection of scripts/selections.sh, as bash reads it."""
    out = subprocess.run(
        ["bash", "-c", f'source "$1"; printf "%s\\n" "${{{name}[@]}}"', "-", str(SELECTIONS)],
        check=True, capture_output=True, text=True,
    ).stdout
    args = [a for a in out.splitlines() if a]
    if not args:
        sys.exit(f"check-features: {SELECTIONS} defines no {name}")
    return args


def feature_sets(selection):
    """Per dependency ("name vX.Y.Z"), the feature sets it is built with (one for the target,
    one for the host where it is a build dependency too and the two differ)."""
    out = subprocess.run(
        ["cargo", "tree", *selection, "-e", "normal,build,dev", "--prefix", "none",
         "-f", "{p}|{f}"],
        check=True, capture_output=True, text=True,
    ).stdout
    sets = defaultdict(set)
    for line in out.splitlines():
        if "|" not in line:
            continue
        package, features = line.split("|", 1)
        if "(/" in package:  # a workspace member: their features are the builds' choice
            continue
        name = " ".join(package.split()[:2])
        features = features.replace(" (*)", "").replace(" (proc-macro)", "").strip()
        sets[name].add(frozenset(f for f in features.split(",") if f))
    return sets


def main():
    free = feature_sets(selection("ENGINE_FREE"))
    full = feature_sets(selection("WITH_LIBTORCH"))
    bad = []
    for name in sorted(set(free) & set(full)):
        for features in free[name] - full[name]:
            wider = [f - features for f in full[name] if f >= features]
            if wider:
                bad.append(f"{name}: the libtorch build adds {', '.join(sorted(min(wider, key=len)))}")
            else:
                bad.append(f"{name}: built with [{', '.join(sorted(features))}] without libtorch, "
                           f"[{'; '.join(', '.join(sorted(f)) for f in full[name])}] with it")
    if bad:
        print("these dependencies would be compiled twice (once per build):", file=sys.stderr)
        for line in bad:
            print(f"  {line}", file=sys.stderr)
        print("add the features to crates/geoid-workspace-hack/Cargo.toml", file=sys.stderr)
        sys.exit(1)
    print(f"check-features: {len(set(free) & set(full))} shared dependencies, same features in both builds")


if __name__ == "__main__":
    main()
