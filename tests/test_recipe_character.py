"""docs/architecture.md, "Add a character", followed for real: a one-dimensional slider.

The recipe's files, stood in for here by this one test module: the environment class
(``npcskills/envs/slider.py``), its two entries in ``npcskills/characters.py`` (entry
point and time limit), and its behaviours (``npcskills/behaviours/slider.py``: ``EXPERT``
and ``STYLES``). Nothing else changes: collection, training, export and the runtime take
the new character by name.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from test_training import write_config

from npcskills import characters, envs
from npcskills.envs.base import Action, CharacterEnv, Obs


class SliderEnv(CharacterEnv):
    """A point on a line pushed by a force against drag; the task metric is its speed."""

    name = "slider"
    observation_names = ("x", "v")
    action_names = ("force",)
    control_dt = 0.05
    task_metric_name = "forward_speed"
    speed_feature = "v"
    style_features = ("v",)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Obs, dict[str, Any]]:
        super().reset(seed=seed)
        self._state = np.array([0.0, self.np_random.uniform(-0.1, 0.1)])
        self._speeds: list[float] = []
        return self._obs(), {"task_metric": 0.0}

    def simulate(self, action: Action) -> None:
        force = float(np.clip(action[0], -1.0, 1.0))
        self._state[1] += self.control_dt * (4.0 * force - 2.0 * self._state[1])
        self._state[0] += self.control_dt * self._state[1]

    def step(self, action: Action) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        self.simulate(action)
        self._speeds.append(float(self._state[1]))
        return self._obs(), float(self._state[1]), False, False, {
            "task_metric": float(np.mean(self._speeds))
        }

    def render(self) -> Any:
        return np.zeros((16, 16, 3), dtype=np.uint8)

    def _obs(self) -> Obs:
        return self._state.astype(np.float32)


class _Push:
    def __init__(self, level: float, rng: np.random.Generator) -> None:
        self.level, self.rng = level, rng

    def act(self, obs: Obs) -> Action:
        return np.array([self.level + 0.05 * self.rng.standard_normal()], dtype=np.float32)


# the behaviours module's contract: EXPERT and STYLES
EXPERT = lambda env, rng: _Push(0.8, rng)  # noqa: E731
STYLES = {"gentle": lambda env, rng: _Push(0.3, rng), "back": lambda env, rng: _Push(-0.5, rng)}


@pytest.fixture
def slider(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(characters.ENTRY_POINTS, "slider", f"{__name__}:SliderEnv")
    monkeypatch.setitem(characters.MAX_EPISODE_STEPS, "slider", 40)
    monkeypatch.setattr(envs, "CHARACTER_NAMES", (*envs.CHARACTER_NAMES, "slider"))
    monkeypatch.setitem(sys.modules, "npcskills.behaviours.slider", sys.modules[__name__])
    if envs.env_id("slider") not in gym.registry:
        gym.register(id=envs.env_id("slider"), entry_point=SliderEnv, max_episode_steps=40)


def test_recipe_add_a_character(slider: None, tmp_path: Path, run_cli: Any) -> None:
    from npcskills.exporters.onnx import export

    from npcskills.rollout import run_episodes
    from npcskills.runtime import SkillSet
    from npcskills.train.lifecycle import train

    config = write_config(
        tmp_path / "c.yaml", tmp_path / "cache", character="slider",
        expert_features=["v"], diversity_features=["v"], policy_steps=300,
    )
    result = train(config, out=tmp_path / "run", quiet=True)
    assert result.summary["env"] == "slider"
    exported = export(result.run_dir, tmp_path / "onnx")
    skills = SkillSet.load(exported.out)
    assert skills.env_name == "slider" and skills.observation_names == ("x", "v")
    episodes = run_episodes("slider", skills[0], 2, seed=0)
    assert all(len(e.actions) == 40 and np.isfinite(e.observations).all() for e in episodes)
    code, out, err = run_cli("envs")
    assert code == 0 and "slider" in out, err
