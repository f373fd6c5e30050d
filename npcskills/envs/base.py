"""What every npcskills character shares.

A character is a ``gymnasium.Env`` whose observation features and actions have names.
The names are part of the API: expert traces, datasets and exported policies refer to
features by name, so renaming or reordering one is a breaking change (bump the version
in the registered id, ``npcskills.envs``).

Conventions (Gymnasium's, see ``gymnasium/envs/mujoco/hopper_v5.py``):
- observations are float32 vectors in the order of ``observation_names``;
- actions are float32 vectors in [-1, 1], in the order of ``action_names``;
- ``terminated`` means failure (a fall); the runner has none and never terminates;
  the time limit is Gymnasium's ``TimeLimit`` wrapper, so it shows as ``truncated``;
- randomness comes only from ``self.np_random``;
- ``info["task_metric"]`` holds the character's task metric for the episode so far
  (``task_metric_name`` says which), so its value at the last step is the episode's figure.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

Obs = NDArray[np.float32]
Action = NDArray[np.float32]


class CharacterEnv(gym.Env[Obs, Action]):
    """Base class of the characters: names, spaces and the metadata the data files carry."""

    name: ClassVar[str]
    """Short name used on the command line and in files (``runner``)."""
    observation_names: ClassVar[tuple[str, ...]]
    action_names: ClassVar[tuple[str, ...]]
    control_dt: ClassVar[float]
    """Seconds of simulated time per ``step``."""
    task_metric_name: ClassVar[str]
    style_features: ClassVar[tuple[str, ...]] = ()
    """A few features that tell styles apart at a glance (for tables and plots)."""
    speed_feature: ClassVar[str | None] = None
    """For ``forward_speed`` characters: the feature whose mean over an episode is its task
    metric when only states are known (expert traces)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(len(self.observation_names),), dtype=np.float32
        )
        self.action_space = gym.spaces.Box(
            -1.0, 1.0, shape=(len(self.action_names),), dtype=np.float32
        )

    @classmethod
    def feature_index(cls, names: list[str] | tuple[str, ...]) -> NDArray[np.int64]:
        """Column indices of ``names`` in the observation vector (KeyError if unknown)."""
        lookup = {n: i for i, n in enumerate(cls.observation_names)}
        return np.array([lookup[n] for n in names], dtype=np.int64)

    @classmethod
    def trace_task_metric(cls, names: tuple[str, ...], states: NDArray[np.float32]) -> float | None:
        """The task metric of one recorded episode given its states (T, F) only; None when the
        trace does not carry the features it needs."""
        if cls.speed_feature is None or cls.speed_feature not in names:
            return None
        return float(states[:, names.index(cls.speed_feature)].mean())

    @classmethod
    def traces_task_metric(cls, traces: Any) -> float | None:
        """The mean over recorded episodes of :meth:`trace_task_metric` (``traces``: an
        ``ExpertTraces``); None when no episode carries the features it needs."""
        ids = traces.episode_ids
        per_episode = [
            cls.trace_task_metric(traces.feature_names, traces.observations[ids == i])
            for i in np.unique(ids)
        ]
        known = [m for m in per_episode if m is not None]
        return float(np.mean(known)) if known else None

    def simulate(self, action: Action) -> None:
        """Advance the physics by one control step under ``action``, and nothing else.

        ``step`` is ``simulate`` plus building the observation, reward and info; the
        throughput benchmark times ``simulate`` alone as the raw physics rate.
        """
        raise NotImplementedError
