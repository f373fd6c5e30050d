"""The characters, and their registration with Gymnasium (the table of them:
:mod:`npcskills.characters`).

Importing this module registers every character's id (``npcskills/Runner-v0`` ...) with
Gymnasium; ``gymnasium.make("npcskills.envs:npcskills/Runner-v0")`` imports it for you.
The character modules themselves (and so pymunk and mujoco) load only when used.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from npcskills.characters import ENTRY_POINTS as _ENTRY_POINTS
from npcskills.characters import MAX_EPISODE_STEPS as _MAX_EPISODE_STEPS
from npcskills.characters import character_class, env_id, names
from npcskills.envs.base import CharacterEnv

__all__ = ["CHARACTER_NAMES", "CharacterEnv", "character_class", "env_id", "make", "names"]

CHARACTER_NAMES: tuple[str, ...] = names()


def make(name: str, **kwargs: Any) -> gym.Env:  # type: ignore[type-arg]
    """``gymnasium.make`` for a character by short name, time limit included."""
    character_class(name)  # a clear error for an unknown name
    return gym.make(env_id(name), disable_env_checker=True, **kwargs)


for _name, _entry in _ENTRY_POINTS.items():
    if env_id(_name) not in gym.registry:
        gym.register(
            id=env_id(_name),
            entry_point=_entry,
            max_episode_steps=_MAX_EPISODE_STEPS[_name],
        )
