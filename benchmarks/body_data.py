"""The body suite's data protocol: one rule for every body, in the spirit of D4RL's random,
medium and expert sets (Fu et al. 2020) and of the state-only imitation data SMODICE
reports on (Ma et al. 2022: offline play of any quality, a few expert state traces).

**Players** (:func:`players`), all found by the same ARS search (body_experts.py):

- ``expert``: the search at seed 0, the full budget;
- ``other_seed``: the search at seed 1 (another player who found their own gait);
- ``posture_*``: the expert's search continued with a posture term in its reward
  (:func:`body_experts.posture_variants`: the torso's pitch held higher, the first joint
  held lower), a third of the budget each: gaits of other postures at a similar pace;
- ``early_1``, ``early_2``: the expert's search after 1/8 and 1/4 of its budget (slower
  players, D4RL's "medium");
- ``random``: uniform random actions (D4RL's "random").

**Offline data** (:data:`SHARES`, of :data:`EPISODES` episodes of at most :data:`STEPS`
steps, Gymnasium's own time limit): 30% random, 20% early checkpoints (half each), 15% the
other seed, 25% the posture variants (in turn), 10% the expert; every player but ``random``
plays with Gaussian action noise of std :data:`NOISE` (D4RL's policies are stochastic).
Episode ``i`` resets with seed ``DATA_SEED0 + i``. Written by ``minari.DataCollector``
(locally, no hub) as a Minari dataset, with the names in its ``npcskills.json`` sidecar.

**Expert traces**: :data:`TRACE_EPISODES` episodes of the expert without noise, reset seeds
``TRACE_SEED0 + i``, states only (every state, the last included), an npcskills ``.npz``.
The evaluation resets from ``EVAL_SEED0 + i``: the three ranges are disjoint.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import body_experts as be
import gymdrive
import gymnasium as gym
import numpy as np
from gymdrive import Episode
from numpy.typing import NDArray

from npcskills.data.minarifolder import SIDECAR
from npcskills.data.traces import ExpertTraces

EPISODES, STEPS, TRACE_EPISODES = 100, 1000, 20
NOISE = 0.1
SHARES = {"random": 0.30, "early": 0.20, "other_seed": 0.15, "posture": 0.25, "expert": 0.10}
DATA_SEED0, TRACE_SEED0, EVAL_SEED0, PROBE_SEED0 = 10_000, 20_000, 90_000, 30_000
"""First reset seed of the offline episodes, the traces, the evaluation and the posture
probe (the expert's episodes the posture targets are measured on)."""
PROBE_EPISODES = 3

Player = Callable[[NDArray[np.float64]], NDArray[np.float64]] | None


@dataclass(frozen=True)
class Sizes:
    """What the protocol plays (``--quick`` shrinks every figure)."""

    budget: int
    episodes: int = EPISODES
    steps: int = STEPS
    trace_episodes: int = TRACE_EPISODES


def players(body: be.Body, sizes: Sizes, cache: Path,
            env: gym.Env[Any, Any]) -> dict[str, Player]:
    """Every player of the protocol (searched once, then from the cache)."""
    budget = sizes.budget
    early_at = [budget // 8, budget // 4]
    steps = be.search_steps(body, sizes.steps)
    expert, early = be.find_expert(body, 0, budget, cache, checkpoints=early_at, steps=steps)
    other, _ = be.find_expert(body, 1, budget, cache, steps=steps)
    probe = [PROBE_SEED0 + i for i in range(PROBE_EPISODES)]
    out: dict[str, Player] = {"expert": expert, "other_seed": other}
    for variant in be.posture_variants(env, expert, probe, sizes.steps):
        out[f"posture_{variant.name}"], _ = be.find_expert(
            body, 0, max(1, budget // 3), cache, variant, start=expert, steps=steps)
    out.update({"early_1": early[0], "early_2": early[1], "random": None})
    return out


def schedule(names: Sequence[str], episodes: int) -> list[str]:
    """Which player plays each offline episode: :data:`SHARES` of ``episodes``, a share's
    players in turn, the rest (rounding) to random play."""
    groups = {"random": ["random"], "expert": ["expert"], "other_seed": ["other_seed"],
              "early": [n for n in names if n.startswith("early_")],
              "posture": [n for n in names if n.startswith("posture_")]}
    out: list[str] = []
    for share, who in groups.items():
        if share == "random":
            continue
        out += [who[j % len(who)] for j in range(round(SHARES[share] * episodes))]
    return ["random"] * (episodes - len(out)) + out


def collect_offline(body: be.Body, table: dict[str, Player], sizes: Sizes, path: Path,
                    obs_names: Sequence[str]) -> tuple[list[Episode], list[str]]:
    """Play the schedule through ``minari.DataCollector`` and write the Minari dataset to
    ``path`` (built in a temporary folder beside it, then renamed into place). Returns the
    episodes as played and each one's player."""
    import minari

    kinds = schedule(list(table), sizes.episodes)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(staging)  # DataCollector writes only here
    try:
        env = gymdrive.make_env(body.env_id, sizes.steps)
        collector = minari.DataCollector(env)
        episodes = []
        for i, kind in enumerate(kinds):
            noise = 0.0 if kind == "random" else NOISE
            rng = np.random.default_rng([DATA_SEED0, i])
            episodes.append(be.rollout(collector, table[kind], DATA_SEED0 + i, sizes.steps,
                                       noise, rng))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # minari: no separate eval env was given
            collector.create_dataset(f"{body.name}-offline-v0",
                                     algorithm_name="npcskills body suite players",
                                     description=(__doc__ or "").split("\n\n")[2])
        collector.close()
        folder = staging / f"{body.name}-offline-v0"
        sidecar = {"observation_names": list(obs_names),
                   "action_names": list(gymdrive.action_names(env)),
                   "control_dt": float(env.unwrapped.dt),  # type: ignore[attr-defined]
                   "behaviour": "players", "seed": DATA_SEED0, "episode_behaviours": kinds}
        (folder / SIDECAR).write_text(json.dumps(sidecar, indent=1) + "\n", encoding="utf-8")
        if path.exists():
            shutil.rmtree(path)
        os.replace(folder, path)
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
        shutil.rmtree(staging, ignore_errors=True)
    return episodes, kinds


def write_traces(path: Path, env: gym.Env[Any, Any], expert: Player, sizes: Sizes,
                 obs_names: Sequence[str]) -> list[Episode]:
    """The expert traces: states only, one id an episode."""
    episodes = [be.rollout(env, expert, TRACE_SEED0 + i, sizes.steps)
                for i in range(sizes.trace_episodes)]
    obs = np.concatenate([e.states for e in episodes]).astype(np.float32)
    ids = np.concatenate([np.full(len(e.states), i) for i, e in enumerate(episodes)])
    meta = {"env": None, "control_dt": float(env.unwrapped.dt),  # type: ignore[attr-defined]
            "behaviour": "ars_linear_expert", "seed": TRACE_SEED0}
    ExpertTraces.from_arrays(obs, list(obs_names), ids, meta, where=str(path)).save(path)
    return episodes


def player_report(episodes: Sequence[Episode], kinds: Sequence[str],
                  posture: list[int], posture_names: Sequence[str]) -> dict[str, Any]:
    """Per player, over its offline episodes: mean forward speed, falls and each posture
    feature's mean (so gaits of similar speed can be seen to differ in posture)."""
    out: dict[str, Any] = {}
    for kind in dict.fromkeys(kinds):
        mine = [e for e, k in zip(episodes, kinds) if k == kind]
        states = np.concatenate([e.states for e in mine])
        out[kind] = {"episodes": len(mine), **be.speed_and_falls(mine),
                     "posture_mean": {n: round(float(v), 3) for n, v in
                                      zip(posture_names, states[:, posture].mean(axis=0))}}
    return out
