"""Two groups of episodes: every episode's descriptors, the weighted 2-means that
``extraction.focus: mode`` splits a skill's episodes with, and whether the groups are two
kinds of play (the bounds of :mod:`npcskills.train.mixed_play`'s warning, which the mode
focus also acts on)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from npcskills.train.shaping import TrainingData

UNLIKE_EXPERT_SD = 0.75
"""A skill whose cloned episodes' mean of an expert feature (each episode's own mean,
weighted by its share of the skill's weight) lies this many standard deviations of the
offline data or more from the traces' mean gets a warning line (``summary.unlike_expert``):
the play its policy copies does not do what the expert does; and a group of episodes so far
from the traces gives way to a nearer one in ``extraction.focus: mode``. Measured
(docs/results/2026-12-25-skills-that-clone-play-unlike-the-expert.md): the shipped demos'
skills at three training seeds 0.37 at most (the walker's quick-steps clones, faster than
the traces); of the body suite's HalfCheetah skills at three seeds, six of the seven below
0.7x the expert's speed 0.89-1.43 (the seventh 0.22, a blend of two running players), those
at 0.7x or more 0.28 at most but one at 0.84x that clones mostly random play (1.30)."""
MIXED_SHARE = 0.2
"""The lighter group's share of a skill's cloned weight from which it can be warned about."""
MIXED_APART = 0.75
"""... the groups' distance, in standard deviations between the data's episodes ..."""
MIXED_APART_ROWS = 0.15
"""... and in standard deviations of the offline rows, both at or above these."""


@dataclass(frozen=True)
class Split:
    """A skill's cloned episodes in two groups by the weighted 2-means."""

    share: float  # the lighter group's share of the skill's cloned weight
    apart: float  # the centres' distance, standard deviations between episodes (RMS)
    apart_rows: float  # the same in the offline rows' standard deviations
    heaviest: tuple[int, int]  # the heaviest episode of the heavier group, of the lighter

    @property
    def mixed(self) -> bool:
        return (self.share >= MIXED_SHARE and self.apart >= MIXED_APART
                and self.apart_rows >= MIXED_APART_ROWS)


def split(by_episodes: Tensor, by_rows: Tensor, w: Tensor) -> tuple[Tensor, Split | None]:
    """The heavier side [M] of the episodes' descriptors ``by_episodes`` [M, F] weighted by
    ``w`` [M] (summing to 1), and the split's figures (None when the 2-means finds one
    group)."""
    heavy = heavier_side(by_episodes, w)
    if bool(heavy.all()):
        return heavy, None
    return heavy, Split(
        share=float(w[~heavy].sum()),
        apart=apart(by_episodes, w, heavy),
        apart_rows=apart(by_rows, w, heavy),
        heaviest=(int(w.masked_fill(~heavy, -1).argmax()), int(w.masked_fill(heavy, -1).argmax())),
    )


def heavier_side(x: Tensor, w: Tensor, iterations: int = 100) -> Tensor:
    """[M] bool: the heavier of two clusters of the points ``x`` [M, F] weighted by ``w``
    [M] (weighted 2-means, started from the heaviest point and the point that is farthest
    from it in weight times squared distance: deterministic)."""
    first = x[w.argmax()]
    second = x[(w * ((x - first) ** 2).sum(dim=1)).argmax()]
    centres = torch.stack([first, second])
    side = torch.zeros(len(x), dtype=torch.long)
    for _ in range(iterations):
        side = torch.cdist(x, centres).argmin(dim=1)
        moved = centres.clone()
        for j in range(2):
            mine = w * (side == j)
            if float(mine.sum()) > 0:
                moved[j] = (mine[:, None] * x).sum(dim=0) / mine.sum()
        if torch.equal(moved, centres):
            break
        centres = moved
    heavy = int(float((w * (side == 1)).sum()) > float((w * (side == 0)).sum()))
    return side == heavy


def apart(x: Tensor, w: Tensor, side: Tensor) -> float:
    """The root mean square over the columns of ``x`` [M, F] of the distance between the
    weighted (``w`` [M]) centres of the rows on ``side`` [M] and of the others."""
    one = (w[side, None] * x[side]).sum(dim=0) / w[side].sum()
    other = (w[~side, None] * x[~side]).sum(dim=0) / w[~side].sum()
    return float((one - other).pow(2).mean().sqrt())


@dataclass(frozen=True)
class Descriptors:
    """Each episode's mean and standard deviation of its rows' observations and actions,
    [E, 2 (D + A)] float64, standardised over the episodes (``by_episodes``) and in the
    rows' standard deviation of each column (``by_rows``); and its mean of every expert
    feature less the traces' mean, in the offline data's standard deviations (``offsets``
    [E, X]). Gaits of other cadences or postures differ in these (joint velocities' spread,
    heights, the actions' range) even where the diversity features do not tell them
    apart."""

    by_episodes: Tensor
    by_rows: Tensor
    offsets: Tensor


@torch.no_grad()
def episode_descriptors(data: TrainingData, chunk: int) -> Descriptors:
    """:class:`Descriptors` of every episode, in one pass over the rows."""
    episode, n = data.episode, data.n
    count = int(episode.max()) + 1
    width = data.obs.width + data.unit_actions.width
    total = torch.zeros(count, width, dtype=torch.float64)
    square = torch.zeros(count, width, dtype=torch.float64)
    experts = data.expert.shape[1] - (1 if data.absorbing else 0)  # less the flag column
    own = torch.zeros(count, experts, dtype=torch.float64)
    for start in range(0, n, chunk):
        rows = torch.arange(start, min(n, start + chunk))
        x = torch.cat([data.obs.gather(rows), data.unit_actions.gather(rows)], dim=1).double()
        total.index_add_(0, episode[rows], x)
        square.index_add_(0, episode[rows], x * x)
        own.index_add_(0, episode[rows], data.disc_in.gather(rows)[:, :experts].double())
    size = torch.bincount(episode, minlength=count).double().clamp_min(1)[:, None]
    mean = total / size
    spread = (square / size - mean * mean).clamp_min(0).sqrt()
    out = torch.cat([mean, spread], dim=1)
    row_mean = total.sum(dim=0) / max(n, 1)
    row_sd = (square.sum(dim=0) / max(n, 1) - row_mean * row_mean).clamp_min(0).sqrt()
    row_sd = torch.where(row_sd > 0, row_sd, torch.ones_like(row_sd))
    traces = data.expert[:, :experts].double().mean(dim=0)  # normalised: offline sds
    return Descriptors(
        by_episodes=(out - out.mean(dim=0)) / (out.std(dim=0) + 1e-8),
        by_rows=out / torch.cat([row_sd, row_sd]),
        offsets=own / size - traces,
    )
