"""Sweep scaling: the same 4-trial runner sweep (epsilon 0.5 and 1, 2 seeds) with 1 and with
2 trials at a time, on a local Ray instance of 2 CPUs: wall times and the speed-up.

Each trial trains with one torch thread (the config's ``threads``), so on 2 free cores two
concurrent trials should approach 2x. What limits it: Ray's start and each worker's imports
(torch, the simulator) are paid per trial, the eval's rollouts and pictures are single
threaded too, and any other load on the machine takes cores away.

    python benchmarks/sweep_scaling.py            # demos/runner.yaml as it is (long)
    python benchmarks/sweep_scaling.py --small    # a few hundred steps per trial (a check)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

DEMO = Path(__file__).resolve().parents[1] / "demos" / "runner.yaml"
SMALL = [
    "discriminator_steps=100", "expert_value_steps=100", "skill_init_steps=50",
    "outer_iterations=2", "value_steps=50", "skill_steps=25", "policy_steps=100",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--small", action="store_true", help="few steps per trial")
    parser.add_argument("--eval-episodes", type=int, default=2)
    args = parser.parse_args()
    from npcskills.sweep.plan import make_plan
    from npcskills.sweep.tune import run_sweep

    overrides = SMALL if args.small else []
    plan = make_plan(DEMO, ["epsilon=0.5,1"], 2, overrides, args.eval_episodes)
    work = Path(tempfile.mkdtemp(prefix="npcskills-sweep-scaling-"))
    walls: dict[int, float] = {}
    try:
        for concurrent in (1, 2):
            started = time.perf_counter()
            content = run_sweep(
                work / f"c{concurrent}", plan, max_concurrent=concurrent, num_cpus=2,
                echo=lambda line: None,
            )
            walls[concurrent] = time.perf_counter() - started
            assert content["counts"]["completed"] == len(plan.trials), content["counts"]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps({
        "benchmark": "sweep_scaling",
        "trials": len(plan.trials),
        "steps": "small" if args.small else "demos/runner.yaml",
        "eval_episodes": args.eval_episodes,
        "wall_seconds_1_concurrent": walls[1],
        "wall_seconds_2_concurrent": walls[2],
        "speedup": walls[1] / walls[2],
        "target_speedup": 2.0,
        "cpu_count": os.cpu_count(),
        "load_average_1min_at_end": os.getloadavg()[0],
    }, indent=2))


if __name__ == "__main__":
    main()
