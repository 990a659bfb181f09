"""Geo-ID past one machine: the stages of ``geoid run`` for one scene or many as Ray tasks.

One scene is the graph ``geometry -> unguided shards -> consensus -> guided shards ->
evaluation``: every node runs the ``geoid`` command (``geoid run ... --only STAGE [--shard
K/N]``) in a Ray task, into one output folder per scene that every node of the cluster sees
(a shared file system). The per-view passes are split into shards, each a task that asks Ray
for a GPU when the device is ``cuda``; the geometry, the consensus and the evaluation are one
task each. Scenes are independent graphs submitted together, so they run concurrently as far
as the cluster's resources allow.

A task that fails because its worker died (a killed process, a lost node) is retried by Ray
(``max_retries``). A retry does no harm: every view folder is written whole or not at all and
records what it was made from, so a retried shard computes only its missing views, and stages
already done are skipped through the run's manifest (``OUT/manifest.json``). A sharded run
gives the same bytes as ``geoid run`` in one process, since each view's noise is seeded by its
name - with the same libtorch thread count on a CPU, whose kernels round differently with
more threads: every task runs ``geoid`` with ``OMP_NUM_THREADS`` set to its CPUs
(``cpus_per_task``, default 1), so ``OMP_NUM_THREADS=1 geoid run ...`` is its single-process
equal.

Ray is an optional dependency (``pip install geoid[ray]``), imported only when a graph runs.
The ``geoid`` command is ``GEOID`` from the environment, else the ``geoid`` on the PATH (the
model commands need the full build with ``geoid-torch`` beside it).

From the command line::

    python -m geoid.distributed SCENE... --out ROOT --shards 3 -- --model pixel --device cpu

where a SCENE is a folder of photos or a folder holding ``images/`` (and, when present,
``geometry.safetensors``, used instead of VGGT); arguments after ``--`` go to every ``geoid
run``. Progress goes to stderr, and a JSON summary per scene to stdout.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

__all__ = ["Scene", "geoid_command", "run_scenes", "scene_tasks", "main"]

#: The stages of ``geoid run``, in order; the per-view ones are split into shards.
STAGES = ("geometry", "unguided", "consensus", "guided", "evaluation")
PER_VIEW = ("unguided", "guided")


@dataclass
class Scene:
    """One scene: its photos, where its outputs go, and optionally its geometry file."""

    images: str
    out: str
    geometry: Optional[str] = None
    name: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            self.name = Path(self.out).name

    @classmethod
    def from_folder(cls, folder: str, out_root: str) -> "Scene":
        """A folder of photos, or a folder with ``images/`` and maybe
        ``geometry.safetensors``; outputs into ``out_root/<folder name>``."""
        d = Path(folder)
        if not d.is_dir():
            raise FileNotFoundError(f"{folder}: no such scene folder")
        images = d / "images" if (d / "images").is_dir() else d
        geometry = d / "geometry.safetensors"
        name = d.resolve().name
        return cls(
            images=str(images),
            out=str(Path(out_root) / name),
            geometry=str(geometry) if geometry.is_file() else None,
            name=name,
        )


def geoid_command(binary: Optional[str] = None) -> str:
    """The ``geoid`` executable: ``binary``, else ``GEOID``, else ``geoid`` on the PATH."""
    exe = binary or os.environ.get("GEOID") or shutil.which("geoid")
    if not exe:
        raise FileNotFoundError(
            "no geoid command: put the full geoid build on the PATH or name it with GEOID=/path/to/geoid"
        )
    return str(exe)


def _die_with_parent() -> None:
    """In the child: be killed when the Ray worker that started it dies, so that a killed
    worker leaves no ``geoid`` behind holding the output folder's lock."""
    try:
        import ctypes
        import signal

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def run_stage(geoid: str, args: Sequence[str], threads: int, *after: Any) -> Dict[str, Any]:
    """Runs ``geoid`` with ``args`` on ``threads`` libtorch threads (the body of every task;
    ``after`` only orders it after the tasks whose results it is given). Returns the seconds
    and the command; a failed command raises ``RuntimeError`` with the end of its error
    output."""
    del after
    t = time.monotonic()
    kwargs: Dict[str, Any] = {"env": {**os.environ, "OMP_NUM_THREADS": str(threads)}}
    if sys.platform.startswith("linux"):
        kwargs["preexec_fn"] = _die_with_parent
    proc = subprocess.run(
        [geoid, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs
    )
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise RuntimeError(f"geoid {' '.join(args)} exited with {proc.returncode}:\n{tail}")
    return {"seconds": time.monotonic() - t, "args": list(args), "stdout": proc.stdout}


@dataclass
class _Node:
    scene: Scene
    label: str
    ref: Any


@dataclass
class _Graph:
    scene: Scene
    nodes: List[_Node] = field(default_factory=list)


def _run_args(scene: Scene, device: str, run_args: Sequence[str]) -> List[str]:
    args = ["-q", "run", scene.images, "--out", scene.out, "--device", device]
    if scene.geometry:
        args += ["--geometry", scene.geometry]
    return args + list(run_args)


def scene_tasks(
    ray: Any,
    scene: Scene,
    *,
    shards: int,
    geoid: str,
    device: str = "cpu",
    run_args: Sequence[str] = (),
    max_retries: int = 3,
    cpus_per_task: int = 1,
) -> _Graph:
    """Submits one scene's graph to Ray and returns its nodes (labels and object refs)."""
    if shards < 1:
        raise ValueError(f"shards={shards}: give at least one shard")
    if cpus_per_task < 1:
        raise ValueError(f"cpus_per_task={cpus_per_task}: give at least one CPU")
    gpu = 1 if device.startswith("cuda") else 0
    task = ray.remote(run_stage)
    gpu_task = task.options(num_cpus=cpus_per_task, num_gpus=gpu, max_retries=max_retries)
    cpu_task = task.options(num_cpus=cpus_per_task, max_retries=max_retries)
    base = _run_args(scene, device, run_args)
    Path(scene.out).mkdir(parents=True, exist_ok=True)
    graph = _Graph(scene)
    before: List[Any] = []
    for stage in STAGES:
        only = base + ["--only", stage]
        if stage in PER_VIEW:
            refs = []
            for k in range(1, shards + 1):
                shard = only + ["--shard", f"{k}/{shards}"]
                ref = gpu_task.remote(geoid, shard, cpus_per_task, *before)
                graph.nodes.append(_Node(scene, f"{stage} {k}/{shards}", ref))
                refs.append(ref)
            before = refs
        else:
            pick = gpu_task if stage == "geometry" else cpu_task
            ref = pick.remote(geoid, only, cpus_per_task, *before)
            graph.nodes.append(_Node(scene, stage, ref))
            before = [ref]
    return graph


def _summary(scene: Scene, seconds: Dict[str, float], error: Optional[str], wall: float) -> Dict[str, Any]:
    out: Dict[str, Any] = {
        "scene": scene.name,
        "out": scene.out,
        "ok": error is None,
        "error": error,
        "wall_seconds": round(wall, 3),
        "task_seconds": {k: round(v, 3) for k, v in seconds.items()},
    }
    path = Path(scene.out) / "summary.json"
    if error is None and path.is_file():
        s = json.loads(path.read_text())
        out["views"] = len(s.get("views", []))
        out["consistency"] = s.get("consistency")
    return out


def run_scenes(
    scenes: Sequence[Scene],
    *,
    shards: int,
    geoid: Optional[str] = None,
    device: str = "cpu",
    run_args: Sequence[str] = (),
    max_retries: int = 3,
    cpus_per_task: int = 1,
    address: Optional[str] = None,
    num_cpus: Optional[int] = None,
    progress=None,
) -> List[Dict[str, Any]]:
    """Runs every scene's graph on a Ray cluster (``address``; none: the one in RAY_ADDRESS
    or a new local one of ``num_cpus``) and returns a summary per scene: whether it finished,
    the first error, the seconds of every task and the scene's consistency table."""
    try:
        # Typed as Any: Ray is optional, and its stubs are not what this module is checked against.
        ray: Any = importlib.import_module("ray")
    except ImportError as e:
        raise ImportError("geoid.distributed needs Ray: pip install 'geoid[ray]'") from e
    exe = geoid_command(geoid)
    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    if not ray.is_initialized():
        ray.init(address=address, num_cpus=num_cpus, log_to_driver=False)
    t0 = time.monotonic()
    graphs = [
        scene_tasks(
            ray,
            s,
            shards=shards,
            geoid=exe,
            device=device,
            run_args=run_args,
            max_retries=max_retries,
            cpus_per_task=cpus_per_task,
        )
        for s in scenes
    ]
    pending = {n.ref: n for g in graphs for n in g.nodes}
    seconds: Dict[str, Dict[str, float]] = {s.name: {} for s in scenes}
    errors: Dict[str, Optional[str]] = {s.name: None for s in scenes}
    finished: Dict[str, float] = {}
    counts = {g.scene.name: len(g.nodes) for g in graphs}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        node = pending.pop(ready[0])
        name = node.scene.name
        try:
            r = ray.get(ready[0])
            seconds[name][node.label] = r["seconds"]
            done = len(seconds[name])
            say(f"[{name}] {node.label} done in {r['seconds']:.1f} s ({done}/{counts[name]})")
        except Exception as e:  # a failed task fails every task after it, once per scene here
            if errors[name] is None:
                errors[name] = f"{node.label}: {getattr(e, 'cause', None) or e}"
                say(f"[{name}] failed at {node.label}")
        if all(n.scene.name != name for n in pending.values()):
            finished[name] = time.monotonic() - t0
    return [_summary(s, seconds[s.name], errors[s.name], finished.get(s.name, 0.0)) for s in scenes]


def main(argv: Optional[Sequence[str]] = None) -> int:
    """The command line (see the module's docs)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    run_args: List[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, run_args = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(
        prog="python -m geoid.distributed",
        description="Run geoid on scenes over a Ray cluster: geometry, unguided shards, consensus, guided shards, evaluation.",
        epilog="Arguments after -- go to every `geoid run` (e.g. -- --model pixel --steps 4).",
    )
    p.add_argument("scenes", nargs="+", metavar="SCENE", help="folder of photos, or a folder with images/ (and geometry.safetensors)")
    p.add_argument("--out", required=True, metavar="ROOT", help="outputs go to ROOT/<scene folder name>, on a file system every node sees")
    p.add_argument("--shards", type=int, default=1, metavar="N", help="shards of each per-view pass")
    p.add_argument("--device", default="cpu", help="cpu or cuda (each shard task then asks Ray for one GPU)")
    p.add_argument("--geoid", default=None, metavar="EXE", help="the geoid command (default: GEOID, else geoid on the PATH)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else a new local cluster)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a new local cluster")
    p.add_argument("--max-retries", type=int, default=3, help="retries of a task whose worker died")
    p.add_argument("--cpus-per-task", type=int, default=1, metavar="C", help="CPUs (and libtorch threads) of every task")
    a = p.parse_args(argv)
    if a.shards < 1:
        p.error(f"--shards {a.shards}: give at least one shard")
    try:
        scenes = [Scene.from_folder(s, a.out) for s in a.scenes]
        names = [s.name for s in scenes]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            p.error(f"scenes {dup} share a folder name, so their outputs would share ROOT/<name>")
        summaries = run_scenes(
            scenes,
            shards=a.shards,
            geoid=a.geoid,
            device=a.device,
            run_args=run_args,
            max_retries=a.max_retries,
            cpus_per_task=a.cpus_per_task,
            address=a.address,
            num_cpus=a.num_cpus,
        )
    except (FileNotFoundError, ImportError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(summaries, indent=2))
    return 0 if all(s["ok"] for s in summaries) else 1


if __name__ == "__main__":
    sys.exit(main())
