#!/usr/bin/env python3
"""Where CI's time goes: runs `.ci/run` with every command of its scripts traced with a
timestamp, then prints the commands that took longer than a threshold as a Markdown table.

    python3 scripts/bench/ci_steps.py --run /tmp/ci.log      # run CI here, then the table
    python3 scripts/bench/ci_steps.py /tmp/ci.log            # the table of an earlier log

Run it in a fresh clone (`git clone . /tmp/c && cd /tmp/c`) with `CI=true` for a fresh
machine's figures; caches under ~/.cache/geoid (the torch, maturin and Ray environments) are
reused when present, so say which. A command's time is until the next traced command starts,
so a script's own line shows ~0 s and its commands carry the time.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

# Bash ignores PS4 from the environment when run as root, so the tracer sets it itself; only
# the repository's scripts are traced (not the pyenv shims and other scripts they run).
TRACER = r"""case "$0" in .ci/run|scripts/*) PS4='+ $(date +%s) ${BASH_SOURCE##*/}:${LINENO}: '; set -x ;; esac
"""

LINE = re.compile(r"^\++ (\d+) ([^:]+):(\d+): (.*)$")


def run_ci(log: Path) -> int:
    with tempfile.NamedTemporaryFile("w", suffix=".sh", delete=False) as f:
        f.write(TRACER)
    env = dict(os.environ, BASH_ENV=f.name)
    with open(log, "w") as out:
        rc = subprocess.call(["bash", ".ci/run"], stdout=out, stderr=subprocess.STDOUT, env=env)
    os.unlink(f.name)
    return rc


def steps(log: Path):
    """(seconds, script:line, command) of every traced command, and the whole span."""
    traced = []
    for text in log.read_text(errors="replace").splitlines():
        m = LINE.match(text)
        if m:
            traced.append((int(m.group(1)), f"{m.group(2)}:{m.group(3)}", m.group(4)))
    if not traced:
        sys.exit(f"{log}: no traced commands (was it written by --run?)")
    rows = [(b[0] - a[0], a[1], a[2]) for a, b in zip(traced, traced[1:])]
    return rows, traced[-1][0] - traced[0][0]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", type=Path, help="the traced log (written first with --run)")
    ap.add_argument("--run", action="store_true", help="run .ci/run here and write the log first")
    ap.add_argument("--min", type=int, default=10, help="leave out commands under this many seconds")
    args = ap.parse_args()
    if args.run and run_ci(args.log) != 0:
        print(f"CI failed: see {args.log}", file=sys.stderr)
    rows, total = steps(args.log)
    print("| s | where | command |\n|---:|---|---|")
    for s, where, cmd in rows:
        if s >= args.min:
            cmd = cmd if len(cmd) <= 100 else cmd[:97] + "..."
            print(f"| {s} | {where} | `{cmd.replace('|', '/')}` |")
    print(f"| **{total}** | | total ({total / 60:.1f} min) |")


if __name__ == "__main__":
    main()
