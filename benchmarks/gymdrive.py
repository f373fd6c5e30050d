"""What the Gymnasium body benchmarks share: episodes played in a Gymnasium env, exported
skills driven through :mod:`npcskills.runtime` alone, and their per-episode figures.

Used by ``gymnasium_body.py`` (HalfCheetah, scripted gaits) and ``bodies.py`` (the suite of
four bodies, experts from a library). Importing it pins the BLAS and OpenMP pools to one
thread (each benchmark runs on one core of a shared machine).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from npcskills.evaluate.metrics import identifiability  # noqa: E402
from npcskills.runtime import SkillController, SkillPolicy, SkillSet  # noqa: E402


@dataclass
class Episode:
    """One episode: ``states`` (T+1, D) from the reset on, ``actions`` (T, A), the forward
    speeds ``info["x_velocity"]`` (T,), and whether it ended on a terminal state (a fall)."""

    states: NDArray[np.float64]
    actions: NDArray[np.float64]
    x_velocity: NDArray[np.float64]
    terminated: bool = False

    @property
    def speed(self) -> float:
        return float(self.x_velocity.mean())


Choose = Callable[[int, NDArray[np.float64]], NDArray[Any]]
"""``choose(t, obs)``: the action at step ``t`` of an episode from the current observation."""


def _mujoco_warning(message: str) -> None:
    """MuJoCo's warnings, except its note that Gymnasium's half_cheetah.xml uses the
    deprecated ``settotalmass`` (not ours to fix; by default MuJoCo prints it and appends it
    to ``MUJOCO_LOG.TXT`` in the working directory on every model compile)."""
    if "settotalmass" not in message:
        warnings.warn(f"MuJoCo: {message}", stacklevel=2)


def make_env(env_id: str, steps: int, **kwargs: Any) -> gym.Env[Any, Any]:
    """``gym.make(env_id)`` with a time limit of ``steps`` control steps."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_mujoco_warning)
    try:
        return gym.make(env_id, max_episode_steps=steps, **kwargs)
    finally:
        mujoco.set_mju_user_warning(previous)


def action_names(env: gym.Env[Any, Any]) -> tuple[str, ...]:
    """The model's actuator names (a nameless actuator: its joint's name)."""
    model = env.unwrapped.model  # type: ignore[attr-defined]
    names = []
    for i in range(model.nu):
        name = model.actuator(i).name
        if not name:
            name = model.joint(int(model.actuator_trnid[i, 0])).name
        names.append(name)
    return tuple(names)


def play(env: gym.Env[Any, Any], seed: int, steps: int, choose: Choose) -> Episode:
    """One episode from ``env.reset(seed=seed)``, at most ``steps`` steps."""
    obs, _ = env.reset(seed=seed)
    states, actions, vx = [np.asarray(obs, np.float64)], [], []
    terminated = truncated = False
    for t in range(steps):
        a = np.asarray(choose(t, states[-1]), np.float64)
        obs, _, terminated, truncated, info = env.step(a.astype(np.float32))
        states.append(np.asarray(obs, np.float64))
        actions.append(a)
        vx.append(float(info["x_velocity"]))
        if terminated or truncated:
            break
    return Episode(np.array(states), np.array(actions), np.array(vx), bool(terminated))


def drive(export_dir: Path, env: gym.Env[Any, Any], obs_names: Sequence[str],
          seeds: Sequence[int], steps: int) -> list[list[Episode]]:
    """Every exported skill in ``env``, through onnxruntime and the assets' metadata alone:
    the controller picks the features the asset names out of Gymnasium's observation (named
    by ``obs_names``) and stacks its ``obs.history`` frames; the actions are put in the env's
    actuator order by name. Returns, per skill, one episode per seed."""
    env_actions = action_names(env)
    return [drive_skill(policy, env, obs_names, env_actions, seeds, steps)
            for policy in SkillSet.load(export_dir).skills]


def drive_skill(policy: SkillPolicy, env: gym.Env[Any, Any], obs_names: Sequence[str],
                env_actions: Sequence[str], seeds: Sequence[int], steps: int) -> list[Episode]:
    order = _action_order(str(policy.path), policy.action_names, env_actions)
    return drive_controller(policy.controller(1, obs_names), order, env, seeds, steps)


def drive_torch(run_dir: Path, env: gym.Env[Any, Any], obs_names: Sequence[str],
                seeds: Sequence[int], steps: int) -> list[list[Episode]]:
    """Every skill's torch policy, the reference the export's parity gate compares with
    (:func:`npcskills.exporters.onnx.torch_reference`, scaled to the action bounds as the
    native asset is), through the same :class:`~npcskills.runtime.SkillController`: what
    the skills do when the gate refused the export."""
    from npcskills.exporters.parity import torch_reference

    from npcskills.rundir import load_completed

    run = load_completed(run_dir)
    saved = run.policies
    frames = saved.policy_features or saved.observation_names
    order = _action_order(str(run_dir), saved.action_names, action_names(env))
    low, high = saved.action_low, saved.action_high
    out = []
    for z in range(saved.skills):
        def act(stacked: NDArray[np.float32], z: int = z) -> NDArray[np.float32]:
            unit = torch_reference(run, stacked.astype(np.float32))[z]  # (B, A) in [-1, 1]
            scaled: NDArray[np.float32] = low + (unit + 1.0) / 2.0 * (high - low)
            return scaled

        controller = SkillController(act, frames, saved.history, 1, obs_names, str(run_dir))
        out.append(drive_controller(controller, order, env, seeds, steps))
    return out


def _action_order(where: str, names: Sequence[str], env_actions: Sequence[str]) -> list[int]:
    """The policy's action column for each of the env's actuators, by name."""
    missing = sorted(set(env_actions) - set(names))
    if missing:
        raise RuntimeError(f"{where}: the policy has no action {missing[0]}")
    return [list(names).index(n) for n in env_actions]


def drive_controller(controller: SkillController, order: Sequence[int], env: gym.Env[Any, Any],
                     seeds: Sequence[int], steps: int) -> list[Episode]:
    """One episode per seed; the controller's history is zero-filled at each start."""
    columns = list(order)

    def choose(_: int, obs: NDArray[np.float64]) -> NDArray[np.float32]:
        action: NDArray[np.float32] = controller(obs.astype(np.float32))[columns]
        return action

    episodes = []
    for seed in seeds:
        controller.reset()
        episodes.append(play(env, seed, steps, choose))
    return episodes


def normalised_means(episodes: Sequence[Sequence[Episode]], columns: list[int],
                     mean: NDArray[np.floating], std: NDArray[np.floating]) -> list[NDArray[Any]]:
    """Per skill (E, |Dv|): each episode's mean diversity features, in offline stds."""
    return [np.array([(e.states[:, columns].mean(axis=0) - mean) / std for e in skill])
            for skill in episodes]


def skill_identifiability(episodes: Sequence[Sequence[Episode]], columns: list[int],
                          mean: NDArray[np.floating], std: NDArray[np.floating]) -> float | None:
    """:func:`npcskills.evaluate.metrics.identifiability` on each episode's mean diversity
    features, in the offline data's standard deviations."""
    found: float | None = identifiability(normalised_means(episodes, columns, mean, std))
    return found


def print_json(result: dict[str, Any]) -> None:
    """A benchmark's result on stdout (it is also in its ``OUT/result.json``)."""
    json.dump(result, sys.stdout, indent=2)
    print()
