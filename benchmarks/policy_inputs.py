"""What ``history`` costs a behaviour-cloning step: stacked rows gathered by index.

The walker demo's data (collected and cached on first use) and its policy network (5 skills,
[256, 256], batch 512), one torch thread; for each ``history`` the median over ``--repeats``
blocks of ``--steps`` calls of the policy phase's step (the gather of each minibatch's
stacked rows included) and of the gather alone, beside ``history`` 1 in the same run. The
gather never stacks the dataset: its memory is the minibatch's, ``Z x B x k x P`` floats.

    python benchmarks/policy_inputs.py [--histories 1 4 16] [--steps 50] [--repeats 5]
        [--config demos/walker.yaml] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

from npcskills.config.loading import load_config  # noqa: E402
from npcskills.train.data import prepare  # noqa: E402
from npcskills.train.trainer import SkillTrainer  # noqa: E402

DEMO = Path(__file__).resolve().parent.parent / "demos" / "walker.yaml"


def _median_ms(fn: Callable[[], object], steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            fn()
        times.append((time.perf_counter() - start) / steps * 1e3)
    return statistics.median(times)


def measure(config_path: Path, sets: list[str], history: int, steps: int,
            repeats: int) -> dict[str, Any]:
    """One row: the policy step's and the gather's median milliseconds at ``history``."""
    config = load_config(config_path, [*sets, f"features.history={history}"])
    trainer = SkillTrainer(config, prepare(config, []))
    phase, state, data = trainer.phases["policy"], trainer.state, trainer.data
    idx = trainer.context.sample.indices(config.skills, data.n)  # [Z, B]
    phase.step(state)  # warm up
    return {
        "history": history,
        "input_width": data.policy.width,
        "policy_step_ms": round(_median_ms(partial(phase.step, state), steps, repeats), 3),
        "gather_ms": round(_median_ms(partial(data.policy.of, idx), steps, repeats), 3),
    }


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--histories", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--config", type=Path, default=DEMO)
    parser.add_argument("--set", dest="sets", action="append", default=[],
                        metavar="KEY=VALUE", help="a config override, as train's --set")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = [measure(args.config, args.sets, k, args.steps, args.repeats)
            for k in args.histories]
    base = next((r for r in rows if r["history"] == 1), rows[0])
    for row in rows:
        row["policy_step_vs_history_1"] = round(
            float(row["policy_step_ms"]) / float(base["policy_step_ms"]), 2
        )
    report: dict[str, object] = {
        "config": args.config.name, "sets": args.sets, "rows": rows,
        "note": "medians; compare rows of one run only (a loaded machine moves every figure)",
    }
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
