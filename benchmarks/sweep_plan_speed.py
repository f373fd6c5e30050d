"""How long a sweep's checks take before its first trial: ``make_plan`` builds and checks every
trial's config (issue 27 found 49 s for 10,000 trials), timed with libyaml's parser (what
``npcskills.untrusted`` uses where PyYAML has it) and with PyYAML's pure-Python one, in the
same run, on the runner demo's config.

    python benchmarks/sweep_plan_speed.py [--trials 10000]

Prints one JSON object: the seconds of each and their ratio.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent


def timed_plan(config: Path, trials: int) -> float:
    from npcskills.sweep.plan import make_plan

    seeds = 100 if trials >= 100 else 1
    values = ",".join(f"{0.01 * (i + 1):g}" for i in range(trials // seeds))
    start = time.perf_counter()
    plan = make_plan(config, [f"epsilon={values}"], seeds, [], 0)
    seconds = time.perf_counter() - start
    assert len(plan.trials) == trials, len(plan.trials)
    return seconds


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=REPO / "demos" / "runner.yaml")
    parser.add_argument("--trials", type=int, default=10_000)
    args = parser.parse_args(argv)
    if not getattr(yaml, "__with_libyaml__", False):
        raise SystemExit("PyYAML was built without libyaml here: nothing to compare")
    fast = timed_plan(args.config, args.trials)
    c_loader = yaml.CSafeLoader
    try:
        del yaml.CSafeLoader  # untrusted.bounded_yaml falls back to the pure-Python parser
        slow = timed_plan(args.config, args.trials)
    finally:
        yaml.CSafeLoader = c_loader
    report = {"trials": args.trials, "seconds_libyaml": round(fast, 2),
              "seconds_pure_python_yaml": round(slow, 2), "ratio": round(slow / fast, 2)}
    print(json.dumps(report))
    return report


if __name__ == "__main__":
    main()
