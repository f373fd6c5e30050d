"""Simulator throughput per character: raw physics steps/s against dataset collection steps/s.

Both figures come from the same run and the same actions. Collection is ``npcskills``'s
``collect`` end to end (``env.step`` through Gymnasium's wrappers, the scripted controller,
storing the transitions, resets). Raw physics replays exactly the collected actions
through ``CharacterEnv.simulate`` (physics only, no observation, no controller) from the same
reset states, timing only the ``simulate`` calls. The ratio says how much of collection the
controller and the observation building cost. Each figure is the median of ``--repeats``.

    python benchmarks/sim_throughput.py [--characters runner walker quadruped] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from npcskills import envs  # noqa: E402
from npcskills.data.collect import collect, episode_seeds  # noqa: E402

EPISODES = {"runner": 60, "walker": 10, "quadruped": 10}


def raw_physics_rate(name: str, actions: np.ndarray, episode_ids: np.ndarray, seed: int) -> float:
    env = envs.character_class(name)()
    seconds, steps = 0.0, 0
    for episode in np.unique(episode_ids):
        env.reset(seed=episode_seeds(seed, int(episode))[0])
        episode_actions = actions[episode_ids == episode]
        start = time.perf_counter()
        for action in episode_actions:
            env.simulate(action)
        seconds += time.perf_counter() - start
        steps += len(episode_actions)
    env.close()
    return steps / seconds


def measure(name: str, repeats: int, seed: int = 0) -> dict[str, object]:
    raw, collection = [], []
    transitions = 0
    for _ in range(repeats):
        dataset, summary = collect(name, "mixed", EPISODES[name], seed, progress=False)
        collection.append(summary.steps_per_second)
        raw.append(raw_physics_rate(name, dataset.actions, dataset.episode_ids, seed))
        transitions = dataset.size
    raw_median, collection_median = statistics.median(raw), statistics.median(collection)
    return {
        "character": name,
        "behaviour": "mixed",
        "episodes": EPISODES[name],
        "transitions": transitions,
        "raw_physics_steps_per_s": round(raw_median, 1),
        "collection_steps_per_s": round(collection_median, 1),
        "collection_over_raw": round(collection_median / raw_median, 3),
        "raw_runs": [round(r, 1) for r in raw],
        "collection_runs": [round(c, 1) for c in collection],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--characters", nargs="+", default=list(envs.CHARACTER_NAMES))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    results = [measure(name, args.repeats) for name in args.characters]
    print(json.dumps({"benchmark": "sim_throughput", "results": results}, indent=2))


if __name__ == "__main__":
    main()
