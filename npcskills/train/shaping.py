"""The offline data in the shapes the phases read, and the minibatches drawn from it.

:func:`shape` turns :class:`~npcskills.train.data.PreparedData` into :class:`TrainingData`
once, before any step: the rows as :class:`~npcskills.train.rows.Rows` (gathered per
minibatch, read in chunks for full passes, never copied whole), terminals made into an
absorbing state, the policies' stacked inputs, the skill discriminator's held-out episodes.
:class:`Sampler` draws every minibatch from the trainer's one generator. Nothing here
changes during training. Shapes: ``N`` offline rows, ``R`` value rows (``N + 1`` with an
absorbing row, else ``N``), ``T`` expert states, ``E``/``Dv`` expert/diversity widths,
``P`` policy features, ``k`` history, ``B`` a minibatch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from npcskills.stacking import episode_steps, frame_rows
from npcskills.train.data import PreparedData
from npcskills.train.rows import Rows, in_chunks, scaled

HOLDOUT_SHARE = 0.1
"""Share of the offline episodes the skill discriminator never trains on; ``skill_accuracy``
is scored on them (scored on its own training rows it flatters the discriminator)."""


@dataclass(frozen=True)
class PolicyInputs:
    """What the policies read: ``policy_features`` of the last ``history`` frames, gathered
    per minibatch by index (:meth:`of`), never stacked for the whole data."""

    frames: Rows  # [N, P] the policy features of every row, normalised
    history: int  # k frames per input
    frame_steps: NDArray[np.int64]  # (N,) step within the episode
    pad: Tensor  # [P]: a frame before the episode's start, normalised

    @property
    def width(self) -> int:
        return self.history * self.frames.width

    def of(self, rows: Tensor) -> Tensor:
        """The normalised policy inputs of offline ``rows`` (any shape S): [*S, k * P], each
        row's last k frames of the policy features, oldest first (npcskills.stacking)."""
        if self.history == 1:
            return self.frames.gather(rows)  # [*S, P]
        source = torch.from_numpy(frame_rows(rows.numpy(), self.frame_steps, self.history))
        frames = self.frames.gather(source.clamp_min(0))  # [*S, k, P]
        frames = torch.where((source >= 0)[..., None], frames, self.pad)
        return frames.reshape(*rows.shape, self.width)


@dataclass(frozen=True)
class TrainingData:
    """The offline rows as every phase reads them (see the module docstring for shapes)."""

    n: int  # N offline rows
    rows: int  # R value rows
    absorbing: int  # self-loops the absorbing row stands for (0: no terminals)
    obs: Rows  # [N, D] normalised
    next_obs: Rows  # [N, D]
    unit_actions: Rows  # [N, A] scaled to [-1, 1]
    skill_in: Rows  # [N, Dv], q's input
    value_in: Rows  # [R, D(+1)]
    value_next_in: Rows  # [R, D(+1)]: a terminal transition enters the absorbing row
    disc_in: Rows  # [R, E(+1)], the state discriminator's offline input
    expert: Tensor  # [T, E(+1)] normalised expert states (flag 0)
    not_done: Tensor  # [R]
    into_absorbing: Tensor | None  # [R] bool: the terminal rows and the absorbing row; None
    terminal_index: Tensor  # [T] the terminal rows, whose transition enters the absorbing row
    log_count: Tensor | None  # [R] log-multiplicities (the absorbing row's), None: all once
    initial_index: Tensor  # [episodes] the first row of every episode
    fit_rows: Tensor  # [N_fit] rows the skill discriminator trains on
    holdout_rows: Tensor  # [N_held] whole held-out episodes
    policy: PolicyInputs
    episode: Tensor  # [N] each row's episode, 0..E-1 (a new one where the step restarts)
    terminals: NDArray[np.bool_]  # (N,)
    episode_ids: NDArray[np.int64]  # (N,)


def shape(data: PreparedData, seed: int) -> TrainingData:
    """The training data of ``data``; ``seed`` fixes the held-out episodes."""
    ds = data.dataset
    meta = ds.metadata
    low, high = np.array(meta.action_low), np.array(meta.action_high)
    center = ((high + low) / 2).astype(np.float32)
    half = ((high - low) / 2).astype(np.float32)
    obs = scaled(ds.observations, data.obs_mean, data.obs_std)  # [N, D]
    next_obs = scaled(ds.next_observations, data.obs_mean, data.obs_std)
    fit, held = holdout_split(ds.episode_ids, HOLDOUT_SHARE, seed)
    steps = episode_steps(ds.episode_ids)
    value = _absorbing(obs, next_obs, ds, data)
    return TrainingData(
        n=len(obs),
        obs=obs,
        next_obs=next_obs,
        unit_actions=scaled(ds.actions, center, half),
        skill_in=obs.select(data.diversity_columns),
        initial_index=torch.from_numpy(ds.episode_starts),
        fit_rows=fit,
        holdout_rows=held,
        policy=_policy_inputs(obs, data, steps),
        episode=torch.from_numpy(np.cumsum(steps == 0) - 1),
        terminals=np.asarray(ds.terminals),
        episode_ids=np.asarray(ds.episode_ids),
        **value,
    )


def _policy_inputs(obs: Rows, data: PreparedData, steps: NDArray[np.int64]) -> PolicyInputs:
    zero = data.normalise(np.zeros((1, len(data.obs_mean)), dtype=np.float32))[0]
    every = bool(np.array_equal(data.policy_columns, np.arange(obs.width)))
    return PolicyInputs(
        frames=obs if every else obs.select(data.policy_columns),
        history=data.history,
        frame_steps=steps,
        # a frame before the episode's start is zeros in the character's units (ML-Agents'
        # StackingSensor), so normalised it is -mean / std, as the exported graph sees it
        pad=torch.from_numpy(zero[data.policy_columns]),
    )


def _absorbing(obs: Rows, next_obs: Rows, ds: Any, data: PreparedData) -> dict[str, Any]:
    """The value and discriminator data, with terminals made into an absorbing state.

    A terminal transition s -> s' leads into an absorbing state s_abs that loops on itself
    (Kostrikov et al., ICLR 2019, "Discriminator-Actor-Critic"): it becomes s -> s_abs with
    a bootstrapped V(s_abs), and s_abs enters the offline data as one row standing for
    ``absorbing_count`` identical self-loops (every terminated episode padded to the
    longest episode's length). R_E(s_abs) is learned by the state discriminator like any
    state's (the expert never reaches it), and V(s_abs) is fitted on that whole mass, or
    (``experimental.absorbing_value: exact``) is the dual's exact minimiser given the
    terminal rows' values (``phase0.absorbing_values``; docs/method.md, "Terminals").
    Rows: ``R = N + 1`` (the absorbing row last) when the data has terminals, else
    ``R = N`` and the data are as they were.
    """
    n = len(obs)
    terminals = torch.from_numpy(ds.terminals)  # [N] bool
    count = absorbing_count(ds.episode_ids, ds.terminals)
    expert = torch.from_numpy(data.expert_states)  # [T, E]
    own = obs.select(data.expert_columns)  # [N, E]
    if not count:
        return {"rows": n, "absorbing": 0, "value_in": obs, "value_next_in": next_obs,
                "not_done": (~terminals).float(), "disc_in": own, "expert": expert,
                "log_count": None, "into_absorbing": None,
                "terminal_index": torch.zeros(0, dtype=torch.int64)}
    rows = n + 1
    log_count = torch.zeros(rows)
    log_count[n] = math.log(count)
    into = torch.zeros(rows, dtype=torch.bool)
    into[:n] = terminals
    into[n] = True
    return {
        "rows": rows,
        "absorbing": count,
        "value_in": obs.with_absorbing(),  # [R, D + 1], features 0 and flag 1 last
        "value_next_in": next_obs.with_absorbing(redirect=ds.terminals),  # [R, D + 1]
        "not_done": torch.ones(rows),  # s_abs bootstraps, terminals lead into it
        "disc_in": own.with_absorbing(),  # [R, E + 1]
        "expert": torch.cat([expert, torch.zeros(len(expert), 1)], dim=1),  # [T, E + 1]
        "log_count": log_count,
        "into_absorbing": into,
        "terminal_index": torch.from_numpy(np.flatnonzero(ds.terminals)),
    }


class Sampler:
    """Every minibatch of the run, drawn from the trainer's one generator (saved with it, so
    a resumed run draws what an uninterrupted one would)."""

    def __init__(self, data: TrainingData, batch_size: int, generator: torch.Generator) -> None:
        self.data, self.batch_size, self.generator = data, batch_size, generator

    def indices(self, members: int, population: int) -> Tensor:
        """[members, B] row indices; the whole population when B >= its size (exact)."""
        b = self.batch_size
        if b >= population:
            return torch.arange(population).expand(members, population)
        return torch.randint(population, (members, b), generator=self.generator)

    def initial_states(self, members: int) -> Tensor:
        index = self.data.initial_index
        pick = self.indices(members, len(index))
        return self.data.value_in.gather(index[pick])  # [members, B0, D]

    def virtual_rows(self, members: int) -> tuple[Tensor, Tensor | None]:
        """[members, B] rows of the value data, drawn uniformly over the rows they stand for
        (the absorbing row with its multiplicity), and their log-multiplicities for the dual
        (None: drawn, each counts once). The whole data when B covers it (exact)."""
        d = self.data
        if self.batch_size >= d.n + d.absorbing:
            rows = torch.arange(d.rows).expand(members, d.rows)
            return rows, None if d.log_count is None else d.log_count[rows]
        return self.draw_virtual(members, self.batch_size), None

    def draw_virtual(self, members: int, b: int) -> Tensor:
        """[members, b] rows drawn uniformly over the N + A rows the data stands for: a draw
        past the offline rows is the absorbing row (the last)."""
        d = self.data
        draw = torch.randint(d.n + d.absorbing, (members, b), generator=self.generator)
        return draw.clamp(max=d.rows - 1)

    def expert_states(self, members: int) -> Tensor:
        """[members, B, E] expert states drawn with replacement."""
        expert = self.data.expert
        return expert[torch.randint(len(expert), (members, self.batch_size),
                                    generator=self.generator)]

    def fit_rows(self) -> Tensor:
        """[B] rows for a skill-discriminator step, never from the held-out episodes."""
        rows = self.data.fit_rows
        return rows[self.indices(1, len(rows))[0]]


@torch.no_grad()
def absorbing_count(episode_ids: Any, terminals: Any) -> int:
    """How many self-loops of the absorbing state the data stands for: every episode that
    ends in a terminal, padded to the length of the longest episode (at least one each);
    0 when nothing terminates."""
    ids = np.asarray(episode_ids)
    ends = np.flatnonzero(np.asarray(terminals))
    if len(ends) == 0:
        return 0
    episodes, lengths = np.unique(ids, return_counts=True)
    length_of = dict(zip(episodes.tolist(), lengths.tolist()))
    return int(sum(max(1, int(lengths.max()) - length_of[int(ids[row])]) for row in ends))


def holdout_split(episode_ids: Any, share: float, seed: int) -> tuple[Tensor, Tensor]:
    """Row indices of the fitting and the held-out episodes ([N_fit], [N_held]): a seeded
    ``share`` of the episodes (at least one, none when there is only one episode)."""
    ids = torch.from_numpy(np.asarray(episode_ids))  # [N]
    unique = torch.unique(ids)
    held_count = 0 if len(unique) < 2 else max(1, round(share * len(unique)))
    order = torch.randperm(len(unique), generator=torch.Generator().manual_seed(seed + 2))
    held = torch.isin(ids, unique[order[:held_count]])
    return torch.nonzero(~held)[:, 0], torch.nonzero(held)[:, 0]


def kmeans_labels(
    x: Tensor | Rows,
    k: int,
    generator: torch.Generator,
    weights: Tensor,
    rows: Tensor | None = None,
    iterations: int = 30,
    sample: int = 4096,
    chunk: int = 16384,
) -> Tensor:
    """Lloyd's k-means (k-means++ seeding) on points drawn with probability ``weights`` from
    ``rows`` (default all; weights are per entry of ``rows``), so the partition is one of the
    expert-like data; every row of ``x`` then gets its nearest centre. [N]."""
    population = torch.arange(len(x)) if rows is None else rows
    pick = torch.multinomial(
        weights / weights.sum(), min(sample, len(population)), replacement=True,
        generator=generator,
    )
    pts = x.gather(population[pick]) if isinstance(x, Rows) else x[population[pick]]  # [S, Dv]
    centers = [pts[int(torch.randint(len(pts), (1,), generator=generator))]]
    for _ in range(1, k):
        d2 = torch.cdist(pts, torch.stack(centers)).min(dim=1).values.pow(2)
        centers.append(pts[int(torch.multinomial(d2 / d2.sum(), 1, generator=generator))])
    c = torch.stack(centers)  # [k, Dv]
    for _ in range(iterations):
        labels = torch.cdist(pts, c).argmin(dim=1)
        for j in range(k):
            members = pts[labels == j]
            if len(members):
                c[j] = members.mean(dim=0)
    return torch.cat([torch.cdist(part, c).argmin(dim=1) for part in in_chunks(x, chunk)])
