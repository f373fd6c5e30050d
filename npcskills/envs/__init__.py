"""The characters, and their registration with Gymnasium.

Importing this module registers every character's id (``npcskills/Runner-v0`` ...) with
Gymnasium; ``gymnasium.make("npcskills.envs:npcskills/Runner-v0")`` imports it for you.
The character modules themselves (and so pymunk and mujoco) load only when used.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym

from npcskills.envs.base import CharacterEnv
from npcskills.errors import UserError

# name -> "module:Class"; the class attributes (names, dt, time limit) are read on import.
_ENTRY_POINTS: dict[str, str] = {
    "runner": "npcskills.envs.runner:RunnerEnv",
    "walker": "npcskills.envs.walker:WalkerEnv",
    "quadruped": "npcskills.envs.quadruped:QuadrupedEnv",
}
# Time limits, kept here so that registration needs no import of the character modules.
_MAX_EPISODE_STEPS: dict[str, int] = {"runner": 200, "walker": 500, "quadruped": 500}

CHARACTER_NAMES: tuple[str, ...] = tuple(_ENTRY_POINTS)


def character_class(name: str) -> type[CharacterEnv]:
    """The environment class of character ``name`` (UserError if there is none)."""
    if name not in _ENTRY_POINTS:
        raise UserError(f"unknown character '{name}'; known: {', '.join(CHARACTER_NAMES)}")
    module_name, class_name = _ENTRY_POINTS[name].split(":")
    cls: type[CharacterEnv] = getattr(importlib.import_module(module_name), class_name)
    return cls


def env_id(name: str) -> str:
    """The Gymnasium id of character ``name``."""
    return f"npcskills/{name.capitalize()}-v0"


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
