"""Whether a skill's policy clones episodes of two different kinds of play (issue 25, item 5).

Cloning a weighted blend of gaits of different cadences or postures averages them into a
gait that neither player walks: on HalfCheetah two running players, 68% and 32% of a
skill's weight, gave a policy at 0.57x the expert's speed. The expert-feature means of the
cloned episodes (``summary.unlike_expert``) cannot see that case, since the blend's mean is
the expert's. This looks at the episodes themselves: each one's mean and spread of every
observation and action column (the descriptors ``extraction.focus: mode`` splits on, made
once a training: ``two_groups.episode_descriptors``), the
skill's cloned episodes split in two by the same weighted 2-means, and the two groups'
centres compared in two units at once:

- the standard deviation *between the data's episodes* of each descriptor: how far apart
  the groups are against the variety of play in the data; and
- the standard deviation *of the offline rows* of each column: an absolute floor. In data
  of one player only, the first unit is that player's episode-to-episode noise, and a split
  of it measured 1.1-1.3 there (HalfCheetah's players' episodes alone); the floor keeps it
  silent (0.02-0.08 on those players).

A skill is warned about when its lighter group holds ``MIXED_SHARE`` of its weight or
more and the centres lie ``MIXED_APART`` and ``MIXED_APART_ROWS`` or more apart
(:mod:`npcskills.train.two_groups`), as
the root mean square over the descriptors. Measured
(docs/results/2026-12-25-skills-that-clone-several-kinds-of-play.md): of the body suite's
HalfCheetah skills in seven runs, the 18 whose cloned weight spans players with 20% or more
on each side at 0.85-1.20 and 0.22-0.47 (13 of them under 0.7x the expert's speed); those
cloning one player at 0.46 and 0.08 at most (but one whose lighter group holds 6%); the
shipped demos' 45 skills at three training seeds at 0.58 and 0.32 at most, never both. Known
false alarm: one player's episodes towards different goals (the runner's expert alone, 12
episodes: 1.14 and 0.19), since an episode's mean position says where it went, not how.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from npcskills.train.two_groups import (
    MIXED_APART,
    MIXED_APART_ROWS,
    MIXED_SHARE,
    Descriptors,
    Split,
    split,
)


@torch.no_grad()
def splits(mass: Tensor, mask: Tensor | None, descriptors: Descriptors) -> list[Split | None]:
    """Per skill, its cloned episodes (``mask`` [Z, E]; all without a focus) weighted by
    ``mass`` [Z, E] in two groups by their ``descriptors``, or None for a skill that clones
    one episode."""
    by_episodes, by_rows = descriptors.by_episodes, descriptors.by_rows
    out: list[Split | None] = []
    for z in range(len(mass)):
        kept = mass[z] > 0 if mask is None else mask[z] & (mass[z] > 0)
        idx = torch.nonzero(kept)[:, 0]
        if len(idx) < 2:
            out.append(None)
            continue
        w = mass[z, idx].double() / mass[z, idx].double().sum()
        _, found = split(by_episodes[idx], by_rows[idx], w)
        if found is None:  # the 2-means found one group: nothing apart
            one = int(idx[w.argmax()])
            out.append(Split(0.0, 0.0, 0.0, (one, one)))
            continue
        out.append(Split(found.share, found.apart, found.apart_rows,
                         (int(idx[found.heaviest[0]]), int(idx[found.heaviest[1]]))))
    return out


def mixed_play(found: list[Split | None], episode_ids: np.ndarray) -> list[str]:
    """One warning line per skill whose split is :attr:`Split.mixed`, naming the figures,
    the heaviest episode of each group (by the dataset's episode ids) and what to try."""
    lines = []
    for z, two in enumerate(found):
        if two is None or not two.mixed:
            continue
        one, other = (int(episode_ids[e]) for e in two.heaviest)
        lines.append(
            f"skill {z} clones episodes of two kinds of play: {two.share:.0%} of its weight "
            f"lies on episodes {two.apart:.2f} standard deviations between episodes "
            f"({two.apart_rows:.2f} of the rows') from the rest, in each episode's mean and "
            f"spread of every observation and action (warned from {MIXED_APART:g} and "
            f"{MIXED_APART_ROWS:g} with {MIXED_SHARE:.0%} or more on each side; the heaviest "
            f"episodes {one} and {other}), and a policy cloning both may average them into "
            "play that neither does; try more episodes of the play you want or richer "
            "features.expert")
    return lines
