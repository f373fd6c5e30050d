"""Fill a dataset or expert traces by running a scripted behaviour in a character.

Seeding: episode ``i`` of a collection with seed ``s`` takes its environment seed and its
controller's generator from ``SeedSequence([s, i])``, so an episode does not depend on how
many episodes are collected; a ``mixed`` collection draws its per-episode behaviours from
a generator of its own, seeded by ``s`` too.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import npcskills
from npcskills import envs
from npcskills import progress as progress_module
from npcskills.behaviours import MIXED, behaviour_factory, behaviour_names, mixed_episode_behaviours
from npcskills.behaviours.base import BehaviourFactory
from npcskills.data.dataset import DatasetMetadata, OfflineDataset
from npcskills.data.traces import ExpertTraces
from npcskills.envs.base import CharacterEnv
from npcskills.errors import UserError


@dataclass(frozen=True)
class CollectionSummary:
    character: str
    behaviour: str
    episodes: int
    transitions: int
    seconds: float
    task_metric_name: str
    task_metric_mean: float
    falls: int
    """Episodes that ended in a terminal state (a fall)."""

    @property
    def steps_per_second(self) -> float:
        return self.transitions / max(self.seconds, 1e-9)

    def line(self) -> str:
        return (
            f"{self.character}/{self.behaviour}: {self.episodes} episodes, "
            f"{self.transitions} transitions, {self.steps_per_second:,.0f} steps/s, "
            f"mean {self.task_metric_name} {self.task_metric_mean:.3f}, "
            f"{self.falls} falls (terminal episodes)"
        )


def episode_seeds(seed: int, episode: int, stream: int = 0) -> tuple[int, np.random.Generator]:
    """Environment seed and controller generator of one episode. A nonzero ``stream`` draws
    from another family of episodes: its entropy [seed, episode, stream] differs from every
    [seed', episode'] of stream 0 (SeedSequence pads with zeros, so the stream must not be 0)
    for seeds below 2^32, whatever the seeds."""
    words = [seed, episode] + ([stream] if stream else [])
    env_seed, controller_seed = np.random.SeedSequence(words).generate_state(2)
    return int(env_seed), np.random.default_rng(int(controller_seed))


def collect(
    character: str,
    behaviour: str = MIXED,
    episodes: int = 100,
    seed: int = 0,
    progress: bool = True,
) -> tuple[OfflineDataset, CollectionSummary]:
    """Run ``episodes`` episodes of ``behaviour`` and return them as a dataset."""
    labels = _episode_behaviours(character, behaviour, episodes, seed)
    env = envs.make(character)
    cls = envs.character_class(character)
    character_env = env.unwrapped
    assert isinstance(character_env, CharacterEnv)
    rows = _Rows()
    start = time.perf_counter()
    bar = _progress_bar(character, behaviour, episodes, progress)
    try:
        for episode, label in enumerate(labels):
            env_seed, rng = episode_seeds(seed, episode)
            controller = behaviour_factory(character, label)
            rows.add_episode(env, controller, character_env, env_seed, rng, episode)
            bar.update(1)
            bar.set_postfix(steps=len(rows.obs), refresh=False)
    finally:
        bar.close()
        env.close()
    seconds = time.perf_counter() - start
    metadata = _metadata(character, cls, behaviour, seed, episodes, labels)
    dataset = OfflineDataset.from_arrays(
        rows.arrays(), metadata, where=f"collected {character}/{behaviour}"
    )
    summary = CollectionSummary(
        character=character,
        behaviour=behaviour,
        episodes=episodes,
        transitions=dataset.size,
        seconds=seconds,
        task_metric_name=cls.task_metric_name,
        task_metric_mean=float(np.mean(rows.metrics)),
        falls=rows.falls,
    )
    return dataset, summary


def _episode_behaviours(character: str, behaviour: str, episodes: int, seed: int) -> list[str]:
    """The behaviour each episode plays, after the request is checked."""
    if episodes < 1:
        raise UserError(f"--episodes must be at least 1, got {episodes}")
    if seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {seed}")
    if behaviour not in behaviour_names(character):
        behaviour_factory(character, behaviour)  # raises the readable error
    if behaviour == MIXED:
        mixing = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        return mixed_episode_behaviours(character, episodes, mixing)
    return [behaviour] * episodes


def _progress_bar(character: str, behaviour: str, episodes: int, progress: bool) -> tqdm[Any]:
    """A bar on a terminal; one line on a file or a pipe, not every refresh of a bar."""
    bar_on = progress and progress_module.stderr_is_terminal()
    if progress and not bar_on:
        print(f"collect {character}/{behaviour}: {episodes} episodes", file=sys.stderr)
    return tqdm(
        total=episodes,
        unit="ep",
        desc=f"collect {character}/{behaviour}",
        disable=not bar_on,
        file=sys.stderr,
        dynamic_ncols=True,
    )


@dataclass
class _Rows:
    """The transitions collected so far, one list entry per row (per episode: ``metrics``)."""

    obs: list[np.ndarray] = field(default_factory=list)
    act: list[np.ndarray] = field(default_factory=list)
    next: list[np.ndarray] = field(default_factory=list)
    terminals: list[bool] = field(default_factory=list)
    timeouts: list[bool] = field(default_factory=list)
    episode_ids: list[int] = field(default_factory=list)
    metrics: list[float] = field(default_factory=list)
    falls: int = 0

    def add_episode(
        self,
        env: gym.Env,  # type: ignore[type-arg]
        controller_factory: BehaviourFactory,
        character_env: CharacterEnv,
        env_seed: int,
        rng: np.random.Generator,
        episode: int,
    ) -> None:
        """Play one episode to its end (the environment is reset before the controller is
        made, as the controller may read the reset state)."""
        obs, _ = env.reset(seed=env_seed)
        controller = controller_factory(character_env, rng)
        length = 0
        while True:
            action = controller.act(obs)
            next_obs, _, terminated, truncated, info = env.step(action)
            self.obs.append(obs)
            self.act.append(action)
            self.next.append(next_obs)
            self.terminals.append(terminated)
            self.timeouts.append(truncated and not terminated)
            length += 1
            obs = next_obs
            if terminated or truncated:
                break
        self.episode_ids.extend([episode] * length)
        self.metrics.append(float(info["task_metric"]))
        self.falls += int(terminated)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "observations": np.stack(self.obs),
            "actions": np.stack(self.act),
            "next_observations": np.stack(self.next),
            "terminals": np.array(self.terminals),
            "timeouts": np.array(self.timeouts),
            "episode_ids": np.array(self.episode_ids, dtype=np.int64),
        }


def _metadata(
    character: str,
    cls: type[CharacterEnv],
    behaviour: str,
    seed: int,
    episodes: int,
    labels: list[str],
) -> DatasetMetadata:
    return DatasetMetadata(
        env=character,
        observation_names=cls.observation_names,
        action_names=cls.action_names,
        action_low=(-1.0,) * len(cls.action_names),
        action_high=(1.0,) * len(cls.action_names),
        control_dt=cls.control_dt,
        behaviour=behaviour,
        seed=seed,
        extra={
            "env_id": envs.env_id(character),
            "episodes": episodes,
            "episode_behaviours": labels,
            "task_metric_name": cls.task_metric_name,
            "npcskills_version": npcskills.__version__,
        },
    )


def dataset_to_traces(dataset: OfflineDataset) -> ExpertTraces:
    """The states a dataset visits, per episode, including each episode's last state."""
    last = np.append(dataset.episode_ids[1:] != dataset.episode_ids[:-1], True)
    # every observation, plus the final next_observation after each episode's last row
    order = np.argsort(np.concatenate([np.arange(dataset.size), np.flatnonzero(last) + 0.5]))
    states = np.concatenate([dataset.observations, dataset.next_observations[last]])[order]
    ids = np.concatenate([dataset.episode_ids, dataset.episode_ids[last]])[order]
    meta = dataset.metadata
    return ExpertTraces.from_arrays(
        states,
        meta.observation_names,
        ids,
        {
            "env": meta.env,
            "env_id": meta.extra.get("env_id"),
            "control_dt": meta.control_dt,
            "behaviour": meta.behaviour,
            "seed": meta.seed,
            "npcskills_version": npcskills.__version__,
        },
        where="traces",
    )
