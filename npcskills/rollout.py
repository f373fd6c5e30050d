"""Run a policy in its character's simulator: the one rollout loop that evaluation, the
headless demos and the benchmarks share. numpy only (no torch), so a torch policy or an ONNX
session can drive it. (Scripted controllers need their own environment: ``data.collect``.)

A policy here is either ``act(obs) -> actions`` on a batch of the character's full
observations ``(B, D)`` (a stateless controller: random play, a scripted test policy), or a
skill with a ``controller(npcs, observation_names)`` method (:class:`SkillSource`: an exported
asset, the evaluation's torch policy), which the loop asks for one
:class:`~npcskills.runtime.SkillController` per call. The controller feeds the skill only
its ``policy_features``, stacked over its ``history`` (zero-filled at every episode's
start), out of the full observation. Actions come out ``(B, A)`` in the character's units.
Episodes of one call run side by side (one environment each), so the policy sees one batch
of the episodes still running per control step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from npcskills import envs
from npcskills.data.collect import episode_seeds

BatchPolicy = Callable[[NDArray[np.float32]], NDArray[np.float32]]


Controller = Callable[[NDArray[np.float32], Sequence[int]], NDArray[np.float32]]
"""(observations of the running episodes, their indices) -> actions."""


@runtime_checkable
class SkillSource(Protocol):
    """A skill that reads its own features and history: it makes a controller per rollout."""

    def controller(self, npcs: int, observation_names: Sequence[str]) -> Any: ...


@dataclass
class Episode:
    """One rollout; ``observations`` holds every visited state, the last one included."""

    observations: NDArray[np.float32]  # (T + 1, D)
    actions: NDArray[np.float32]  # (T, A)
    task_metric: float
    fell: bool
    info: dict[str, Any]  # the last step's info
    frames: list[NDArray[np.uint8]] = field(default_factory=list)  # (H, W, 3) each


def run_episodes(
    character: str,
    policy: BatchPolicy | SkillSource,
    episodes: int,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    render: bool = False,
    frame_every: int = 1,
    max_frames: int | None = None,
    stream: int = 0,
) -> list[Episode]:
    """``episodes`` rollouts of ``policy`` from the character's initial-state distribution.

    Episode ``i`` resets with the same seed as episode ``i`` of a collection with ``seed``
    (``npcskills.data.collect.episode_seeds``), so two policies evaluated with one seed start
    from the same states. With ``render``, every ``frame_every``-th frame is kept (at most
    ``max_frames`` per episode). A nonzero ``stream`` starts the episodes from another family
    of seeds (``episode_seeds``), which no evaluation seed reaches.
    """
    act = _controller(policy, episodes, envs.character_class(character).observation_names)
    kwargs = dict(env_kwargs or {})
    if render:
        kwargs["render_mode"] = "rgb_array"
    pool = [envs.make(character, **kwargs) for _ in range(episodes)]
    try:
        obs = np.stack(
            [env.reset(seed=episode_seeds(seed, i, stream)[0])[0] for i, env in enumerate(pool)]
        )
        tracks = _Tracks.start(obs)
        live = list(range(episodes))
        step = 0
        while live:
            if render and step % frame_every == 0:
                tracks.keep_frames(pool, live, max_frames)
            batch = np.stack([tracks.states[i][-1] for i in live]).astype(np.float32)
            actions = np.asarray(act(batch, live), dtype=np.float32)
            live = tracks.step(pool, live, actions)
            step += 1
        return tracks.episodes()
    finally:
        for env in pool:
            env.close()


@dataclass
class _Tracks:
    """What each episode of one :func:`run_episodes` call has visited so far (index i: the
    i-th episode)."""

    states: list[list[NDArray[np.float32]]]  # per episode, (D,) each, the reset state first
    acts: list[list[NDArray[np.float32]]]  # per episode, (A,) each
    frames: list[list[NDArray[np.uint8]]]  # per episode, (H, W, 3) each
    infos: list[dict[str, Any]]  # per episode, the last step's info
    fell: list[bool]

    @classmethod
    def start(cls, obs: NDArray[np.float32]) -> _Tracks:
        """From the reset states ``obs`` (B, D)."""
        n = len(obs)
        return cls([[o] for o in obs], [[] for _ in range(n)], [[] for _ in range(n)],
                   [{} for _ in range(n)], [False] * n)

    def keep_frames(self, pool: list[Any], live: list[int], max_frames: int | None) -> None:
        for i in live:
            if max_frames is None or len(self.frames[i]) < max_frames:
                self.frames[i].append(np.asarray(pool[i].render(), dtype=np.uint8))

    def step(self, pool: list[Any], live: list[int], actions: NDArray[np.float32]) -> list[int]:
        """Step each running episode by its row of ``actions`` (B, A); the ones still running."""
        still: list[int] = []
        for row, i in enumerate(live):
            next_obs, _, terminated, truncated, info = pool[i].step(actions[row])
            self.states[i].append(next_obs)
            self.acts[i].append(actions[row])
            self.infos[i] = info
            if terminated or truncated:
                self.fell[i] = bool(terminated)
            else:
                still.append(i)
        return still

    def episodes(self) -> list[Episode]:
        return [
            Episode(
                observations=np.stack(self.states[i]),
                actions=np.stack(self.acts[i]),
                task_metric=float(self.infos[i]["task_metric"]),
                fell=self.fell[i],
                info=self.infos[i],
                frames=self.frames[i],
            )
            for i in range(len(self.states))
        ]


def _controller(
    policy: BatchPolicy | SkillSource, episodes: int, names: Sequence[str]
) -> Controller:
    """One controller for ``episodes`` NPCs: the skill's own (history zero-filled, as at
    every episode's start), or the stateless batch policy of full observations."""
    if isinstance(policy, SkillSource):
        control = policy.controller(episodes, names)

        def stacked(obs: NDArray[np.float32], live: Sequence[int]) -> NDArray[np.float32]:
            out: NDArray[np.float32] = control(obs, npcs=live)
            return out

        return stacked
    plain = policy

    def stateless(obs: NDArray[np.float32], live: Sequence[int]) -> NDArray[np.float32]:
        return plain(obs)

    return stateless


def feature_means(
    episodes: Sequence[Episode], names: Sequence[str], wanted: Sequence[str]
) -> dict[str, float]:
    """Mean of each ``wanted`` feature over every visited state of ``episodes``."""
    states = np.concatenate([e.observations for e in episodes])
    index = {n: i for i, n in enumerate(names)}
    return {f: float(states[:, index[f]].mean()) for f in wanted}
