"""The built-in characters by name: where each one's class lives, its time limit, its id.

The one table of the characters, read by the data formats and the config (which must know
the names without registering anything) and by :mod:`npcskills.envs`, whose import registers
every id with Gymnasium. A character's module (and so pymunk or mujoco) loads only when
:func:`character_class` is asked for it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from npcskills.errors import UserError

if TYPE_CHECKING:  # the class's module is npcskills.envs, whose import registers the ids
    from npcskills.envs.base import CharacterEnv

ENTRY_POINTS: dict[str, str] = {
    "runner": "npcskills.envs.runner:RunnerEnv",
    "walker": "npcskills.envs.walker:WalkerEnv",
    "quadruped": "npcskills.envs.quadruped:QuadrupedEnv",
}
"""Name -> "module:Class"; the class attributes (names, dt, time limit) are read on import."""
MAX_EPISODE_STEPS: dict[str, int] = {"runner": 200, "walker": 500, "quadruped": 500}
"""Time limits, kept here so that registration needs no import of the character modules."""


def names() -> tuple[str, ...]:
    """Every character's name, read now (a recipe may add one at run time)."""
    return tuple(ENTRY_POINTS)


def character_class(name: str) -> type[CharacterEnv]:
    """The environment class of character ``name`` (UserError if there is none)."""
    if name not in ENTRY_POINTS:
        raise UserError(f"unknown character '{name}'; known: {', '.join(names())}")
    module_name, class_name = ENTRY_POINTS[name].split(":")
    cls: type[CharacterEnv] = getattr(importlib.import_module(module_name), class_name)
    return cls


def env_id(name: str) -> str:
    """The Gymnasium id of character ``name``."""
    return f"npcskills/{name.capitalize()}-v0"
