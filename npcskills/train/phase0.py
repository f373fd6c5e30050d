"""Phase 0: the expert's ratios (SMODICE), and the KL dual every value function is fit with.

:class:`DiscriminatorPhase` fits the state discriminator D(Pi_E(s)), whose logit is the
expert reward R_E; :class:`ExpertValuePhase` fits the expert's KL dual V_E on it, whose
advantages give log eta_E over the data (docs/method.md, steps 1-2). :func:`dual_step` and
:func:`all_log_ratios` are the dual's step and full pass, which the loop's values use too.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from npcskills.config.schema import EXACT
from npcskills.networks import EnsembleMLP
from npcskills.train import dice
from npcskills.train.phases import Context
from npcskills.train.state import TrainerState


def annealed(state: TrainerState, steps: int) -> float:
    """The learning-rate factor of Phase 0's fits at this step: 1 for the first half, then
    linearly down to 1/steps at the last step. Phase 0's ratios are read off the final
    iterate, and a constant rate leaves it jittering about the optimum (a ratio error of a
    few percent from the value fit alone at the defaults; docs/method.md). A function of the
    step, so a resumed run anneals exactly as an uninterrupted one."""
    return min(1.0, 2.0 * (steps - state.step) / steps)


def _values_of(module: EnsembleMLP, states: Tensor) -> Tensor:
    out: Tensor = module(states)[..., 0]
    return out  # [members, B, D] -> [members, B]


def dual_step(ctx: Context, state: TrainerState, name: str, module: EnsembleMLP,
              reward: Tensor, lr_scale: float = 1.0) -> float:
    """One KL-dual step for ``module``'s members; reward: [members, R]."""
    members = reward.shape[0]
    idx, log_count = ctx.sample.virtual_rows(members)  # [members, B]
    d = ctx.data
    value = _values_of(module, d.value_in.gather(idx))
    next_value = _values_of(module, d.value_next_in.gather(idx))
    into = exact_absorbing(ctx)
    if into is not None:  # V(s_abs) exact given the rest: a constant of the step
        v_abs = absorbing_values(ctx, module, reward, TERMINAL_ROWS_PER_STEP)[:, None]
        value = torch.where(idx == d.n, v_abs, value)
        next_value = torch.where(into[idx], v_abs, next_value)
    e = dice.advantages(torch.gather(reward, 1, idx), value, next_value, d.not_done[idx],
                        ctx.config.ratios.gamma)
    loss = dice.kl_dual_loss(
        e, _values_of(module, ctx.sample.initial_states(members)), ctx.config.ratios.gamma,
        log_count,
    ).sum()
    state.apply(name, loss, ctx.config.optimiser.lr * lr_scale)
    return float(loss.detach()) / members


def exact_absorbing(ctx: Context) -> Tensor | None:
    """[R] the rows that read V(s_abs) (the terminal rows' next state, the absorbing row)
    when it is :func:`absorbing_values` (``experimental.absorbing_value: exact`` on data with
    terminals); None when it is the value network's output."""
    if ctx.config.experimental.absorbing_value != EXACT:
        return None
    return ctx.data.into_absorbing


TERMINAL_ROWS_PER_STEP = 4096
"""The terminal rows a dual step reads for V(s_abs): all of them up to this many, else this
many evenly spaced (an estimate; the full passes always read all of them)."""


@torch.no_grad()
def absorbing_values(ctx: Context, module: EnsembleMLP, reward: Tensor,
                     limit: int | None = None) -> Tensor:
    """[members] the V(s_abs) that minimises the KL dual given every other state's value.

    V(s_abs) appears in the dual's terminal rows, e_t = R_t + gamma V(s_abs) - V(s_t), and
    in the absorbing row, e_a = R_a - (1 - gamma) V(s_abs), which stands for A rows. Its
    derivative is zero (the dual is convex in it) where the absorbing mass is
    gamma / (1 - gamma) times the mass entering it, the flow of occupancy:

        V(s_abs) = R_a + log((1 - gamma) A / gamma) - logsumexp_t(R_t - V(s_t)).

    A network fitted to V(s_abs) by minibatches (``experimental.absorbing_value: fitted``,
    the default) does not get there: the absorbing row's own gradient is scaled by
    1 - gamma and the terminal rows that pull it down are few (45 in the walker's 54,336),
    so on the walker it stayed near its initial 0 while the falling episodes' states sat
    near -25, and a terminal row took a skill's whole weight (ESS 1, KL 8.9). In motion the
    exact value mended that skill and left others slow on the walker and the quadruped, so
    it is not the default (docs/results/2026-12-21-absorbing-value.md). ``limit``: read at
    most this many terminal rows, evenly spaced, the sum scaled up to all of them."""
    d = ctx.data
    terminal = d.terminal_index
    if limit is not None and len(terminal) > limit:
        terminal = terminal[torch.linspace(0, len(terminal) - 1, limit).long()]
    values = torch.cat([_values_of(module, x) for x in
                        d.value_in.chunks(ctx.config.optimiser.chunk_size, terminal)], dim=1)
    gamma = ctx.config.ratios.gamma
    spread = torch.logsumexp(reward[:, terminal] - values, dim=1)
    spread = spread + math.log(len(d.terminal_index) / len(terminal))
    return reward[:, d.n] + math.log((1 - gamma) * d.absorbing / gamma) - spread


@torch.no_grad()
def all_log_ratios(ctx: Context, module: EnsembleMLP, reward: Tensor) -> Tensor:
    """log eta over the whole dataset for every member of ``module``; [members, R]."""
    d, read = ctx.data, ctx.read
    v = read.chunked(lambda s: _values_of(module, s), d.value_in)
    v_next = read.chunked(lambda s: _values_of(module, s), d.value_next_in)
    into = exact_absorbing(ctx)
    if into is not None:
        v_abs = absorbing_values(ctx, module, reward)  # [members]
        v[:, d.n] = v_abs
        v_next[:, into] = v_abs[:, None]
    # in place: at 10M rows every [Z, N] temporary is 200 MB (benchmarks/big_data.py)
    e = dice.advantages(reward, v, v_next, d.not_done, ctx.config.ratios.gamma, inplace=True)
    return dice.log_ratios(e, d.log_count, inplace=True)


class DiscriminatorPhase:
    name = "discriminator"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.steps = ctx.config.ratios.discriminator_steps

    def total(self) -> int:
        return self.steps

    def done(self, state: TrainerState) -> int:
        return state.step

    def pending(self, state: TrainerState) -> bool:
        return state.step < self.steps

    def step(self, state: TrainerState) -> float:
        ctx = self.ctx
        b, m = ctx.config.optimiser.batch_size, ctx.members
        expert = ctx.sample.expert_states(m)  # [M, B, E]
        offline = ctx.data.disc_in.gather(ctx.sample.draw_virtual(m, b))  # [M, B, E]
        logits = ctx.read.disc_logits
        bce = (F.softplus(-logits(state, expert)).mean(dim=1)
               + F.softplus(logits(state, offline)).mean(dim=1))  # [M]
        alpha = torch.rand(m, b, 1, generator=ctx.sample.generator)
        mix = (alpha * expert + (1 - alpha) * offline).requires_grad_(True)
        (grad,) = torch.autograd.grad(logits(state, mix).sum(), mix, create_graph=True)
        # one-sided (a Lipschitz bound, Petzka et al., ICLR 2018): the two-sided WGAN-GP form
        # (norm - 1)^2 also pushes small slopes up to 1, which held the logits far from
        # log(d_E / d_O) on a tabular problem (docs/method.md)
        penalty = ctx.config.ratios.gradient_penalty * (
            F.relu(grad.norm(dim=-1) - 1) ** 2).mean(dim=1)
        loss = (bce + penalty).sum()
        state.apply("state_disc", loss, ctx.config.optimiser.lr * annealed(state, self.steps))
        return float(loss.detach()) / m

    def after_step(self, state: TrainerState) -> None:
        pass

    @torch.no_grad()
    def finish(self, state: TrainerState) -> bool:
        read, n = self.ctx.read, self.ctx.data.n
        logits = read.disc_logits
        state.reward_expert = read.chunked(lambda x: logits(state, x), self.ctx.data.disc_in)
        expert_hits = (read.expert_state_rewards(state) > 0).float().mean()
        offline_hits = (state.reward_expert[:, :n] < 0).float().mean()
        state.expert_accuracy = float((expert_hits + offline_hits) / 2)
        return True


class ExpertValuePhase:
    name = "expert_value"

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.steps = ctx.config.ratios.expert_value_steps

    def total(self) -> int:
        return self.steps

    def done(self, state: TrainerState) -> int:
        return state.step

    def pending(self, state: TrainerState) -> bool:
        return state.step < self.steps

    def step(self, state: TrainerState) -> float:
        return dual_step(self.ctx, state, "expert_value", state.networks.expert_value,
                         state.reward_expert, annealed(state, self.steps))

    def after_step(self, state: TrainerState) -> None:
        pass

    def finish(self, state: TrainerState) -> bool:
        """log eta_E, and what the skills' ratios start from (the algorithm's record)."""
        state.log_eta_expert = all_log_ratios(self.ctx, state.networks.expert_value,
                                              state.reward_expert)
        start = self.ctx.algorithm.skill_ratios
        if start == "members":
            state.log_eta = state.log_eta_expert.clone()
        elif start == "uniform":
            state.log_eta = torch.zeros_like(state.log_eta)
        else:
            state.log_eta = state.log_eta_expert.expand_as(state.log_eta).clone()
        if self.ctx.algorithm.doi_loop:
            _warm_start_values(state)
        return True


@torch.no_grad()
def _warm_start_values(state: TrainerState) -> None:
    """Start every V_z at exactly 0 (the last layer zeroed; the hidden layers keep their
    random features, so gradients still reach them). The Phase-1 reward already holds
    log eta_E, so with V_z = 0 the first ratios are eta_E: every skill begins as the
    SMODICE expert. Copying V_E instead would count the expert shaping twice (ratios
    sharper than eta_E; docs/method.md)."""
    for param in state.networks.values.net[-1].parameters():
        param.zero_()
