"""The scripted behaviours that fill datasets, by character.

For every character: ``expert`` (what the demo expert traces are made of; it stands in for
a human player), the character's named *styles* (different routes or gaits that a good skill
set could rediscover), ``random`` (smoothed random actions) and ``mixed``, the default
offline dataset: per episode, one behaviour drawn with the weights of :data:`MIXED_WEIGHTS`:
mostly styles and random play, with a small unlabeled share of expert episodes so that the
offline data covers the expert's states (docs/method.md, "Coverage").
"""

from __future__ import annotations

import importlib

import numpy as np

from npcskills.behaviours.base import BehaviourFactory, Controller, RandomController
from npcskills.envs import character_class
from npcskills.errors import UserError

MIXED = "mixed"
MIXED_WEIGHTS = {"expert": 0.05, "styles": 0.65, "random": 0.30}
"""Shares of episodes in a ``mixed`` dataset; the styles share is split evenly among them."""


def _module_behaviours(character: str) -> tuple[BehaviourFactory, dict[str, BehaviourFactory]]:
    character_class(character)  # a clear error for an unknown character
    module = importlib.import_module(f"npcskills.behaviours.{character}")
    return module.EXPERT, module.STYLES


def style_names(character: str) -> list[str]:
    """The names of ``character``'s styles."""
    return list(_module_behaviours(character)[1])


def behaviour_names(character: str) -> list[str]:
    """Every behaviour that ``collect`` accepts for ``character``."""
    return ["expert", *style_names(character), "random", MIXED]


def behaviour_factory(character: str, name: str) -> BehaviourFactory:
    """The factory of one concrete (non-mixed) behaviour."""
    expert, styles = _module_behaviours(character)
    if name == "expert":
        return expert
    if name == "random":
        return RandomController
    if name in styles:
        return styles[name]
    raise UserError(
        f"unknown behaviour '{name}' for {character}; known: "
        + ", ".join(behaviour_names(character))
    )


def mixed_episode_behaviours(character: str, episodes: int, rng: np.random.Generator) -> list[str]:
    """The concrete behaviour of each episode of a ``mixed`` dataset.

    Shares are allocated exactly (largest remainder), then shuffled, so a small dataset still
    holds its expert episodes; at least one expert episode whenever ``episodes >= 2``.
    """
    styles = style_names(character)
    names = ["expert", *styles, "random"]
    weights = np.array(
        [MIXED_WEIGHTS["expert"]]
        + [MIXED_WEIGHTS["styles"] / len(styles)] * len(styles)
        + [MIXED_WEIGHTS["random"]]
    )
    quota = weights * episodes
    counts = np.floor(quota).astype(int)
    for i in np.argsort(-(quota - counts), kind="stable")[: episodes - counts.sum()]:
        counts[i] += 1
    if episodes >= 2 and counts[0] == 0:
        counts[0], counts[int(np.argmax(counts))] = 1, counts[int(np.argmax(counts))] - 1
    labels = [name for name, n in zip(names, counts) for _ in range(n)]
    return [labels[i] for i in rng.permutation(len(labels))]


__all__ = [
    "BehaviourFactory",
    "Controller",
    "MIXED",
    "behaviour_factory",
    "behaviour_names",
    "mixed_episode_behaviours",
    "style_names",
]
