"""The quickstart as a new user meets it: `npcskills train demos/runner.yaml` from a clean
cache (collection included), phase by phase, against the first release's trainer (b2215ab)
run in the same call on the same machine. ``--demo walker`` or ``--demo quadruped`` times
that demo the same way (each side its own tree's demos/<demo>.yaml).

Each side runs in its own subprocess from its own checkout (this tree; a git worktree of
``--baseline`` made under ``--work``, run with it first on ``PYTHONPATH``) with an empty
``XDG_CACHE_HOME``, so each collects its data as a first run does. Measured per run: wall
time, the child's user and system CPU seconds (``resource.getrusage`` of the children), and
the time to each phase's end from train.log ("<phase> done; step a/b, t s" and "loop
iteration i/K"; the first release's train.log holds only its total, since it logged no
phase lines under ``--quiet``). With ``--repeats R`` the two alternate R times and the
medians are reported. ``--set KEY=VALUE`` (repeatable) goes to this tree's training only,
e.g. the stop rules, which are off by default: ``--set loop.settle_iterations=3 --set
extraction.patience=3``. Prints JSON (also written to ``--out``):

    python benchmarks/quickstart.py [--demo runner] [--repeats 1] [--baseline b2215ab]
        [--work /tmp/qs] [--set KEY=VALUE ...]

The goals (issue 26): the runner demo <= 60 s wall on 2 cores, the walker and the quadruped
<= 3 minutes, and a demo's system time within 1.2x the first release's.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
PHASE_LINE = re.compile(r"(\w+) done; step \d+/\d+, (\d+) s")
ITERATION_LINE = re.compile(r"loop iteration (\d+)/(\d+):.*; step \d+/\d+, (\d+) s")
WALL_GOALS = {"runner": 60.0, "walker": 180.0, "quadruped": 180.0}
SYSTEM_GOAL = 1.2


def checkout(commit: str, work: Path) -> Path:
    """A worktree of ``commit`` under ``work`` (made once; reused)."""
    tree = work / f"tree-{commit}"
    if not tree.exists():
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree),
                        commit], check=True, capture_output=True)
    return tree


def train_argv(out: Path, sets: list[str], demo: str = "runner") -> list[str]:
    """The README's demo command, writing to ``out``, with ``sets`` as ``--set`` overrides."""
    argv = [sys.executable, "-m", "npcskills.cli", "train", f"demos/{demo}.yaml",
            "--out", str(out), "--quiet"]
    for pair in sets:
        argv += ["--set", pair]
    return argv


def run_once(tree: Path, work: Path, label: str, sets: list[str],
             demo: str = "runner") -> dict[str, Any]:
    """`npcskills train demos/<demo>.yaml` of ``tree`` from an empty cache."""
    cache = Path(tempfile.mkdtemp(prefix=f"cache-{label}-", dir=work))
    out = work / f"run-{label}-{time.time_ns()}"
    env = {**os.environ, "XDG_CACHE_HOME": str(cache), "PYTHONPATH": str(tree),
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(train_argv(out, sets, demo), cwd=tree, env=env, capture_output=True,
                          text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{label}: train failed ({done.returncode}): {done.stderr[-2000:]}")
    figures = {
        "wall_seconds": round(wall, 2),
        "user_seconds": round(after.ru_utime - before.ru_utime, 2),
        "system_seconds": round(after.ru_stime - before.ru_stime, 2),
        **phases((out / "train.log").read_text()),
    }
    shutil.rmtree(cache, ignore_errors=True)
    return figures


def phases(log: str) -> dict[str, Any]:
    """Seconds from training's start to each phase's end, and the loop's iterations run."""
    ends = {m.group(1): int(m.group(2)) for m in PHASE_LINE.finditer(log)}
    iterations = [int(m.group(1)) for m in ITERATION_LINE.finditer(log)]
    total = re.search(r"completed in ([\d.]+) s", log)
    return {"phase_end_seconds": ends, "loop_iterations": max(iterations, default=0),
            "train_seconds": float(total.group(1)) if total else None}


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    keys = ("wall_seconds", "user_seconds", "system_seconds", "train_seconds")
    out: dict[str, Any] = {k: statistics.median(r[k] for r in runs if r[k] is not None)
                           for k in keys}
    out["runs"] = runs
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", choices=sorted(WALL_GOALS), default="runner")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--baseline", default="b2215ab", help="the first release's commit")
    parser.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "quickstart")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for this tree's training only")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    old_tree = checkout(args.baseline, args.work)
    runs: dict[str, list[dict[str, Any]]] = {"now": [], "first_release": []}
    for i in range(args.repeats):  # alternating, so a change of machine load hits both
        order = [("now", REPO), ("first_release", old_tree)]
        for label, tree in order if i % 2 == 0 else order[::-1]:
            runs[label].append(run_once(tree, args.work, label,
                                        args.sets if label == "now" else [], args.demo))
            print(f"{label}: {runs[label][-1]}", file=sys.stderr, flush=True)
    now, old = median_of(runs["now"]), median_of(runs["first_release"])
    result = {
        "demo": args.demo, "now": now, "now_sets": args.sets, "first_release": old,
        "baseline_commit": args.baseline,
        "cpu_count": os.cpu_count(),
        "ratio_wall": round(now["wall_seconds"] / old["wall_seconds"], 3),
        "ratio_cpu": round((now["user_seconds"] + now["system_seconds"])
                           / (old["user_seconds"] + old["system_seconds"]), 3),
        "ratio_system": round(now["system_seconds"] / max(old["system_seconds"], 1e-9), 3),
        "goals": {"wall_seconds": WALL_GOALS[args.demo], "system_vs_baseline": SYSTEM_GOAL},
    }
    result["meets"] = {"wall_seconds": now["wall_seconds"] <= WALL_GOALS[args.demo],
                       "system_vs_baseline": result["ratio_system"] <= SYSTEM_GOAL}
    text = json.dumps(result, indent=2)
    if args.out is not None:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
