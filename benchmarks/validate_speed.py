"""How long ``npcskills validate`` takes on the runner demo's cached data, every fit included.

The first call collects (or finds) the demo's data in the cache, as ``npcskills train
demos/runner.yaml`` does; it is not timed. Then ``--repeats`` timed calls of the whole
command in a fresh interpreter each (``python -m``-style, imports included, as a user runs
it), with their CPU seconds (on a shared machine the wall time measures the other jobs
too), and the in-process figure the report itself measures (``wall_seconds``, of which
``fit_seconds`` is the Phase-0 fit). Goal: <= 30 s wall on 2 cores. Medians.

    python benchmarks/validate_speed.py [--config demos/runner.yaml] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parent.parent
GOAL_SECONDS = 30.0


def _child_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(config: Path) -> tuple[float, float, dict[str, object]]:
    """Wall and CPU seconds of one ``npcskills validate CONFIG --json``, and its report."""
    start, cpu = time.perf_counter(), _child_cpu_seconds()
    done = subprocess.run(
        [sys.executable, "-c", "from npcskills.cli import main; main()", "validate",
         str(config), "--json"],
        capture_output=True, text=True,
    )
    seconds, cpu = time.perf_counter() - start, _child_cpu_seconds() - cpu
    if done.returncode == 2:
        raise SystemExit(f"validate failed: {done.stderr.strip()}")
    report: dict[str, object] = json.loads(done.stdout)
    return seconds, cpu, report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=REPO / "demos" / "runner.yaml")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    warm_seconds, _, _ = run_once(args.config)  # fills the cache if it was empty
    walls, cpus, inside, fits = [], [], [], []
    report: dict[str, object] = {}
    for _ in range(args.repeats):
        seconds, cpu, report = run_once(args.config)
        cpus.append(cpu)
        figures = report["figures"]
        assert isinstance(figures, dict)
        walls.append(seconds)
        inside.append(float(figures["wall_seconds"]))
        fits.append(float(figures["fit_seconds"]))
    figures = report["figures"]
    assert isinstance(figures, dict)
    median = statistics.median(walls)
    print(json.dumps({
        "benchmark": "validate_speed",
        "config": str(args.config),
        "cpu_count": os.cpu_count(),
        "threads": os.environ.get("OMP_NUM_THREADS"),
        "repeats": args.repeats,
        "command_seconds_median": round(median, 2),
        "command_seconds": [round(s, 2) for s in walls],
        # CPU seconds of the command: what the wall time would be on an idle core, less
        # sensitive than the wall time to other jobs on a shared machine
        "command_cpu_seconds_median": round(statistics.median(cpus), 2),
        "load_average_1min": round(os.getloadavg()[0], 1),
        "report_wall_seconds_median": round(statistics.median(inside), 2),
        "fit_seconds_median": round(statistics.median(fits), 2),
        "first_call_seconds": round(warm_seconds, 2),
        "goal_seconds": GOAL_SECONDS,
        "goal_met": median <= GOAL_SECONDS,
        "status": report["status"],
        "fit_steps": figures.get("fit_steps"),
        "expert_vs_offline_accuracy_held_out": figures.get("expert_vs_offline_accuracy_held_out"),
        "offline_kl_to_expert": figures.get("offline_kl_to_expert"),
    }, indent=2))


if __name__ == "__main__":
    main()
