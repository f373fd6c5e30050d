"""The DOI loop: diverse skills, each under its KL constraint (docs/method.md, steps 3-5).

:class:`SkillInitPhase` breaks the skills' symmetry; :class:`LoopPhase` alternates, for
``loop.outer_iterations`` iterations, Phase 1 (each skill's KL dual V_z on the reward
R_z = ((1 - w_z) r_div + w_z log eta_E) / w_z, then its ratios eta_z) with Phase 2 (the skill
discriminator q on the skills' weighted data), and after every iteration the multiplier
step (:mod:`npcskills.train.multipliers`). Shapes as in :mod:`npcskills.train.shaping`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from npcskills.train import dice
from npcskills.train.phase0 import all_log_ratios, dual_step
from npcskills.train.phases import Context
from npcskills.train.shaping import kmeans_labels
from npcskills.train.state import TrainerState


class SkillInitPhase:
    """Symmetry breaking: fit q to a k-means partition of the diversity features.

    With every eta_z equal to eta_E, the Phase-2 objective is maximised by a uniform q, so
    training q from a random start erases the only asymmetry between skills and the skills
    never separate (measured: skill accuracy stays at 1/|Z|). Starting q on a partition of
    the data gives the alternating loop something to amplify or undo.
    """

    name = "skill_init"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.steps = ctx.config.loop.skill_init_steps

    def total(self) -> int:
        return self.steps

    def done(self, state: TrainerState) -> int:
        return state.step

    def pending(self, state: TrainerState) -> bool:
        return state.step < self.steps

    def step(self, state: TrainerState) -> float:
        ctx, d = self.ctx, self.ctx.data
        if state.skill_labels is None:
            state.skill_labels = kmeans_labels(
                d.skill_in, ctx.config.skills, ctx.sample.generator,
                weights=ctx.read.weights(state.log_eta_expert[0])[d.fit_rows].exp(),
                rows=d.fit_rows, chunk=ctx.config.optimiser.chunk_size,
            )
        idx = ctx.sample.fit_rows()  # [B]
        logits = state.networks.skill_disc(d.skill_in.gather(idx))  # [K, B, Z]
        labels = state.skill_labels[idx].expand(logits.shape[0], -1)  # [K, B]
        loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1))
        state.apply("skill_disc", loss, ctx.config.optimiser.lr)
        return float(loss.detach())

    def after_step(self, state: TrainerState) -> None:
        pass

    def finish(self, state: TrainerState) -> bool:
        return True


RATIO_TOLERANCE = 0.05
"""A skill's ratios have stopped moving when consecutive iterations' weighted data differ by
less than this total variation, 0.5 mean_N |eta_t - eta_{t-1}| (0: the same, 1: disjoint)."""


class LoopPhase:
    """Each iteration: ``value_steps`` Phase-1 steps, the skills' ratios from V_z (a full
    pass), ``skill_steps`` Phase-2 steps, then the iteration's metrics and the multiplier
    step. The loop ends after ``outer_iterations``, or earlier once it has settled for
    ``settle_iterations`` iterations in a row: every skill's KL within
    CONSTRAINT_TOLERANCE x epsilon and its ratios moved by less than :data:`RATIO_TOLERANCE`.
    At the end a skill above its budget falls back to its last iterate within it
    (:meth:`npcskills.train.multipliers.Multipliers.settle`)."""

    name = "loop"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        loop = ctx.config.loop
        self.value_steps, self.skill_steps = loop.value_steps, loop.skill_steps
        self.iterations = loop.outer_iterations
        self.settle = loop.settle_iterations
        self.reward: Tensor | None = None  # [Z, R] this iteration's R_z, derived, not saved

    def total(self) -> int:
        return self.iterations * (self.value_steps + self.skill_steps)

    def done(self, state: TrainerState) -> int:
        return state.iteration * (self.value_steps + self.skill_steps) + state.step

    def pending(self, state: TrainerState) -> bool:
        return (state.iteration < self.iterations
                and state.step < self.value_steps + self.skill_steps)

    def step(self, state: TrainerState) -> float:
        if state.step < self.value_steps:
            return dual_step(self.ctx, state, "values", state.networks.values,
                             self._reward(state))
        if state.step == 0 and self.value_steps == 0:
            self._update_ratios(state)
        return self._skill_step(state)

    def after_step(self, state: TrainerState) -> None:
        if state.step == self.value_steps:  # the last value step: only after one (step >= 1)
            self._update_ratios(state)

    def finish(self, state: TrainerState) -> bool:
        if state.iteration >= self.iterations:
            self.ctx.multipliers.settle(state)
            return True
        if self.value_steps == 0 and self.skill_steps == 0:
            self._update_ratios(state)
        self._finish_iteration(state)
        if self.settle and state.settled >= self.settle and state.iteration < self.iterations:
            state.stopped[self.name] = state.iteration
            self.ctx.multipliers.settle(state)
            return True
        return False

    def _reward(self, state: TrainerState) -> Tensor:
        if self.reward is None:
            self.reward = phase1_reward(self.ctx, state)
        return self.reward

    def _update_ratios(self, state: TrainerState) -> None:
        new = all_log_ratios(self.ctx, state.networks.values, self._reward(state))
        if self.settle:
            state.ratio_change = [float(v) for v in total_variation(
                state.log_eta, new, self.ctx.data.log_count)]
        state.log_eta = new
        state.ratio_weights = self.ctx.multipliers.weights(state.mu).clone()

    def _skill_step(self, state: TrainerState) -> float:
        ctx = self.ctx
        idx = ctx.sample.fit_rows()  # [B]
        log_q = F.log_softmax(state.networks.skill_disc(ctx.data.skill_in.gather(idx)), dim=-1)
        weights = ctx.read.weights(state.log_eta[:, idx]).exp().T  # [B, Z], constants
        loss = -(weights[None] * log_q).mean(dim=1).mean()  # mean over heads and 1/|Z| sum_z
        state.apply("skill_disc", loss, ctx.config.optimiser.lr)
        return float(loss.detach())

    @torch.no_grad()
    def _finish_iteration(self, state: TrainerState) -> None:
        phi = self.ctx.read.kl(state)
        # recorded before the multiplier step: the weights beside phi are those behind it
        row = iteration_metrics(self.ctx, state, phi)
        if self.settle:
            for z, change in enumerate(state.ratio_change):
                row[f"train/ratio_change/{z}"] = change
            calm = state.ratio_change and max(state.ratio_change) < RATIO_TOLERANCE
            within = all(self.ctx.multipliers.within(row))
            state.settled = state.settled + 1 if calm and within else 0
        state.history.append(row)
        self.ctx.multipliers.after_iteration(state, phi)
        state.iteration += 1
        state.step = 0
        self.reward = None


@torch.no_grad()
def phase1_reward(ctx: Context, state: TrainerState) -> Tensor:
    """R_z(s, a) for every skill and sample, [Z, R] (q and mu are fixed in Phase 1).
    The absorbing state has no diversity features: its r_div is 0 (q uniform)."""
    z, beta = ctx.config.skills, ctx.config.experimental.disdain_beta
    r_div = torch.zeros(z, ctx.data.rows)  # [Z, R]: the absorbing row keeps 0
    start = 0
    for log_q_heads in ctx.read.skill_log_probs(state):  # [K, C, Z]
        log_q = torch.logsumexp(log_q_heads, dim=0) - math.log(log_q_heads.shape[0])  # mean q
        part = dice.diversity_reward(log_q, z).T  # [Z, C]
        if beta > 0:  # bounds.validate: DISDAIN needs two heads or more
            part = part + beta * dice.disdain_bonus(log_q_heads)
        r_div[:, start : start + part.shape[1]] = part
        start += part.shape[1]
    w = ctx.multipliers.weights(state.mu)[:, None]  # [Z, 1]
    # The Lagrangian of Phase 3, (1 - w) E[r_div] + w (epsilon - KL(d_z || d_E)), is
    # (1 - w) E[r_div] + w E[log eta_E] - w KL(d_z || d_O): the KL to d_O carries the
    # weight w, so the KL dual (unit weight) takes the reward R_z / w. With unit weight
    # instead, the diversity term can never outweigh the KL to d_O and the skills collapse
    # onto one another (measured on the runner: skill accuracy 1/|Z| throughout).
    # ((1 - w) r_div + w log eta_E) / w in place, a skill's row at a time: the same float32
    # operations in the same order (so the same bits) without three [Z, R] temporaries,
    # 600 MB at 10M rows (benchmarks/big_data.py).
    expert = state.log_eta_expert[0]  # [R]
    r_div.mul_(1 - w)
    for row, weight in zip(r_div, w):
        row.add_(weight * expert)
    return r_div.div_(w)


def iteration_metrics(ctx: Context, state: TrainerState, phi: Tensor) -> dict[str, float]:
    """The row of metrics.jsonl for the iteration that ``phi`` [Z] ends."""
    n, read = ctx.data.n, ctx.read
    metrics: dict[str, float] = {"iteration": float(state.iteration)}
    used = read.weights(state.log_eta)
    ess = dice.effective_sample_size(used[:, :n])  # of the rows BC trains on
    for z in range(ctx.config.skills):
        metrics[f"train/kl/{z}"] = float(phi[z])
        metrics[f"train/imitation_weight/{z}"] = float(state.ratio_weights[z])
        metrics[f"train/ess/{z}"] = float(ess[z])
    metrics["train/ratio_l1_pairwise"] = dice.pairwise_l1(used, ctx.data.log_count)
    metrics["train/skill_accuracy"] = read.skill_accuracy(state)
    metrics["train/expert_accuracy"] = state.expert_accuracy
    metrics["train/recent_loss"] = float(np.mean(state.recent)) if state.recent else math.nan
    return metrics


@torch.no_grad()
def total_variation(log_a: Tensor, log_b: Tensor, log_count: Tensor | None) -> Tensor:
    """[Z] 0.5 mean_N |eta_a - eta_b| of two sets of normalised ratios [Z, R] (the rows
    weighted by what they stand for): the total variation between the skills' weighted
    data of two iterations. By blocks of rows: no [Z, R] temporary at 10M rows."""
    total = torch.zeros(log_a.shape[0], dtype=torch.float64)
    rows = log_a.shape[1]
    for start in range(0, rows, TV_BLOCK):
        part = slice(start, min(rows, start + TV_BLOCK))
        diff = (log_a[:, part].exp() - log_b[:, part].exp()).abs()
        if log_count is not None:
            diff = diff * log_count[part].exp()
        total += diff.sum(dim=1, dtype=torch.float64)
    mass = rows if log_count is None else float(log_count.exp().sum())
    return (0.5 * total / mass).float()


TV_BLOCK = 1 << 18
"""Rows per block of :func:`total_variation`."""
