"""The DICE arithmetic of docs/method.md as plain tensor functions.

Shapes: ``Z`` skills (or ensemble members), ``B`` a minibatch, ``N`` the whole dataset.
Every function here is pure, so the tabular exactness test can call it directly.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def advantages(
    reward: Tensor, value: Tensor, next_value: Tensor, not_done: Tensor, gamma: float,
    inplace: bool = False,
) -> Tensor:
    """e(s, a, s') = R + gamma * (1 - terminal) * V(s') - V(s); all [..., B]. ``inplace``
    writes e over ``next_value`` (a full-dataset pass: no [Z, N] temporaries; the same bits,
    as not_done is 0 or 1)."""
    if inplace:
        return next_value.mul_(not_done).mul_(gamma).add_(reward).sub_(value)
    return reward + gamma * not_done * next_value - value


def kl_dual_loss(
    e: Tensor, initial_value: Tensor, gamma: float, log_count: Tensor | None = None
) -> Tensor:
    """The KL dual per row: (1 - gamma) * mean V(s0) + logsumexp_batch(e) - log(batch).

    e: [Z, B] advantages, initial_value: [Z, B0] values of initial states -> [Z].
    ``log_count`` [..., B]: log-multiplicities of the batch's rows (the absorbing row stands
    for many identical rows), so that the mean inside the log is over the rows they stand
    for; None: every row once.
    logsumexp, never log(mean(exp(e))), which overflows (docs/method.md, step 2).
    """
    start = (1.0 - gamma) * initial_value.mean(dim=-1)
    if log_count is None:
        return start + torch.logsumexp(e, dim=-1) - math.log(e.shape[-1])
    log_count = log_count.expand_as(e)
    return start + torch.logsumexp(e + log_count, dim=-1) - torch.logsumexp(log_count, dim=-1)


def log_ratios(e_all: Tensor, log_count: Tensor | None = None, inplace: bool = False) -> Tensor:
    """log eta = e - logsumexp_N(e) + log N, so that mean(eta) = 1; e_all: [Z, N]. With
    ``log_count`` [N], the mean is over the rows the entries stand for. ``inplace`` writes
    the result over ``e_all``."""
    total: float | Tensor
    if log_count is None:
        lse, total = torch.logsumexp(e_all, dim=-1, keepdim=True), math.log(e_all.shape[-1])
    else:
        lse = torch.logsumexp(e_all + log_count, dim=-1, keepdim=True)
        total = torch.logsumexp(log_count, dim=-1)
    return e_all.sub_(lse).add_(total) if inplace else e_all - lse + total


def _mean(x: Tensor, log_count: Tensor | None) -> Tensor:
    """Mean over the last axis, each entry counted exp(log_count) times."""
    if log_count is None:
        return x.mean(dim=-1)
    count = log_count.exp()
    return (x * count).sum(dim=-1) / count.sum()


def kl_estimate(
    log_eta: Tensor, log_eta_expert: Tensor, log_count: Tensor | None = None
) -> Tensor:
    """phi_z = mean_N[eta_z * (log eta_z - log eta_E)], an estimate of KL(d_z || d_E); [Z]."""
    return _mean(log_eta.exp() * (log_eta - log_eta_expert), log_count)


def effective_sample_size(log_eta: Tensor, log_count: Tensor | None = None) -> Tensor:
    """(sum eta)^2 / sum eta^2 per row, computed in log space; [Z]."""
    if log_count is None:
        return (2 * torch.logsumexp(log_eta, dim=-1) - torch.logsumexp(2 * log_eta, dim=-1)).exp()
    first = torch.logsumexp(log_eta + log_count, dim=-1)
    return (2 * first - torch.logsumexp(2 * log_eta + log_count, dim=-1)).exp()


def pairwise_l1(log_eta: Tensor, log_count: Tensor | None = None) -> float:
    """Mean over skill pairs i < j of mean_N |eta_i - eta_j| (0 for a single skill)."""
    z = log_eta.shape[0]
    if z < 2:
        return 0.0
    eta = log_eta.exp()
    total = sum(
        _mean((eta[i] - eta[j]).abs(), log_count).item()
        for i in range(z)
        for j in range(i + 1, z)
    )
    return total / (z * (z - 1) / 2)


def diversity_reward(log_q: Tensor, skills: int) -> Tensor:
    """r_div_z(s) = log(|Z| * q(z | s)) / |Z|; log_q: [..., Z] -> [..., Z]."""
    return (log_q + math.log(skills)) / skills


def disdain_bonus(log_q_heads: Tensor) -> Tensor:
    """DISDAIN: H[mean_k q_k] - mean_k H[q_k]; log_q_heads: [K, ..., Z] -> [...]."""
    q = log_q_heads.exp()
    mean_q = q.mean(dim=0)
    entropy_of_mean = -(mean_q * mean_q.clamp_min(1e-12).log()).sum(dim=-1)
    mean_entropy = -(q * log_q_heads).sum(dim=-1).mean(dim=0)
    return entropy_of_mean - mean_entropy


def relative_excess(phi: Tensor, epsilon: float, floor: float) -> Tensor:
    """(phi - epsilon) / max(epsilon, floor), bounded to [-1, 1]; [Z]."""
    return ((phi - epsilon) / max(epsilon, floor)).clamp(-1.0, 1.0)


def multiplier_step(mu: Tensor, error: Tensor, lr: float, scale: Tensor | float = 1.0) -> Tensor:
    """mu <- mu + lr * sigma'(0) * scale * e, e the relative excess of phi over epsilon
    (:func:`relative_excess`, bounded to [-1, 1]): more imitation weight past epsilon.

    The Lagrangian's own gradient in mu is sigma'(mu) (phi - epsilon). Its factor sigma'(mu)
    vanishes at both ends, so a weight that reached 0.01 or 0.99 stays there for many
    iterations whatever the KL does (measured on the walker demo:
    docs/results/2026-12-15-multiplier-step.md). The step here fixes that factor at
    sigma'(0) = 1/4, a preconditioned step with the same fixed point (phi = epsilon); the
    error is scaled by epsilon and bounded, so that one spike of the KL moves mu by at most
    lr / 4; ``scale`` [Z] is each skill's step size (:func:`step_scale`).
    """
    return mu + lr * 0.25 * scale * error


STEP_SHRINK, STEP_GROW = 0.5, 1.2
"""Rprop's factors (Riedmiller and Braun, 1993)."""


def step_scale(scale: Tensor, error: Tensor, last_error: Tensor | None) -> Tensor:
    """Each skill's multiplier step size, in (0, 1]: halved when its error changed sign since
    the last iteration (the step overshot the boundary), else grown by 1.2 up to 1. A skill
    whose KL jumps between far below and far above epsilon from one weight to the next (as
    on the walker and quadruped demos: docs/results/2026-12-15-multiplier-step.md)
    otherwise swings between the two for ever."""
    if last_error is None:
        return scale
    flipped = error * last_error < 0
    return torch.where(flipped, scale * STEP_SHRINK, (scale * STEP_GROW).clamp(max=1.0))
