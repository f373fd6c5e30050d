"""A body we did not build: Gymnasium's own ``HalfCheetah-v5``, end to end from files.

Issue 8, item 6. Nothing here touches the simulator's code; the trainer never sees it.

1. **Scripted expert**: an open-loop gait, per joint
   ``a_j(t) = clip(A_j sin(2 pi f t + phi_j) + b_j, -1, 1)``, found by a *small random
   search* (``--candidates`` parameter draws from a fixed seed, each scored by its mean
   forward speed, ``info["x_velocity"]``, over two episodes; a draw that pitches the torso
   past 90 degrees is discarded). Its action is a function of time, not of the state: the
   case in which weighted BC was seen to settle into a slower gait in closed loop.
2. **Files in the documented formats** (docs/data-formats.md), ``env: null``, a game's own
   logs: an offline dataset of other gaits of the same family (the expert's gait with action
   noise, slower variants of it, ``--styles`` other players' styles at its pace (default 3:
   one per skill; :func:`style_variants`), gaits of random parameters, some with action
   noise) and random play (uniform random actions); expert traces of the expert's states
   only.
   Observation names are HalfCheetah's documented observation (``qpos[1:]`` then ``qvel``);
   action names are the model's actuators, bounds the env's action space.
3. **Training from the files alone** (``character: null``): DOI and the SMODICE baseline
   through ``npcskills.train.lifecycle.train``, then the ONNX export.
4. **Driving HalfCheetah-v5 through onnxruntime alone**: :mod:`npcskills.runtime` (numpy and
   onnxruntime) opens the export folder; the asset's metadata says which features it reads,
   in which order, over how many frames (``SkillController``), and the action names and
   units. Gymnasium's observation is matched to the asset's by name. Per skill: forward
   speed and flips (``rooty`` past 90 degrees at any time of an episode), on reset seeds
   disjoint from every seed the files were made with.
5. **Identifiability**: :func:`npcskills.evaluate.metrics.identifiability` on each episode's
   mean diversity features, in the offline data's standard deviations.

Prints JSON (also written to ``OUT/result.json``) with the bars: every DOI skill at least
0.7x the scripted expert's forward speed, identifiability at least 0.8.

    python benchmarks/gymnasium_body.py [--out DIR] [--history K] [--policy-steps N]
        [--expert-features vx ...] [--diversity-features bthigh ...] [--styles N] [--quick]

``--quick`` shrinks everything (a few steps of everything; seconds) for the test.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymdrive  # the driver shared with bodies.py (it sets the thread counts)
import gymnasium as gym
import numpy as np
import yaml
from gymdrive import Episode, action_names, play, skill_identifiability
from npcskills.exporters.onnx import export
from numpy.typing import NDArray

from npcskills.config.loading import parse_overrides
from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text
from npcskills.train.lifecycle import train

ENV_ID = "HalfCheetah-v5"
OBS_NAMES: tuple[str, ...] = (
    "rootz", "rooty", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot",
    "vx", "vz", "rooty_vel", "bthigh_vel", "bshin_vel", "bfoot_vel",
    "fthigh_vel", "fshin_vel", "ffoot_vel",
)
"""HalfCheetah-v5's documented observation, in its order: ``qpos[1:]`` (the torso's height
and pitch, then the six joint angles) and ``qvel`` (the torso's x, z and pitch velocities,
then the joints')."""
PITCH = OBS_NAMES.index("rooty")
VELOCITIES = OBS_NAMES[8:]
"""The default expert features: forward speed is the task, and the other velocities are the
gait's rhythm; a discriminator on ``vx`` alone could not tell the expert from slower gaits of
its family (its ratios put a third of their weight on the expert's episodes). The postures
(``rootz``, ``rooty``, the joint angles) are left to the skills to differ in."""
JOINTS = OBS_NAMES[2:8]
"""The default diversity features: the six joint angles, the legs' posture. The styles in the
data (:func:`style_variants`) hold the expert's rhythm and shift each joint's bias, which
moves the joints' mean angles by one to two offline standard deviations and the torso's
height and pitch by under half of one (docs/evaluation.md, "A body we did not build")."""
FLIP_ANGLE = math.pi / 2
"""A flip: the torso pitched past 90 degrees (issue 8)."""

SEARCH_SEED = 0
"""The random search's parameter draws (fixed: the expert is reproducible)."""
SEARCH_RESETS = (0, 1)
DATA_SEED0, TRACE_SEED0, EVAL_SEED0 = 10_000, 20_000, 90_000
"""First reset seed of the offline episodes, the expert traces and the evaluation; episode i
of each uses ``SEED0 + i`` (disjoint as long as each has fewer than 10,000 episodes)."""
BARS = {"doi_speed_vs_expert": 0.7, "identifiability": 0.8}


@dataclass(frozen=True)
class Gait:
    """An open-loop gait: per joint ``clip(amp sin(2 pi freq t + phase) + bias, -1, 1)``."""

    freq: float  # Hz
    amp: tuple[float, ...]  # (A,)
    phase: tuple[float, ...]  # (A,) radians
    bias: tuple[float, ...]  # (A,)

    @staticmethod
    def draw(rng: np.random.Generator, joints: int) -> Gait:
        return Gait(float(rng.uniform(1.0, 4.0)), tuple(rng.uniform(0.2, 1.0, joints)),
                    tuple(rng.uniform(0.0, 2 * math.pi, joints)),
                    tuple(rng.uniform(-0.3, 0.3, joints)))

    def slower(self, rng: np.random.Generator) -> Gait:
        """A variant of this gait with a lower cadence and smaller strides."""
        return Gait(self.freq * float(rng.uniform(0.5, 0.9)),
                    tuple(np.asarray(self.amp) * rng.uniform(0.5, 0.9, len(self.amp))),
                    self.phase, self.bias)

    def action(self, t: float) -> NDArray[np.float64]:
        a = np.asarray(self.amp) * np.sin(2 * math.pi * self.freq * t + np.asarray(self.phase))
        out: NDArray[np.float64] = np.clip(a + np.asarray(self.bias), -1.0, 1.0)
        return out

    def to_json(self) -> dict[str, Any]:
        return {"freq_hz": round(self.freq, 4), "amp": [round(x, 4) for x in self.amp],
                "phase": [round(x, 4) for x in self.phase],
                "bias": [round(x, 4) for x in self.bias]}


def flipped(episode: Episode) -> bool:
    """The torso pitched past :data:`FLIP_ANGLE` at any time of the episode."""
    return bool(np.any(np.abs(episode.states[:, PITCH]) > FLIP_ANGLE))


def make_env(steps: int) -> gym.Env[Any, Any]:
    env = gymdrive.make_env(ENV_ID, steps)
    structure = env.unwrapped.observation_structure  # type: ignore[attr-defined]
    if structure != {"skipped_qpos": 1, "qpos": 8, "qvel": 9}:
        raise RuntimeError(f"{ENV_ID}'s observation is laid out as {structure}, not as the "
                           f"documented qpos[1:] + qvel that OBS_NAMES names")
    return env


def rollout(env: gym.Env[Any, Any], seed: int, steps: int, gait: Gait | None = None,
            noise: float = 0.0, rng: np.random.Generator | None = None) -> Episode:
    """Play ``gait`` (None: uniform random actions) from ``env.reset(seed=seed)``; Gaussian
    action noise of std ``noise`` (clipped to the bounds) from ``rng``."""
    generator = rng if rng is not None else np.random.default_rng(seed)
    space = env.action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)  # type: ignore[attr-defined]
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]

    def choose(t: int, _: NDArray[np.float64]) -> NDArray[np.float64]:
        a = generator.uniform(low, high) if gait is None else gait.action(t * dt)
        if noise > 0:
            a = a + generator.normal(0.0, noise, a.shape)
        out: NDArray[np.float64] = np.clip(a, low, high)
        return out

    return play(env, seed, steps, choose)


def trial(env: gym.Env[Any, Any], gait: Gait, steps: int,
          noises: Sequence[float] = (0.0,)) -> list[Episode]:
    """``gait`` from each of :data:`SEARCH_RESETS`, once per action-noise std in ``noises``
    (the noise drawn from the reset seed): how the search and the style check judge a gait."""
    return [rollout(env, s, steps, gait, noise) for s in SEARCH_RESETS for noise in noises]


def search_expert(env: gym.Env[Any, Any], candidates: int,
                  steps: int) -> tuple[Gait, list[Gait], list[Gait]]:
    """The small random search: ``candidates`` draws, the fastest that never flips (its
    slower of two episodes counts). Returns it, every draw, and the other draws that never
    flip from the fastest down (the dataset reuses them)."""
    rng = np.random.default_rng(SEARCH_SEED)
    joints = env.action_space.shape[0]  # type: ignore[index]
    draws: list[Gait] = []
    scored: list[tuple[float, int, Gait]] = []
    for _ in range(candidates):
        gait = Gait.draw(rng, joints)
        draws.append(gait)
        episodes = trial(env, gait, steps)
        if not any(flipped(e) for e in episodes):
            scored.append((min(e.speed for e in episodes), len(scored), gait))
    if not scored:
        raise RuntimeError(f"every one of {candidates} gaits flipped; draw more")
    ranked = [gait for _, _, gait in sorted(scored, key=lambda x: (-x[0], x[1]))]
    return ranked[0], draws, ranked[1:]


STYLE_DRAWS = 100
"""How many posture shifts of the expert's gait :func:`style_variants` tries."""
STYLE_SHIFT = 0.5
"""Each joint's bias shift is drawn from ``[-STYLE_SHIFT, STYLE_SHIFT]`` (actions are in
``[-1, 1]``)."""
STYLE_PACE = 0.9
"""A style variant keeps at least this share of the expert's forward speed."""
STYLE_CHECK_NOISE = 0.1
"""...with and without action noise of this std (the data plays styles with either)."""


def style_variants(env: gym.Env[Any, Any], expert: Gait, count: int,
                   steps: int) -> list[Gait]:
    """Other players' styles at the expert's pace: the expert's gait (its cadence, strides
    and phases) with each joint's bias shifted, which moves the posture the gait is held at
    and leaves the joints' velocities much as they were. Of :data:`STYLE_DRAWS` shifts
    (fixed seed), those that never flip and keep :data:`STYLE_PACE` of the expert's speed
    (the slowest of the search's two resets, each with and without action noise
    :data:`STYLE_CHECK_NOISE`), ``count`` are picked farthest first
    from the expert's mean torso height and pitch and from each other (in the kept gaits'
    own spread of those means)."""
    if count <= 0:
        return []
    rng = np.random.default_rng([SEARCH_SEED, 1])
    posture = [OBS_NAMES.index("rootz"), PITCH]

    def measure(gait: Gait) -> tuple[float, bool, NDArray[np.float64]]:
        episodes = trial(env, gait, steps, (0.0, STYLE_CHECK_NOISE))
        return (min(e.speed for e in episodes), any(flipped(e) for e in episodes),
                np.mean([e.states[:, posture].mean(axis=0)  # the noiseless ones
                         for e in episodes[::2]], axis=0))

    pace, _, home = measure(expert)
    kept: list[tuple[Gait, NDArray[np.float64]]] = []
    for _ in range(STYLE_DRAWS):
        shift = rng.uniform(-STYLE_SHIFT, STYLE_SHIFT, len(expert.bias))
        gait = Gait(expert.freq, expert.amp, expert.phase,
                    tuple(np.clip(np.asarray(expert.bias) + shift, -1.0, 1.0)))
        speed, flips, where = measure(gait)
        if not flips and speed >= STYLE_PACE * pace:
            kept.append((gait, where))
    if len(kept) < count:
        raise RuntimeError(f"only {len(kept)} of {STYLE_DRAWS} posture shifts of the expert's "
                           f"gait keep {STYLE_PACE:.0%} of its pace; ask for fewer styles")
    points = np.array([home, *(w for _, w in kept)])
    points = (points - points.mean(axis=0)) / np.maximum(points.std(axis=0), 1e-9)
    chosen = [0]  # the expert's own posture
    for _ in range(count):
        gaps = np.min([np.linalg.norm(points - points[c], axis=1) for c in chosen], axis=0)
        gaps[chosen] = -1.0
        chosen.append(int(np.argmax(gaps)))
    return [kept[c - 1][0] for c in chosen[1:]]


def offline_episodes(env: gym.Env[Any, Any], expert: Gait, draws: Sequence[Gait],
                     episodes: int, steps: int,
                     runner_ups: Sequence[Gait] = (),
                     styles: Sequence[Gait] = ()) -> tuple[list[Episode], list[str]]:
    """The offline data's mix (no labels reach the trainer): 10% the expert's gait with
    action noise 0, 0.1 or 0.2; 30% slower variants of it (noise up to 0.2); with
    ``styles``, 15% those gaits (:func:`style_variants`; noise 0 or 0.1); with
    ``runner_ups``, 15% those gaits (the search's next fastest; noise 0 or 0.1); gaits of
    the search's random draws (half with noise 0.2) take what is left of 35%; the rest
    random play."""
    rng = np.random.default_rng([DATA_SEED0, episodes])
    out, kinds = [], []
    counts = {"expert_noisy": round(0.10 * episodes), "expert_slower": round(0.30 * episodes)}
    if styles:
        counts["style"] = round(0.15 * episodes)
    if runner_ups:
        counts["runner_up"] = round(0.15 * episodes)
    counts["random_gait"] = max(0, round(0.35 * episodes) - sum(
        counts.get(k, 0) for k in ("style", "runner_up")))
    counts["random_play"] = episodes - sum(counts.values())
    i = 0
    for kind, count in counts.items():
        for j in range(count):
            seed = DATA_SEED0 + i
            if kind == "expert_noisy":
                ep = rollout(env, seed, steps, expert, (0.0, 0.1, 0.2)[j % 3], rng)
            elif kind == "expert_slower":
                ep = rollout(env, seed, steps, expert.slower(rng), float(rng.uniform(0, 0.2)), rng)
            elif kind == "style":
                ep = rollout(env, seed, steps, styles[j % len(styles)], 0.1 * (j % 2), rng)
            elif kind == "runner_up":
                ep = rollout(env, seed, steps, runner_ups[j % len(runner_ups)], 0.1 * (j % 2),
                             rng)
            elif kind == "random_gait":
                ep = rollout(env, seed, steps, draws[j % len(draws)], 0.2 * (j % 2), rng)
            else:
                ep = rollout(env, seed, steps, None, 0.0, rng)
            out.append(ep)
            kinds.append(kind)
            i += 1
    return out, kinds


def write_dataset(path: Path, episodes: Sequence[Episode], kinds: Sequence[str],
                  env: gym.Env[Any, Any], dt: float) -> OfflineDataset:
    """The offline dataset (docs/data-formats.md): built through the loader's checks."""
    obs = np.concatenate([e.states[:-1] for e in episodes]).astype(np.float32)
    nxt = np.concatenate([e.states[1:] for e in episodes]).astype(np.float32)
    act = np.concatenate([e.actions for e in episodes]).astype(np.float32)
    ids = np.concatenate([np.full(len(e.actions), i) for i, e in enumerate(episodes)])
    timeouts = np.zeros(len(obs), bool)
    timeouts[np.cumsum([len(e.actions) for e in episodes]) - 1] = True  # the time limit
    space = env.action_space
    meta = {
        "env": None, "observation_names": list(OBS_NAMES),
        "action_names": list(action_names(env)),
        "action_low": [float(x) for x in space.low],  # type: ignore[attr-defined]
        "action_high": [float(x) for x in space.high],  # type: ignore[attr-defined]
        "control_dt": dt, "behaviour": "gaits_and_random_play", "seed": DATA_SEED0,
        "source": f"gymnasium {gym.__version__} {ENV_ID}",
        "episode_behaviours": list(kinds),
    }
    data = OfflineDataset.from_arrays(
        {"observations": obs, "actions": act, "next_observations": nxt,
         "terminals": np.zeros(len(obs), bool), "timeouts": timeouts, "episode_ids": ids},
        meta, where=str(path))
    data.save(path)
    return data


def write_traces(path: Path, episodes: Sequence[Episode], dt: float) -> ExpertTraces:
    """The expert traces: states only (every state, the last included), one id an episode."""
    obs = np.concatenate([e.states for e in episodes]).astype(np.float32)
    ids = np.concatenate([np.full(len(e.states), i) for i, e in enumerate(episodes)])
    traces = ExpertTraces.from_arrays(
        obs, OBS_NAMES, ids, {"env": None, "control_dt": dt, "behaviour": "scripted_gait",
                              "seed": TRACE_SEED0}, where=str(path))
    traces.save(path)
    return traces


def drive(export_dir: Path, env: gym.Env[Any, Any], seeds: Sequence[int],
          steps: int) -> list[list[Episode]]:
    """Every exported skill in ``env`` (:func:`gymdrive.drive`, HalfCheetah's names)."""
    return gymdrive.drive(export_dir, env, OBS_NAMES, seeds, steps)


def training_config(dataset: Path, traces: Path, algorithm: str, args: argparse.Namespace,
                    quick: bool) -> dict[str, Any]:
    """The config the trainer reads: the files only, no character."""
    sizes: dict[str, Any] = (
        {"hidden": [16], "policy_hidden": [16], "batch_size": 32, "discriminator_steps": 4,
         "expert_value_steps": 4, "skill_init_steps": 2, "outer_iterations": 1,
         "value_steps": 2, "skill_steps": 2, "policy_steps": 4}
        if quick else
        {"hidden": [128, 128], "policy_hidden": [256, 256], "batch_size": 512,
         "discriminator_steps": 500, "expert_value_steps": 1000, "skill_init_steps": 200,
         "outer_iterations": 18, "value_steps": 300, "skill_steps": 100,
         "policy_steps": args.policy_steps})
    return {
        "algorithm": algorithm, "skills": args.skills, "epsilon": args.epsilon,
        "seed": args.train_seed,
        "character": None, "data": {"dataset": str(dataset), "traces": str(traces)},
        "expert_features": list(args.expert_features),
        "diversity_features": list(args.diversity_features),
        "policy_features": list(args.policy_features) if args.policy_features else None,
        "history": args.history, **sizes,
        # no gradient penalty on the state discriminator: with the default (10, a Lipschitz
        # bound in normalised units) its logits spanned only about 2.5 between the expert's
        # states and random play, the expert ratios put 33-44% of their weight on the expert's
        # own episodes and the skills' forward speed fell to 0.1-0.5x; without it 90%
        # (docs/evaluation.md, "A body we did not build", lists every setting tried)
        "gradient_penalty": 0.0,
        # each skill clones whole episodes in the shares its ratios give them: with per-row
        # weights the skill that stays at the expert's episodes ran at 0.04-0.51x the expert
        # at three training seeds, with episode weights every skill at 0.91-1.01x
        # (docs/method.md, "Policy extraction"; `--set policy_episode_weights=false` undoes it)
        "policy_episode_weights": True,
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    quick = args.quick
    steps = 20 if quick else args.steps
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(steps)
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]
    walls: dict[str, float] = {}

    started = time.perf_counter()
    expert, draws, ranked = search_expert(env, 3 if quick else args.candidates, steps)
    walls["search_s"] = time.perf_counter() - started

    started = time.perf_counter()
    styles = style_variants(env, expert, args.styles, steps)
    episodes, kinds = offline_episodes(env, expert, draws, 4 if quick else args.episodes, steps,
                                       ranked[: args.runner_ups], styles)
    data = write_dataset(out / "offline.npz", episodes, kinds, env, dt)
    n_traces = 2 if quick else args.trace_episodes
    expert_eps = [rollout(env, TRACE_SEED0 + i, steps, expert) for i in range(n_traces)]
    write_traces(out / "expert.npz", expert_eps, dt)
    walls["write_files_s"] = time.perf_counter() - started

    eval_seeds = [EVAL_SEED0 + i for i in range(2 if quick else args.eval_episodes)]
    started = time.perf_counter()
    expert_eval = [rollout(env, s, steps, expert) for s in eval_seeds]
    random_eval = [rollout(env, s, steps, None) for s in eval_seeds]
    walls["drive_expert_and_random_s"] = time.perf_counter() - started
    expert_speed = statistics.median(e.speed for e in expert_eval)

    div_cols = [OBS_NAMES.index(n) for n in args.diversity_features]
    div_mean = data.observations[:, div_cols].mean(axis=0)
    div_std = np.maximum(data.observations[:, div_cols].std(axis=0), 1e-6)
    result: dict[str, Any] = {
        "env": f"{ENV_ID} (gymnasium {gym.__version__})", "quick": quick,
        "control_dt": dt, "episode_steps": steps,
        "expert": {"how": f"open-loop per-joint sinusoids, the fastest of a small random "
                          f"search ({len(draws)} draws, seed {SEARCH_SEED}, no flip allowed)",
                   "gait": expert.to_json(),
                   "forward_speed": round(expert_speed, 3),
                   "forward_speed_per_episode": [round(e.speed, 3) for e in expert_eval],
                   "flips": sum(flipped(e) for e in expert_eval)},
        "styles": [g.to_json() for g in styles],
        "random_play": {"forward_speed": round(statistics.median(e.speed for e in random_eval), 3),
                        "flips": sum(flipped(e) for e in random_eval)},
        "files": {"dataset_transitions": data.size, "dataset_episodes": data.num_episodes,
                  "trace_episodes": n_traces,
                  "trace_states": sum(len(e.states) for e in expert_eps)},
        "eval_seeds": [eval_seeds[0], eval_seeds[-1]],
        "config": {"skills": args.skills, "epsilon": args.epsilon, "history": args.history,
                   "policy_features": args.policy_features or "all",
                   "policy_steps": args.policy_steps, "set": list(args.set),
                   "runner_ups": args.runner_ups, "styles": args.styles,
                   "expert_features": list(args.expert_features),
                   "diversity_features": list(args.diversity_features)},
        "algorithms": {},
    }
    for algorithm in args.algorithms:
        config_path = out / f"{algorithm}.yaml"
        atomic_write_text(config_path, yaml.safe_dump(
            training_config(out / "offline.npz", out / "expert.npz", algorithm, args, quick),
            sort_keys=False))
        run_dir = out / f"run-{algorithm}"
        started = time.perf_counter()
        # --set as `npcskills train --set` reads it (dotted keys, values as YAML)
        trained = train(config_path, tuple(args.set), out=run_dir, quiet=True)
        walls[f"train_{algorithm}_s"] = time.perf_counter() - started
        started = time.perf_counter()
        export(run_dir, run_dir / "onnx")
        walls[f"export_{algorithm}_s"] = time.perf_counter() - started
        started = time.perf_counter()
        skills = drive(run_dir / "onnx", env, eval_seeds, steps)
        walls[f"drive_{algorithm}_s"] = time.perf_counter() - started
        speeds = [statistics.median(e.speed for e in skill) for skill in skills]
        ident = skill_identifiability(skills, div_cols, div_mean, div_std)
        result["algorithms"][algorithm] = {
            "run_dir": str(run_dir),
            "constraints_met": trained.summary.get("constraints_met"),
            "skills": [{
                "forward_speed": round(speed, 3),
                "vs_expert": round(speed / expert_speed, 3) if expert_speed > 0 else None,
                "flips": sum(flipped(e) for e in skill),
                "diversity_means": [round(float(x), 3)
                                    for x in np.mean([e.states[:, div_cols].mean(axis=0)
                                                      for e in skill], axis=0)],
            } for speed, skill in zip(speeds, skills)],
            "skill_identifiability": ident,
        }
    walls = {k: round(v, 2) for k, v in walls.items()}
    result["wall_seconds"] = walls
    doi = result["algorithms"].get("doi")
    if doi is not None:
        worst = min(s["vs_expert"] or 0.0 for s in doi["skills"])
        ident = doi["skill_identifiability"]
        result["bars"] = {
            "every DOI skill >= 0.7x the expert's forward speed": {
                "measured_worst": worst, "met": worst >= BARS["doi_speed_vs_expert"]},
            "DOI identifiability >= 0.8": {
                "measured": ident,
                "met": ident is not None and ident >= BARS["identifiability"]},
        }
    result["note"] = ("medians over the evaluation episodes; wall times on a shared, loaded "
                      "machine move with its load")
    atomic_write_text(out / "result.json", json.dumps(result, indent=2) + "\n")
    return result


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/gymnasium_body"))
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for the test")
    parser.add_argument("--candidates", type=int, default=200, help="random-search draws")
    parser.add_argument("--steps", type=int, default=200, help="control steps an episode")
    parser.add_argument("--episodes", type=int, default=120, help="offline episodes")
    parser.add_argument("--runner-ups", type=int, default=0,
                        help="the search's next-fastest gaits that go into the offline data")
    parser.add_argument("--styles", type=int, default=3,
                        help="posture shifts of the expert's gait at its pace that go into "
                             "the offline data")
    parser.add_argument("--trace-episodes", type=int, default=10)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--train-seed", type=int, default=0)
    parser.add_argument("--skills", type=int, default=3)
    parser.add_argument("--epsilon", type=float, default=0.75)
    parser.add_argument("--history", type=int, default=1)
    parser.add_argument("--policy-steps", type=int, default=6000)
    parser.add_argument("--expert-features", nargs="+", default=list(VELOCITIES),
                        help="default: every velocity (the gait's pace and rhythm)")
    parser.add_argument("--diversity-features", nargs="+", default=list(JOINTS),
                        help="default: the six joint angles (the legs' posture)")
    parser.add_argument("--policy-features", nargs="+", default=None,
                        help="what each policy reads (default: every observation name)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="any further config key (the trainer checks its bound)")
    parser.add_argument("--algorithms", nargs="+", default=["doi", "smodice"],
                        choices=["doi", "smodice"])
    args = parser.parse_args(argv)
    try:
        parse_overrides(args.set)  # the trainer's own reading, before minutes of work
    except UserError as exc:
        parser.error(str(exc))
    for flag, value in (("--runner-ups", args.runner_ups), ("--styles", args.styles)):
        if value < 0:
            parser.error(f"{flag} {value}: a count of gaits, 0 or more")
    for name in [*args.expert_features, *args.diversity_features, *(args.policy_features or [])]:
        if name not in OBS_NAMES:
            parser.error(f"{name}: not one of HalfCheetah's observation names "
                         f"({', '.join(OBS_NAMES)})")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    gymdrive.print_json(run(parse(argv)))


if __name__ == "__main__":
    main()
