"""Policy extraction: each skill's policy by behaviour cloning of the data its ratios weigh.

The weights a skill clones with are built once, when the phase starts (the ratios are final
by then), as one callable from row indices to weights (:func:`bc_weights`): the config's
``extraction.weights`` (each row's own clipped ratio, or its episode's mean) and then
``extraction.leave_out`` (rows given weight 0). The step itself has no branches
(docs/method.md, "Policy extraction").
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from npcskills.config.schema import (
    EPISODE,
    HEAVIEST,
    LIKELY,
    MODE,
    NONE,
    TERMINAL_EPISODES,
    TrainConfig,
)
from npcskills.errors import UserError
from npcskills.train.diagnostics import terminal_episode_rows
from npcskills.train.phases import Context
from npcskills.train.shaping import TrainingData
from npcskills.train.state import TrainerState
from npcskills.train.two_groups import (
    UNLIKE_EXPERT_SD,
    Descriptors,
    heavier_side,
    split,
)

Weights = Callable[[Tensor], Tensor]
"""Row indices [Z, B] -> each skill's behaviour-cloning weights of those rows [Z, B]."""

HELD_OUT_ROWS = 16384
"""At most this many held-out rows (evenly spaced) score a check of the policies."""
IMPROVEMENT = 1e-3
"""A check improves on the best before it when some skill's held-out loss fell by more than
this share of (1 + |its best|)."""

SNAPSHOT_FRACTIONS = (1 / 2, 2 / 3, 5 / 6, 1.0)
"""Where in the policy phase the snapshots for selection by rollouts are taken (the last is
the end; npcskills/evaluate/selection.py chooses among them)."""


def snapshot_steps(policy_steps: int) -> tuple[int, ...]:
    """The policy steps after which a snapshot is kept, ascending (none for 0 steps)."""
    if policy_steps <= 0:
        return ()
    return tuple(sorted({max(1, round(policy_steps * f)) for f in SNAPSHOT_FRACTIONS}))


def left_out_rows(config: TrainConfig, data: TrainingData, dataset: Path) -> Tensor | None:
    """The rows behaviour cloning gives weight 0, [N] bool (``extraction.leave_out``); None
    when nothing is left out. Refused when it would leave out every row."""
    if config.extraction.leave_out != TERMINAL_EPISODES:
        return None
    skipped = terminal_episode_rows(data.episode_ids, data.terminals)
    if skipped.all():
        raise UserError(
            f"{dataset}: every episode ends in a terminal, so 'extraction.leave_out: "
            f"{TERMINAL_EPISODES}' would leave behaviour cloning no rows"
        )
    return torch.from_numpy(skipped) if skipped.any() else None


@torch.no_grad()
def episode_log_weights(log_w: Tensor, episode: Tensor) -> Tensor:
    """[Z, N]: every row's log-weight replaced by the log of its skill's mean weight over the
    row's episode ([N], 0..E-1). Each episode keeps the total weight ``log_w`` gives it,
    spread evenly over its rows."""
    top = log_w.max(dim=1, keepdim=True).values  # no overflow in exp
    count = int(episode.max()) + 1
    sums = torch.zeros(log_w.shape[0], count, dtype=log_w.dtype)
    sums.index_add_(1, episode, (log_w - top).exp())
    rows = torch.bincount(episode, minlength=count).to(log_w.dtype)
    return ((sums / rows).log() + top)[:, episode]


def episode_mass(log_w: Tensor, episode: Tensor) -> Tensor:
    """[Z, E] each skill's share of its weight on every episode (``log_w`` [Z, N])."""
    top = log_w.max(dim=1, keepdim=True).values
    count = int(episode.max()) + 1
    mass = torch.zeros(log_w.shape[0], count, dtype=torch.float64)
    mass.index_add_(1, episode, (log_w - top).exp().double())
    return mass / mass.sum(dim=1, keepdim=True)


def kept_figures(mask: Tensor, mass: Tensor) -> dict[str, Any]:
    """What each skill cloned under ``extraction.focus`` (summary.json ``focus``): how many
    episodes its ``mask`` [Z, E] kept and the share of its weight ``mass`` [Z, E] (as
    :func:`episode_mass` gives it) that they hold; a small share means the skill's policy
    copies a small part of what its ratios weigh."""
    share = (mass * mask).sum(dim=1) / mass.sum(dim=1).clamp_min(1e-300)
    return {"episodes": [int(v) for v in mask.sum(dim=1)], "of": int(mask.shape[1]),
            "weight_share": [float(v) for v in share]}


def heaviest(mass: Tensor, share: float = 0.5) -> Tensor:
    """[Z, E] bool: each skill's heaviest episodes, fewest first, that hold ``share`` of its
    weight (at least one)."""
    order = mass.argsort(dim=1, descending=True)
    held = mass.gather(1, order).cumsum(dim=1)
    keep_sorted = torch.cat([torch.ones(len(mass), 1, dtype=torch.bool),
                             held[:, :-1] < share], dim=1)
    return torch.zeros_like(keep_sorted).scatter(1, order, keep_sorted)


MODE_SHARE = 0.9
"""``extraction.focus: mode`` looks for the mode among the heaviest episodes holding this
share of a skill's weight."""
MODE_SPLITS = 2
"""... and splits them in two (keeping the heavier side) this many times."""
MODE_LIGHT = 0.1
"""... then drops the kept episodes that hold under this share of the heaviest kept one's
weight. A weighted 2-means cannot split off points whose weight is near 0, so a few light
episodes of another player ride along with the mode; on HalfCheetah 8 episodes of a player
that barely moves (7% of a skill's kept weight, 17 times lighter each) beside 6 of one that
runs made the clone stand still, and without them it runs
(docs/results/2026-12-25-demos-at-three-seeds-on-avx2.md)."""


MODE_MIXED_SPLITS = 3
"""... and then, while what a skill keeps is still two kinds of play (``Split.mixed``, the
test of ``train``'s warning), splits it again up to this many times, keeping the heavier
group unless its expert features lie ``UNLIKE_EXPERT_SD`` or more from the traces' and the
lighter group's nearer."""


def one_mode(mass: Tensor, descriptors: Descriptors) -> Tensor:
    """[Z, E] bool: each skill's episodes of one mode, by their descriptors: the heaviest
    episodes holding MODE_SHARE of its weight, split in two MODE_SPLITS times, the heavier
    side kept each time, less those under MODE_LIGHT of the heaviest kept episode's weight
    (at least one episode); then split up to MODE_MIXED_SPLITS more times while what is kept
    is two kinds of play."""
    x = descriptors.by_episodes
    keep = heaviest(mass, MODE_SHARE)
    for z in range(len(mass)):
        for _ in range(MODE_SPLITS):
            idx = torch.nonzero(keep[z])[:, 0]
            if len(idx) < 2:
                break
            side = heavier_side(x[idx], mass[z, idx])
            keep[z] = False
            keep[z, idx[side]] = True
        _drop_light(keep[z], mass[z])
        for _ in range(MODE_MIXED_SPLITS):
            idx = torch.nonzero(keep[z] & (mass[z] > 0))[:, 0]
            if len(idx) < 2:
                break
            w = mass[z, idx] / mass[z, idx].sum()
            heavy, two = split(x[idx], descriptors.by_rows[idx], w)
            if two is None or not two.mixed:
                break
            side = expert_like_group(descriptors.offsets[idx], w, heavy)
            keep[z] = False
            keep[z, idx[side]] = True
            _drop_light(keep[z], mass[z])
    return keep


def _drop_light(keep: Tensor, mass: Tensor) -> None:
    """Drop in place the kept episodes under MODE_LIGHT of the heaviest kept one's weight."""
    idx = torch.nonzero(keep)[:, 0]
    keep[idx[mass[idx] < MODE_LIGHT * mass[idx].max()]] = False


def expert_like_group(offsets: Tensor, w: Tensor, heavy: Tensor) -> Tensor:
    """[M] bool, the group to keep of a split into ``heavy`` [M] and the rest: the heavier,
    unless its weighted mean of some expert feature (``offsets`` [M, X] from the traces'
    mean) lies UNLIKE_EXPERT_SD or more from the traces' and the lighter group's nearer."""

    def off(side: Tensor) -> float:
        mean = (w[side, None] * offsets[side]).sum(dim=0) / w[side].sum()
        return float(mean.abs().max())

    heavier, lighter = off(heavy), off(~heavy)
    return ~heavy if heavier >= UNLIKE_EXPERT_SD and lighter < heavier else heavy


def likelier_half(loglik: Tensor, mass: Tensor, mask: Tensor) -> Tensor:
    """[Z, E] bool: of each skill's kept episodes, those whose mean log-likelihood under its
    policy is at least the weighted median of the kept ones' (the half of its weight that its
    policy explains best; at least one episode)."""
    out = mask.clone()
    for z in range(len(mask)):
        kept = torch.nonzero(mask[z])[:, 0]
        order = kept[loglik[z, kept].argsort(descending=True)]
        held = mass[z, order].cumsum(0) / mass[z, order].sum().clamp_min(1e-300)
        keep = torch.cat([torch.ones(1, dtype=torch.bool), held[:-1] < 0.5])
        out[z] = False
        out[z, order[keep]] = True
    return out


FOCUS_FRACTIONS = (1 / 3, 2 / 3)
"""Where in the policy phase ``extraction.focus: likely`` halves each skill's episodes."""


def bc_weights(ctx: Context, state: TrainerState, left_out: Tensor | None) -> Weights:
    """The weights every policy step clones with, from the final ratios (built once); with
    ``extraction.focus`` the episodes a skill does not clone get weight 0 (the state's
    ``episode_mask``, which ``likely`` narrows during the phase)."""
    n, read = ctx.data.n, ctx.read
    if ctx.config.extraction.weights == EPISODE:
        table = episode_log_weights(read.weights(state.log_eta[:, :n]), ctx.data.episode)

        def log_weights(idx: Tensor) -> Tensor:
            return torch.gather(table, 1, idx)
    else:
        log_eta = state.log_eta

        def log_weights(idx: Tensor) -> Tensor:
            return read.weights(torch.gather(log_eta, 1, idx))

    episode = ctx.data.episode
    focus = ctx.config.focus_rule()
    if focus != NONE and state.episode_mask is None:
        mass = episode_mass(read.weights(state.log_eta[:, :n]), episode)
        if focus == HEAVIEST:
            state.episode_mask = heaviest(mass)
        elif focus == MODE:
            state.episode_mask = one_mode(mass, ctx.descriptors)
        else:
            state.episode_mask = torch.ones(mass.shape, dtype=torch.bool)

    def weights(idx: Tensor) -> Tensor:
        w = log_weights(idx).exp()
        if state.episode_mask is not None:
            w = w.masked_fill(~torch.gather(state.episode_mask, 1, episode[idx]), 0.0)
        return w if left_out is None else w.masked_fill(left_out[idx], 0.0)

    return weights


def weighed_rows(idx: Tensor, w: Tensor) -> tuple[Tensor, Tensor]:
    """Each skill's drawn rows ``idx`` [Z, B] and weights ``w`` [Z, B] cut to the rows that
    weigh anything, in their drawn order, padded with rows of weight 0 to the largest such
    count of any skill (at least 1): [Z, B'].

    A row of weight 0 adds exactly 0 to the cloning loss and its gradient, so leaving it out
    changes only the order of the float sums; with ``extraction.focus`` a skill's kept
    episodes are a tenth of the rows or fewer, and the policy step does that much less
    arithmetic (docs/method.md, "Policy extraction")."""
    keep = w > 0
    width = max(1, int(keep.sum(dim=1).max()))
    order = torch.argsort((~keep).to(torch.uint8), dim=1, stable=True)[:, :width]
    return torch.gather(idx, 1, order), torch.gather(w, 1, order)


class PolicyPhase:
    """Weighted behaviour cloning for at most ``extraction.steps`` steps. With
    ``extraction.patience`` P > 0 the policies clone only the rows outside the held-out
    episodes (the skill discriminator's, :mod:`npcskills.train.shaping`), every
    ``check_every`` steps their weighted loss on those episodes is scored, and the phase
    ends once P checks in a row have not improved on the best (:func:`stalled`). A run
    from files without held-out episodes (a single episode) trains to the end."""

    name = "policy"

    def __init__(self, ctx: Context, left_out: Tensor | None) -> None:
        self.ctx, self.left_out = ctx, left_out
        extraction = ctx.config.extraction
        self.steps, self.every = extraction.steps, extraction.check_every
        held = ctx.data.holdout_rows
        self.patience = extraction.patience if len(held) else 0
        # what BC trains on: every row, or (stopping on held-out loss) the fit rows only
        self.rows = ctx.data.fit_rows if self.patience else None
        pick = np.unique(np.linspace(0, len(held) - 1, min(len(held), HELD_OUT_ROWS))
                         .astype(np.int64)) if self.patience else np.zeros(0, np.int64)
        self.held = held[torch.from_numpy(pick)]  # [H] the rows a check scores
        selecting = ctx.config.experimental.policy_selection_episodes > 0
        self.snapshot_marks = snapshot_steps(self.steps) if selecting else ()
        self.focus_marks = (tuple(max(1, round(self.steps * f)) for f in FOCUS_FRACTIONS)
                            if ctx.config.focus_rule() == LIKELY else ())
        self.weights: Weights | None = None  # built at the phase's first step, not saved

    def total(self) -> int:
        return self.steps

    def done(self, state: TrainerState) -> int:
        return state.step

    def pending(self, state: TrainerState) -> bool:
        return state.step < self.steps and self.name not in state.stopped

    def _weights(self, state: TrainerState) -> Weights:
        if self.weights is None:
            self.weights = bc_weights(self.ctx, state, self.left_out)
        return self.weights

    def step(self, state: TrainerState) -> float:
        ctx = self.ctx
        z = ctx.config.skills
        if self.rows is None:
            idx = ctx.sample.indices(z, ctx.data.n)  # [Z, B]
        else:
            idx = self.rows[ctx.sample.indices(z, len(self.rows))]  # [Z, B]
        batch = idx.shape[1]
        w = self._weights(state)(idx)
        if state.episode_mask is not None:
            idx, w = weighed_rows(idx, w)  # [Z, B'], B' <= B
        policies = state.networks.policies
        log_prob = policies.log_prob(ctx.data.policy.of(idx), ctx.data.unit_actions.gather(idx))
        if state.episode_mask is None:
            loss = -(w * log_prob).mean(dim=1).sum()
        else:  # the same mean over the B drawn rows, the rows of weight 0 left out
            loss = -((w * log_prob).sum(dim=1) / batch).sum()
        state.apply("policies", loss, ctx.config.optimiser.lr)
        return float(loss.detach()) / z

    def after_step(self, state: TrainerState) -> None:
        if state.step in self.snapshot_marks:
            state.policy_snapshots[state.step] = {
                k: v.detach().clone() for k, v in state.networks.policies.state_dict().items()
            }
        if state.step in self.focus_marks:
            self._focus(state)
        if self.patience and state.step % self.every == 0:
            state.held_out.append(self.held_out_loss(state))
            if stalled(state.held_out, self.patience):
                state.stopped[self.name] = state.step

    @torch.no_grad()
    def _focus(self, state: TrainerState) -> None:
        """``likely``: each skill keeps the half of its weight its policy explains best."""
        ctx, z, n = self.ctx, self.ctx.config.skills, self.ctx.data.n
        episode = ctx.data.episode
        total = torch.zeros(z, int(episode.max()) + 1, dtype=torch.float64)
        chunk = ctx.config.optimiser.chunk_size
        for start in range(0, n, chunk):
            rows = torch.arange(start, min(n, start + chunk)).expand(z, -1)  # [Z, C]
            lp = state.networks.policies.log_prob(ctx.data.policy.of(rows),
                                                  ctx.data.unit_actions.gather(rows))
            total.index_add_(1, episode[start : start + rows.shape[1]], lp.double())
        loglik = total / torch.bincount(episode).double()
        mass = episode_mass(ctx.read.weights(state.log_eta[:, :n]), episode)
        assert state.episode_mask is not None
        state.episode_mask = likelier_half(loglik, mass, state.episode_mask)

    @torch.no_grad()
    def held_out_loss(self, state: TrainerState) -> list[float]:
        """[Z] each skill's weighted negative log-likelihood on the held-out rows."""
        ctx, z = self.ctx, self.ctx.config.skills
        idx = self.held.expand(z, len(self.held))  # [Z, H]
        log_prob = state.networks.policies.log_prob(ctx.data.policy.of(idx),
                                                    ctx.data.unit_actions.gather(idx))
        w = self._weights(state)(idx)
        loss = -(w * log_prob).sum(dim=1) / w.sum(dim=1).clamp_min(1e-30)
        return [float(v) for v in loss]

    def finish(self, state: TrainerState) -> bool:
        return True


def stalled(checks: list[list[float]], patience: int) -> bool:
    """Whether the last ``patience`` checks ([checks][Z] held-out losses) each failed to
    improve on the best before them by :data:`IMPROVEMENT` for every skill."""
    if len(checks) <= patience:
        return False
    for k in range(len(checks) - patience, len(checks)):
        best = [min(c[z] for c in checks[:k]) for z in range(len(checks[k]))]
        if any(v < b - IMPROVEMENT * (1 + abs(b)) for v, b in zip(checks[k], best)):
            return False
    return True
