"""The shape of a scripted behaviour.

A behaviour is a factory ``(env, rng) -> Controller``; the controller is built once per
episode, after ``env.reset``, and then maps observations to actions. All of its randomness
comes from ``rng``, so a behaviour is deterministic given the seed that made ``rng``.
Controllers may read the unwrapped environment's state (they are scripts, not learners),
but must not change it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from npcskills.envs.base import Action, CharacterEnv, Obs


class Controller(Protocol):
    """Maps the current observation to an action in [-1, 1]."""

    def act(self, obs: Obs) -> Action: ...


BehaviourFactory = Callable[[CharacterEnv, np.random.Generator], Controller]


class RandomController:
    """Random actions, smoothed (an Ornstein-Uhlenbeck-like filter) so that a random episode
    moves the character around instead of making it vibrate in place."""

    def __init__(self, env: CharacterEnv, rng: np.random.Generator, smoothing: float = 0.8) -> None:
        self._rng = rng
        self._smoothing = smoothing
        self._dim = len(env.action_names)
        self._a = rng.uniform(-1.0, 1.0, self._dim)

    def act(self, obs: Obs) -> Action:
        noise = self._rng.uniform(-1.0, 1.0, self._dim)
        self._a = self._smoothing * self._a + (1.0 - self._smoothing) * noise * 2.0
        return np.clip(self._a, -1.0, 1.0).astype(np.float32)
