"""Why HalfCheetah's diverse skills slow down: behaviour cloning of a blend of gaits.

On ``HalfCheetah-v5`` (benchmarks/gymnasium_body.py), a DOI skill that differs from the
expert in posture takes part of its weight from the expert's *slower variants* (the same
gait at a lower cadence and smaller strides), and in closed loop it settles far below both
gaits' speed. This benchmark takes the ratios out of the question: it clones, with the
project's own trainer (``algorithm: bc``, one policy, uniform weights, from files), the
expert's own noisy episodes alone and blended with slower variants in set shares of the
rows, exports, and drives each policy through onnxruntime as gymnasium_body.py does. The
comparison in the same run is the unblended clone, and the expert's own speed.

For each share and training seed it prints the median forward speed over the evaluation
episodes, every episode's speed, and how many episodes keep 0.7x the expert's speed.

    python benchmarks/gymnasium_blend.py [--out DIR] [--shares 0 0.2 0.33 0.5]
        [--seeds 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium_body as gb  # the benchmark beside this one (it sets the thread counts)
import numpy as np
import yaml
from npcskills.exporters.onnx import export

from npcskills.fileio import atomic_write_text
from npcskills.train.lifecycle import train

EXPERT_EPISODES = 12
"""Episodes of the expert's gait in every dataset (noise 0, 0.1, 0.2 in turn): the 10% of
gymnasium_body.py's 120 offline episodes."""


def blend_episodes(env: Any, expert: gb.Gait, share: float, steps: int,
                   count: int) -> list[gb.Episode]:
    """``count`` noisy episodes of the expert's gait and, for ``share`` of the rows, slower
    variants of it (drawn as gymnasium_body.py's offline data draws them, noise up to 0.2)."""
    rng = np.random.default_rng([gb.DATA_SEED0, round(share * 1000)])
    episodes = [gb.rollout(env, gb.DATA_SEED0 + i, steps, expert, (0.0, 0.1, 0.2)[i % 3], rng)
                for i in range(count)]
    slower = round(count * share / (1.0 - share))
    episodes += [gb.rollout(env, gb.DATA_SEED0 + count + i, steps, expert.slower(rng),
                            float(rng.uniform(0.0, 0.2)), rng) for i in range(slower)]
    return episodes


def run(args: argparse.Namespace) -> dict[str, Any]:
    quick = args.quick
    steps = 20 if quick else args.steps
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    env = gb.make_env(steps)
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]
    started = time.perf_counter()
    expert, _, _ = gb.search_expert(env, 3 if quick else 200, steps)
    eval_seeds = [gb.EVAL_SEED0 + i for i in range(2 if quick else args.eval_episodes)]
    expert_speed = statistics.median(gb.rollout(env, s, steps, expert).speed for s in eval_seeds)
    traces = [gb.rollout(env, gb.TRACE_SEED0 + i, steps, expert) for i in range(2 if quick else 10)]
    gb.write_traces(out / "expert.npz", traces, dt)
    settings = argparse.Namespace(
        skills=1, epsilon=1.0, expert_features=list(gb.VELOCITIES),
        diversity_features=["rootz", "rooty"], policy_features=None, history=1,
        policy_steps=args.policy_steps)
    count = 2 if quick else EXPERT_EPISODES
    rows = []
    for share in args.shares:
        folder = out / f"share-{share:g}"
        folder.mkdir(exist_ok=True)
        episodes = blend_episodes(env, expert, share, steps, count)
        kinds = ["expert_noisy"] * count + ["expert_slower"] * (len(episodes) - count)
        data = gb.write_dataset(folder / "offline.npz", episodes, kinds, env, dt)
        for seed in range(args.seeds):
            settings.train_seed = seed
            config = gb.training_config(folder / "offline.npz", out / "expert.npz", "bc",
                                        settings, quick)
            config_path = folder / f"bc-seed{seed}.yaml"
            atomic_write_text(config_path, yaml.safe_dump(config, sort_keys=False))
            run_dir = folder / f"run-seed{seed}"
            train(config_path, (), out=run_dir, quiet=True)
            export(run_dir, run_dir / "onnx")
            [skill] = gb.drive(run_dir / "onnx", env, eval_seeds, steps)
            speeds = [e.speed for e in skill]
            rows.append({
                "slower_share_of_rows": round(1.0 - count * steps / data.size, 3),
                "train_seed": seed,
                "forward_speed": round(statistics.median(speeds), 3),
                "vs_expert": round(statistics.median(speeds) / expert_speed, 3),
                "per_episode": [round(s, 3) for s in speeds],
                "episodes_at_0.7x": sum(s >= 0.7 * expert_speed for s in speeds),
            })
    result = {
        "env": gb.ENV_ID, "quick": quick, "episode_steps": steps,
        "expert": {"gait": expert.to_json(), "forward_speed": round(expert_speed, 3)},
        "eval_seeds": [eval_seeds[0], eval_seeds[-1]],
        "policy_steps": args.policy_steps,
        "clones": rows,
        "wall_seconds": round(time.perf_counter() - started, 1),
        "note": ("one behaviour-cloning policy per row, uniform weights over its dataset; the "
                 "comparison is the share-0 rows (the expert's episodes alone) and the "
                 "expert's own speed, both in this run"),
    }
    atomic_write_text(out / "result.json", json.dumps(result, indent=2) + "\n")
    return result


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/gymnasium_blend"))
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for the test")
    parser.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.2, 0.33, 0.5],
                        help="the slower variants' share of the rows, each in [0, 0.9]")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per share")
    parser.add_argument("--steps", type=int, default=200, help="control steps an episode")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--policy-steps", type=int, default=6000)
    args = parser.parse_args(argv)
    for share in args.shares:
        if not 0.0 <= share <= 0.9:
            parser.error(f"--shares {share}: a share of the rows in [0, 0.9]")
    for flag, value, low in (("--seeds", args.seeds, 1), ("--steps", args.steps, 1),
                             ("--eval-episodes", args.eval_episodes, 1),
                             ("--policy-steps", args.policy_steps, 0)):
        if value < low:
            parser.error(f"{flag} {value}: at least {low}")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    json.dump(run(parse(argv)), sys.stdout, indent=2)
    print()


if __name__ == "__main__":
    main()
