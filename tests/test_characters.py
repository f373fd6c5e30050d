"""Every character, through one shared set of checks (names, spaces, seeding, check_env)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import npcskills.envs as envs
from npcskills.behaviours import behaviour_factory, behaviour_names, style_names
from npcskills.data.collect import episode_seeds

CHARACTERS = list(envs.CHARACTER_NAMES)


@pytest.mark.parametrize("name", CHARACTERS)
def test_passes_gymnasium_check_env(name: str) -> None:
    env = gym.make(envs.env_id(name))
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("name", CHARACTERS)
def test_names_spaces_and_time_limit(name: str) -> None:
    cls = envs.character_class(name)
    env = envs.make(name)
    assert env.observation_space.shape == (len(cls.observation_names),)
    assert env.action_space.shape == (len(cls.action_names),)
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    assert len(set(cls.observation_names)) == len(cls.observation_names)
    assert env.spec is not None and env.spec.max_episode_steps is not None
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and "task_metric" in info
    steps, truncated, terminated = 0, False, False
    while not (truncated or terminated):
        obs, _, terminated, truncated, info = env.step(np.zeros(len(cls.action_names), np.float32))
        steps += 1
    assert "task_metric" in info
    if truncated:  # the time limit shows as truncation, never as terminal
        assert steps == env.spec.max_episode_steps and not terminated
    env.close()


@pytest.mark.parametrize("name", CHARACTERS)
def test_same_seed_same_episode_other_seed_other_start(name: str) -> None:
    def rollout(seed: int) -> np.ndarray:
        env = envs.make(name)
        obs, _ = env.reset(seed=seed)
        controller = behaviour_factory(name, "expert")(env.unwrapped, np.random.default_rng(seed))
        states = [obs]
        for _ in range(40):
            obs, _, term, trunc, _ = env.step(controller.act(obs))
            states.append(obs)
            if term or trunc:
                break
        env.close()
        return np.stack(states)

    a, b, c = rollout(1), rollout(1), rollout(2)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize("name", CHARACTERS)
def test_every_behaviour_acts_within_bounds(name: str) -> None:
    assert len(style_names(name)) >= 4
    env = envs.make(name)
    for behaviour in behaviour_names(name):
        if behaviour == "mixed":
            continue
        env_seed, rng = episode_seeds(0, 0)
        obs, _ = env.reset(seed=env_seed)
        controller = behaviour_factory(name, behaviour)(env.unwrapped, rng)
        for _ in range(10):
            action = controller.act(obs)
            assert action.shape == env.action_space.shape and action.dtype == np.float32
            assert np.all(np.abs(action) <= 1.0), behaviour
            obs, *_ = env.step(action)
    env.close()


@pytest.mark.parametrize("name", CHARACTERS)
def test_renders_rgb_frames(name: str) -> None:
    if name == "quadruped":
        pytest.importorskip("OpenGL", reason="MuJoCo rendering needs PyOpenGL")
    env = envs.make(name, render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as exc:  # headless GL may be missing on a bare machine
        if name == "quadruped":
            pytest.skip(f"no headless OpenGL here: {exc}")
        raise
    assert isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.dtype == np.uint8 and frame.std() > 0  # not a blank image
    env.close()
