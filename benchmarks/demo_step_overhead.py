"""What the ONNX policy adds to a demo step: the same loop with the scripted expert instead.

One loop, two drivers, per character: ``action = act(obs); env.step(action)`` through the
registered environment (time limit included), resetting when an episode ends (resets are
not timed). The ONNX driver is :class:`npcskills.runtime.SkillPolicy` on one observation
(one onnxruntime thread); the scripted one is ``behaviour_factory(character, "expert")``,
rebuilt every episode as in collection. The drivers take turns in blocks; figures are
medians over blocks. Besides the loop ratio (which also reflects that the two drivers
visit different states), the time of the policy call alone is reported as a share of the
scripted loop's step.

    python benchmarks/demo_step_overhead.py [--run RUN_DIR ...] [--steps 1500] [--blocks 5]

A character without a ``--run`` gets a run trained on the fly with its demo config's layer
sizes and tiny step counts (see benchmarks/onnx_latency.py).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from npcskills.exporters.onnx import export  # noqa: E402
from onnx_latency import tiny_run  # noqa: E402

from npcskills import envs  # noqa: E402
from npcskills.behaviours import behaviour_factory  # noqa: E402
from npcskills.data.collect import episode_seeds  # noqa: E402
from npcskills.rundir import read_summary  # noqa: E402
from npcskills.runtime import SkillSet  # noqa: E402

Act = Callable[[np.ndarray], np.ndarray]
Driver = Callable[[object, np.random.Generator], Act]  # (unwrapped env, rng) -> act


def timed_loop(character: str, driver: Driver, steps: int, seed: int) -> tuple[float, float]:
    """(seconds per step of act + env.step, seconds per step of act alone)."""
    env = envs.make(character)
    episode = 0
    env_seed, rng = episode_seeds(seed, episode)
    obs, _ = env.reset(seed=env_seed)
    act = driver(env.unwrapped, rng)
    loop = acting = 0.0
    for _ in range(steps):
        start = time.perf_counter()
        action = act(obs)
        middle = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        end = time.perf_counter()
        loop += end - start
        acting += middle - start
        if terminated or truncated:
            episode += 1
            env_seed, rng = episode_seeds(seed, episode)
            obs, _ = env.reset(seed=env_seed)
            act = driver(env.unwrapped, rng)
    env.close()
    return loop / steps, acting / steps


def measure(character: str, export_dir: Path, steps: int, blocks: int) -> dict[str, object]:
    policy = SkillSet.load(export_dir)[0]
    scripted = behaviour_factory(character, "expert")

    def onnx_driver(env: object, rng: np.random.Generator) -> Act:
        return lambda obs: policy(obs)  # (D,) -> (A,), one onnxruntime call

    def scripted_driver(env: object, rng: np.random.Generator) -> Act:
        return scripted(env, rng).act  # type: ignore[arg-type]

    samples: dict[str, list[tuple[float, float]]] = {"onnx": [], "scripted": []}
    timed_loop(character, onnx_driver, 50, 0)  # warm up
    for _ in range(blocks):
        samples["onnx"].append(timed_loop(character, onnx_driver, steps, 0))
        samples["scripted"].append(timed_loop(character, scripted_driver, steps, 0))
    ratio = statistics.median(o[0] / s[0] for o, s in zip(samples["onnx"], samples["scripted"]))
    onnx_step = statistics.median(o[0] for o in samples["onnx"])
    scripted_step = statistics.median(s[0] for s in samples["scripted"])
    policy_call = statistics.median(o[1] for o in samples["onnx"])
    return {
        "character": character,
        "steps_per_block": steps,
        "onnx_loop_step_us": round(onnx_step * 1e6, 1),
        "scripted_loop_step_us": round(scripted_step * 1e6, 1),
        "loop_ratio_onnx_over_scripted": round(ratio, 3),
        "overhead_pct": round(100 * (ratio - 1), 1),
        "onnx_policy_call_us": round(policy_call * 1e6, 1),
        "scripted_act_us": round(statistics.median(s[1] for s in samples["scripted"]) * 1e6, 1),
        "policy_call_share_of_scripted_step_pct": round(100 * policy_call / scripted_step, 1),
        "target_overhead_pct": 10.0,
        "met": ratio <= 1.1,
    }


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, action="append", default=[],
                        help="a run directory (repeatable; one per character)")
    parser.add_argument("--characters", nargs="+", default=["quadruped", "runner", "walker"])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--blocks", type=int, default=5)
    args = parser.parse_args(argv)
    given = {}
    for run_dir in args.run:
        given[read_summary(run_dir)["env"]] = run_dir
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for character in args.characters:
            run_dir = given.get(character) or tiny_run(character, Path(tmp))
            export_dir = Path(tmp) / f"{character}-onnx"
            export(run_dir, export_dir)
            result = measure(character, export_dir, args.steps, args.blocks)
            result["run"] = str(given[character]) if character in given else "tiny on-the-fly"
            results.append(result)
    report = {
        "benchmark": "demo_step_overhead",
        "compared_against": "the same loop driven by the scripted expert controller",
        "threads": 1,
        "results": results,
    }
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
