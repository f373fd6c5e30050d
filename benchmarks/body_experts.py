"""Experts from a library for the body suite: linear state-feedback policies found by
Augmented Random Search (Mania, Guy and Recht 2018), with ``sb3-contrib``'s ``ARS``.

Each body is a Gymnasium MuJoCo env (:data:`BODIES`). The search is rl-baselines3-zoo's
(``hyperparams/ars.yml`` for the ``-v3`` envs: ``LinearPolicy``, no bias, observations
normalised by ``VecNormalize(norm_obs=True, norm_reward=False)``, the zoo's learning rate,
``delta_std`` and ``alive_bonus_offset`` per env) scaled to a few minutes on one core: the
zoo runs 2e6 to 7.5e7 steps, here every body gets the same budget of env steps
(``--budget``) and at most :data:`MAX_DELTAS` directions an update (the zoo's ``n_top``
scaled in proportion), so that each update costs at most 16 episodes.

A search's variant is ``speed`` (the env's own reward) or a *posture* variant: the env's
reward minus ``POSTURE_WEIGHT * ((x - target) / scale)^2`` for one posture feature ``x``
(:func:`posture_variants`), started from the expert's weights and normalisation and run
for a third of the budget, so that a gait of another posture exists at a similar pace.

What is kept of a search is a :class:`LinearExpert`: the weights, the bias and the
observation normalisation, as an ``.npz`` read back with ``allow_pickle=False`` (SB3's own
``.zip`` holds pickles and is never written or read here), cached by (body, seed, variant,
budget) under ``--cache`` (default ``~/.cache/npcskills/bodies``). A cached expert acts
bit-identically to the one the search returned.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymdrive  # sets the thread counts before numpy and torch load
import gymnasium as gym
import numpy as np
from gymdrive import Episode, play
from numpy.typing import NDArray

from npcskills.fileio import atomic_write_with

MAX_DELTAS = 8
"""Directions per ARS update (the zoo's ``n_delta`` where smaller)."""
POSTURE_WEIGHT = 0.1
"""Per-step weight of a posture variant's penalty (its unit: the expert's own standard
deviation of the feature); the forward reward is about the speed in m/s per step. At 0.5
the HalfCheetah variants gave up most of the pace (0.69 and 0.29 m/s against the expert's
1.70, budget 100,000); at 0.1 the penalty at the start (0.23 a step) is small beside the
forward reward."""
POSTURE_SHIFT = 1.5
"""A posture target: the expert's mean of the feature plus or minus this many of its own
standard deviations."""
DEFAULT_CACHE = Path("~/.cache/npcskills/bodies")
SEARCH_STEPS = 200
"""On a body that cannot fall, each candidate is scored on one episode of at most this many
steps (Gymnasium's limit is 1000): its reward a step is the same all along, and a fifth of
the cost per update gives five times the updates in the same budget (with 1000-step
episodes, 200,000 steps gave HalfCheetah 12 updates and 0.28 m/s; with 200, 100,000 gave
1.70). On a body that can fall the episode is Gymnasium's whole 1000 steps, as in the ARS
paper and the zoo: scored on 200 steps, Hopper's expert (2.20 m/s) fell near step 200 in
every 1000-step episode. Every expert is judged on 1000-step episodes (speed, falls)."""


def search_steps(body: Body, episode_steps: int = 1000) -> int:
    """The search's episode length for ``body`` (never above the episodes it will play)."""
    return min(episode_steps, episode_steps if body.falls else SEARCH_STEPS)


@dataclass(frozen=True)
class Body:
    """A Gymnasium MuJoCo body and the zoo's ARS settings for it."""

    name: str
    env_id: str
    learning_rate: float
    delta_std: float
    n_delta: int
    n_top: int
    alive_bonus_offset: float
    falls: bool  # the env ends an episode when the body falls (Hopper, Walker2d)


BODIES: dict[str, Body] = {b.name: b for b in (
    # rl-baselines3-zoo hyperparams/ars.yml, the -v3 entries (Swimmer: no normalisation there;
    # normalised here as for the others, one rule for every body). alive_bonus_offset: the
    # zoo's -1 for Hopper and Walker2d takes the healthy reward out. At a budget of 1e5 steps
    # (the zoo runs 7e6 and 7.5e7) Hopper's expert then runs 1.82 m/s and falls in 5 of 5
    # 1000-step episodes (after 315 steps on average); with the healthy reward kept (0) it
    # stands (0.05 m/s, no fall). Neither is an expert: Hopper needs a larger --budget

    Body("halfcheetah", "HalfCheetah-v5", 0.02, 0.03, 32, 4, 0.0, falls=False),
    Body("hopper", "Hopper-v5", 0.01, 0.025, 8, 4, -1.0, falls=True),
    Body("walker2d", "Walker2d-v5", 0.03, 0.025, 40, 30, -1.0, falls=True),
    Body("swimmer", "Swimmer-v5", 0.02, 0.01, 1, 1, 0.0, falls=False),
)}


def observation_names(env: gym.Env[Any, Any]) -> tuple[str, ...]:
    """Gymnasium's observation of these bodies, named from the model: ``qpos`` past the
    skipped root coordinates (the joint's name), then ``qvel`` (the joint's name + ``_vel``).
    Every joint of these models has one coordinate."""
    unwrapped = env.unwrapped
    structure = unwrapped.observation_structure  # type: ignore[attr-defined]
    model = unwrapped.model  # type: ignore[attr-defined]
    if set(structure) != {"skipped_qpos", "qpos", "qvel"} or model.nq != model.njnt:
        raise RuntimeError(f"{env.spec.id if env.spec else env}: observation laid out as "
                           f"{structure}, not qpos then qvel")
    joints = [model.joint(i).name for i in range(model.njnt)]
    skip = structure["skipped_qpos"]
    names = (*joints[skip:], *(f"{j}_vel" for j in joints))
    if len(names) != env.observation_space.shape[0]:  # type: ignore[index]
        raise RuntimeError(f"{len(names)} names for an observation of "
                           f"{env.observation_space.shape}")
    return names


def posture_names(env: gym.Env[Any, Any]) -> tuple[str, ...]:
    """The posture: the observation's positions (``qpos``: torso height and pitch where the
    body has them, joint angles)."""
    return observation_names(env)[: env.unwrapped.observation_structure["qpos"]]  # type: ignore[attr-defined]


def forward_velocity_name(env: gym.Env[Any, Any]) -> str:
    """The first joint's velocity: the root's slide along x (``info["x_velocity"]``)."""
    return f"{env.unwrapped.model.joint(0).name}_vel"  # type: ignore[attr-defined]


@dataclass(frozen=True)
class LinearExpert:
    """``a = clip(W clip((s - mean) / sqrt(var + eps), -clip_obs, clip_obs) + b, low, high)``:
    SB3's ``LinearPolicy`` behind ``VecNormalize``, in float64 numpy."""

    weight: NDArray[np.float64]  # (A, D)
    bias: NDArray[np.float64]  # (A,)
    obs_mean: NDArray[np.float64]  # (D,)
    obs_var: NDArray[np.float64]  # (D,)
    clip_obs: float
    epsilon: float
    low: NDArray[np.float64]  # (A,)
    high: NDArray[np.float64]  # (A,)

    def __call__(self, obs: NDArray[np.floating]) -> NDArray[np.float64]:
        x = np.clip((np.asarray(obs, np.float64) - self.obs_mean)
                    / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs)
        out: NDArray[np.float64] = np.clip(self.weight @ x + self.bias, self.low, self.high)
        return out

    def save(self, path: Path) -> None:
        arrays: dict[str, Any] = {k: np.asarray(getattr(self, k), np.float64) for k in _FIELDS}
        atomic_write_with(path, lambda f: np.savez(f, **arrays))

    @staticmethod
    def load(path: Path) -> LinearExpert:
        """A cached expert (``allow_pickle=False``); one that is not what :meth:`save` wrote
        is an error naming the file (delete it and the search runs again)."""
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _FIELDS if k not in z.files]
            if missing:
                raise RuntimeError(f"{path}: not a cached expert (no '{missing[0]}')")
            v = {k: np.asarray(z[k], np.float64) for k in _FIELDS}
        expert = LinearExpert(v["weight"], v["bias"], v["obs_mean"], v["obs_var"],
                              float(v["clip_obs"]), float(v["epsilon"]), v["low"], v["high"])
        a, d = expert.weight.shape if expert.weight.ndim == 2 else (-1, -1)
        if a < 1 or any(getattr(expert, k).shape != (n,) for k, n in (
                ("bias", a), ("obs_mean", d), ("obs_var", d), ("low", a), ("high", a))):
            raise RuntimeError(f"{path}: a cached expert's arrays do not fit one another")
        return expert


_FIELDS = ("weight", "bias", "obs_mean", "obs_var", "clip_obs", "epsilon", "low", "high")


class PostureReward(gym.Wrapper[Any, Any, Any, Any]):
    """The env's reward minus ``POSTURE_WEIGHT * ((obs[column] - target) / scale)^2``."""

    def __init__(self, env: gym.Env[Any, Any], column: int, target: float, scale: float):
        super().__init__(env)
        self.column, self.target, self.scale = column, target, scale

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        off = (float(obs[self.column]) - self.target) / self.scale
        return obs, float(reward) - POSTURE_WEIGHT * off * off, terminated, truncated, info


@dataclass(frozen=True)
class Variant:
    """``speed``, or a posture target on one observation column."""

    name: str
    column: int | None = None
    target: float = 0.0
    scale: float = 1.0


SPEED = Variant("speed")


def posture_variants(env: gym.Env[Any, Any], expert: LinearExpert, seeds: Sequence[int],
                     steps: int) -> list[Variant]:
    """Two other postures, the same rule for every body: the torso's pitch (``rooty``; the
    swimmer's body angle, its one root rotation) held higher, and the first joint's angle
    held lower, each by :data:`POSTURE_SHIFT` of the expert's own standard deviation over
    its episodes from ``seeds``."""
    names = observation_names(env)
    posture = posture_names(env)
    pitch = "rooty" if "rooty" in posture else posture[0]
    joint = action_joint(env)
    states = np.concatenate([play(env, s, steps, lambda _, o: expert(o)).states for s in seeds])
    out = []
    for name, sign in ((pitch, 1.0), (joint, -1.0)):
        col = names.index(name)
        mean, std = float(states[:, col].mean()), max(float(states[:, col].std()), 1e-3)
        out.append(Variant(f"{name}{'+' if sign > 0 else '-'}{POSTURE_SHIFT:g}sd", col,
                           round(mean + sign * POSTURE_SHIFT * std, 6), round(std, 6)))
    return out


def action_joint(env: gym.Env[Any, Any]) -> str:
    """The joint the first actuator drives."""
    model = env.unwrapped.model  # type: ignore[attr-defined]
    return str(model.joint(int(model.actuator_trnid[0, 0])).name)


def cache_path(cache: Path, body: Body, seed: int, variant: Variant, budget: int,
               steps: int = SEARCH_STEPS, at: int | None = None) -> Path:
    tag = variant.name if variant.column is None else f"{variant.name}@{variant.target:g}"
    tail = f"-steps{steps}" + ("" if at is None else f"-at{at}")
    return cache.expanduser() / f"{body.name}-{settings_tag(body)}" / (
        f"{tag}-seed{seed}-budget{budget}{tail}.npz")


def settings_tag(body: Body) -> str:
    """A short hash of everything else a search depends on: a change of the body's ARS
    settings or of this module's search rules is a new cache folder, never a stale hit."""
    text = repr((body, MAX_DELTAS, SEARCH_STEPS, POSTURE_WEIGHT, POSTURE_SHIFT))
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def find_expert(body: Body, seed: int, budget: int, cache: Path, variant: Variant = SPEED,
                start: LinearExpert | None = None, checkpoints: Sequence[int] = (),
                steps: int = SEARCH_STEPS) -> tuple[LinearExpert, list[LinearExpert]]:
    """The search's result and its policies after ``checkpoints`` env steps, from the cache
    when all are there, else searched (and cached)."""
    paths = [cache_path(cache, body, seed, variant, budget, steps)]
    paths += [cache_path(cache, body, seed, variant, budget, steps, at) for at in checkpoints]
    if all(p.is_file() for p in paths):
        experts = [LinearExpert.load(p) for p in paths]
        return experts[0], experts[1:]
    final, early = search(body, seed, budget, variant, start, checkpoints, steps)
    for path, expert in zip(paths, [final, *early]):
        path.parent.mkdir(parents=True, exist_ok=True)
        expert.save(path)
    return LinearExpert.load(paths[0]), [LinearExpert.load(p) for p in paths[1:]]


def search(body: Body, seed: int, budget: int, variant: Variant = SPEED,
           start: LinearExpert | None = None, checkpoints: Sequence[int] = (),
           steps: int = SEARCH_STEPS) -> tuple[LinearExpert, list[LinearExpert]]:
    """ARS for ``budget`` env steps, each candidate scored on an episode of at most ``steps``
    (:data:`SEARCH_STEPS`); ``start``: begin at its weights and normalisation, not zero."""
    import torch
    from sb3_contrib import ARS
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)

    def make() -> gym.Env[Any, Any]:
        env = gymdrive.make_env(body.env_id, steps)
        if variant.column is not None:
            env = PostureReward(env, variant.column, variant.target, variant.scale)
        return env

    venv = VecNormalize(DummyVecEnv([make]), norm_obs=True, norm_reward=False)
    n_delta = min(body.n_delta, MAX_DELTAS)
    n_top = max(1, round(body.n_top * n_delta / body.n_delta))
    model = ARS("LinearPolicy", venv, n_delta=n_delta, n_top=n_top,
                learning_rate=body.learning_rate, delta_std=body.delta_std,
                alive_bonus_offset=body.alive_bonus_offset, seed=seed, device="cpu")
    if start is not None:
        _start_from(model, venv, start)
    early: list[LinearExpert] = []
    pending = sorted(checkpoints)

    class Checkpoints(BaseCallback):  # type: ignore[misc]
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:  # after each update's candidates were played
            while pending and self.num_timesteps >= pending[0]:
                pending.pop(0)
                early.append(_expert(model, venv))

    model.learn(budget, callback=Checkpoints())
    while pending:  # a checkpoint past the budget: the final policy
        pending.pop(0)
        early.append(_expert(model, venv))
    return _expert(model, venv), early


def _expert(model: Any, venv: Any) -> LinearExpert:
    weight = model.policy.action_net[0].weight.detach().double().numpy().copy()
    bias_param = getattr(model.policy.action_net[0], "bias", None)
    bias = (np.zeros(weight.shape[0]) if bias_param is None
            else bias_param.detach().double().numpy().copy())
    rms = venv.obs_rms
    space = venv.action_space
    return LinearExpert(weight, bias, np.array(rms.mean, np.float64), np.array(rms.var, np.float64),
                        float(venv.clip_obs), float(venv.epsilon),
                        space.low.astype(np.float64), space.high.astype(np.float64))


def _start_from(model: Any, venv: Any, start: LinearExpert) -> None:
    import torch

    with torch.no_grad():
        model.policy.action_net[0].weight.copy_(torch.from_numpy(start.weight))
    model.weights = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach()
    venv.obs_rms.mean = start.obs_mean.copy()
    venv.obs_rms.var = start.obs_var.copy()
    venv.obs_rms.count = 1e6  # the expert's statistics, not a fresh estimate


def rollout(env: gym.Env[Any, Any], player: Any, seed: int, steps: int, noise: float = 0.0,
            rng: np.random.Generator | None = None) -> Episode:
    """``player(obs)`` from ``env.reset(seed=seed)``, with Gaussian action noise of std
    ``noise`` from ``rng`` (clipped to the bounds); ``player`` None: uniform random actions."""
    generator = rng if rng is not None else np.random.default_rng(seed)
    space = env.action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)  # type: ignore[attr-defined]

    def choose(_: int, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        a = generator.uniform(low, high) if player is None else player(obs)
        if noise > 0:
            a = a + generator.normal(0.0, noise, a.shape)
        out: NDArray[np.float64] = np.clip(a, low, high)
        return out

    return play(env, seed, steps, choose)


def speed_and_falls(episodes: Sequence[Episode]) -> dict[str, Any]:
    """Mean forward speed over the episodes (each episode's mean), and how many fell."""
    return {"forward_speed": round(float(np.mean([e.speed for e in episodes])), 3),
            "falls": int(sum(e.terminated for e in episodes)),
            "steps_mean": round(float(np.mean([len(e.actions) for e in episodes])), 1)}

