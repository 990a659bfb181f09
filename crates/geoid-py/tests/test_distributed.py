"""geoid.distributed on a real local Ray cluster (2 CPUs) with the embedded pixel model: a
6-view scene over 3 shards equals one `geoid run` (on one libtorch thread, as each task runs)
byte for byte, so does a run whose worker is killed mid-shard (Ray retries it), and two scenes
run at once.

Needs Ray and the full geoid build (GEOID=/path/to/geoid with geoid-torch beside it); skipped
otherwise. `scripts/test-ray.sh` sets both up and runs this file.
"""

import json
import os
import stat
import subprocess
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
from geoid import distributed  # noqa: E402

GEOID = os.environ.get("GEOID")
if not GEOID or not Path(GEOID).with_name("geoid-torch").is_file():
    pytest.skip("GEOID does not name a full geoid build (geoid-torch beside it)", allow_module_level=True)

RUN_ARGS = ["--model", "pixel", "--steps", "2"]
# Files whose bytes must match; summaries, the manifest and the report hold timings (the
# consensus file is compared without its own).
SKIP = {"summary.json", "manifest.json", "report.html", "consensus.json", ".geoid-run.lock"}


def geoid(*args: str) -> str:
    # One libtorch thread, as every task of the driver runs (cpus_per_task=1): CPU kernels
    # round differently with other thread counts.
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.run([GEOID, *args], capture_output=True, text=True, env=env)
    assert p.returncode == 0, f"geoid {args}: {p.stderr}"
    return p.stdout


def make_scene(root: Path, name: str, views: int, seed: int) -> Path:
    d = root / name
    geoid(
        "synth", "--out", str(d), "--views", str(views), "--seed", str(seed),
        "--width", "24", "--height", "18", "--pred-width", "48", "--pred-height", "36", "--photos",
    )
    return d


def reference(scene: Path, out: Path) -> Path:
    geoid(
        "-q", "run", str(scene / "images"), "--out", str(out), "--device", "cpu",
        "--geometry", str(scene / "geometry.safetensors"), *RUN_ARGS,
    )
    return out


def tree(d: Path) -> dict:
    return {
        str(p.relative_to(d)): p.read_bytes()
        for p in sorted(d.rglob("*"))
        if p.is_file() and p.name not in SKIP and not p.name.startswith("report")
    }


def without_timings(data: bytes) -> tuple:
    """A safetensors file as its header less the consensus summary (which holds timings) and
    its data bytes."""
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])
    assert "seconds" in header["__metadata__"].pop("summary")
    return header, data[8 + n :]


def assert_identical(a: Path, b: Path) -> int:
    ta, tb = tree(a), tree(b)
    assert sorted(ta) == sorted(tb)
    c = "consensus.safetensors"
    assert without_timings(ta.pop(c)) == without_timings(tb.pop(c))
    differ = [k for k in ta if ta[k] != tb[k]]
    assert not differ, f"differ: {differ}"
    assert any(k.startswith("guided/") and k.endswith("albedo.exr") for k in ta)
    return sum(len(v) for v in ta.values())


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    six = make_scene(root, "six", 6, 0)
    four = make_scene(root, "four", 4, 1)
    refs = tmp_path_factory.mktemp("reference")
    return {"six": (six, reference(six, refs / "six")), "four": (four, reference(four, refs / "four"))}


def test_six_views_over_three_shards_equal_one_run(cluster, scenes, tmp_path):
    scene, ref = scenes["six"]
    lines = []
    [s] = distributed.run_scenes(
        [distributed.Scene.from_folder(str(scene), str(tmp_path))],
        shards=3, geoid=GEOID, run_args=RUN_ARGS, progress=lines.append,
    )
    assert s["ok"], s
    assert s["views"] == 6
    assert sorted(s["task_seconds"]) == sorted(
        ["geometry", "consensus", "evaluation"]
        + [f"{p} {k}/3" for p in ("unguided", "guided") for k in (1, 2, 3)]
    )
    assert lines[-1].startswith("[six] evaluation done") and "(9/9)" in lines[-1]
    size = assert_identical(ref, tmp_path / "six")
    assert size > 6 * 48 * 36 * 4 * 5  # two passes of EXRs at least
    expected = json.loads((ref / "summary.json").read_text())["consistency"]
    assert s["consistency"] == expected


def killing_wrapper(tmp_path: Path) -> Path:
    """A geoid that, the first time it runs unguided shard 2/3 (views img_002 and img_003),
    starts the real geoid, waits until that has written img_002, then kills it and the Ray
    worker that started it."""
    log = tmp_path / "calls.log"
    w = tmp_path / "geoid-killing"
    w.write_text(f"""#!/bin/sh
echo "$*" >> {log}
case "$*" in
  *"--only unguided --shard 2/3"*)
    if [ ! -e {tmp_path}/killed ]; then
      touch {tmp_path}/killed
      {GEOID} "$@" &
      child=$!
      out=$(echo "$*" | sed 's/.*--out \\([^ ]*\\).*/\\1/')
      for i in $(seq 1 600); do
        [ -e "$out/unguided/img_002/view.json" ] && break
        sleep 0.02
      done
      kill -9 $child
      touch {tmp_path}/killed-at
      kill -9 $PPID
      exit 1
    fi;;
esac
exec {GEOID} "$@"
""")
    w.chmod(w.stat().st_mode | stat.S_IEXEC)
    return w


def test_a_worker_killed_mid_shard_is_retried_and_changes_nothing(cluster, scenes, tmp_path):
    scene, ref = scenes["six"]
    wrapper = killing_wrapper(tmp_path)
    out = tmp_path / "out"
    [s] = distributed.run_scenes(
        [distributed.Scene.from_folder(str(scene), str(out))],
        shards=3, geoid=str(wrapper), run_args=RUN_ARGS, max_retries=2, progress=lambda _: None,
    )
    assert s["ok"], s
    calls = (tmp_path / "calls.log").read_text().splitlines()
    assert sum("--only unguided --shard 2/3" in c for c in calls) == 2, calls
    # Killed after the shard's first view: the retry kept it and made the rest.
    killed_at = (tmp_path / "killed-at").stat().st_mtime_ns
    assert (out / "six/unguided/img_002/view.json").stat().st_mtime_ns < killed_at
    assert_identical(ref, out / "six")


def test_two_scenes_at_once(cluster, scenes, tmp_path):
    summaries = distributed.run_scenes(
        [distributed.Scene.from_folder(str(scenes[n][0]), str(tmp_path)) for n in ("six", "four")],
        shards=2, geoid=GEOID, run_args=RUN_ARGS, progress=lambda _: None,
    )
    assert [(s["scene"], s["ok"], s["views"]) for s in summaries] == [("six", True, 6), ("four", True, 4)]
    for n in ("six", "four"):
        assert_identical(scenes[n][1], tmp_path / n)


def test_the_command_line_reports_each_scene(cluster, scenes, tmp_path, capsys):
    code = distributed.main(
        [str(scenes["four"][0]), "--out", str(tmp_path), "--shards", "2", "--geoid", GEOID, "--", *RUN_ARGS]
    )
    assert code == 0
    [s] = json.loads(capsys.readouterr().out)
    assert (s["scene"], s["ok"], s["views"]) == ("four", True, 4)
    assert distributed.main([str(tmp_path / "nope"), "--out", str(tmp_path)]) == 1
