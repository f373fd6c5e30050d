"""The DICE arithmetic of docs/method.md as plain tensor functions.

Shapes: ``Z`` skills (or ensemble members), ``B`` a minibatch, ``N`` the whole dataset.
Every function here is pure, so the tabular exactness test can call it directly.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def advantages(
    reward: Tensor, value: Tensor, next_value: Tensor, not_done: Tensor, gamma: float
) -> Tensor:
    """e(s, a, s') = R + gamma * (1 - terminal) * V(s') - V(s); all [..., B]."""
    return reward + gamma * not_done * next_value - value


def kl_dual_loss(e: Tensor, initial_value: Tensor, gamma: float) -> Tensor:
    """The KL dual per row: (1 - gamma) * mean V(s0) + logsumexp_batch(e) - log(batch).

    e: [Z, B] advantages, initial_value: [Z, B0] values of initial states -> [Z].
    logsumexp, never log(mean(exp(e))), which overflows (docs/method.md, step 2).
    """
    batch = e.shape[-1]
    return (1.0 - gamma) * initial_value.mean(dim=-1) + torch.logsumexp(e, dim=-1) - math.log(batch)


def log_ratios(e_all: Tensor) -> Tensor:
    """log eta = e - logsumexp_N(e) + log N, so that mean(eta) = 1; e_all: [Z, N]."""
    n = e_all.shape[-1]
    return e_all - torch.logsumexp(e_all, dim=-1, keepdim=True) + math.log(n)


def kl_estimate(log_eta: Tensor, log_eta_expert: Tensor) -> Tensor:
    """phi_z = mean_N[eta_z * (log eta_z - log eta_E)], an estimate of KL(d_z || d_E); [Z]."""
    return (log_eta.exp() * (log_eta - log_eta_expert)).mean(dim=-1)


def effective_sample_size(log_eta: Tensor) -> Tensor:
    """(sum eta)^2 / sum eta^2 per row, computed in log space; [Z]."""
    return (2 * torch.logsumexp(log_eta, dim=-1) - torch.logsumexp(2 * log_eta, dim=-1)).exp()


def pairwise_l1(log_eta: Tensor) -> float:
    """Mean over skill pairs i < j of mean_N |eta_i - eta_j| (0 for a single skill)."""
    z = log_eta.shape[0]
    if z < 2:
        return 0.0
    eta = log_eta.exp()
    total = sum((eta[i] - eta[j]).abs().mean().item() for i in range(z) for j in range(i + 1, z))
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


def multiplier_step(mu: Tensor, phi: Tensor, epsilon: float, lr: float) -> Tensor:
    """mu <- mu + lr * sigma'(mu) * (phi - epsilon): more imitation weight past epsilon."""
    s = torch.sigmoid(mu)
    return mu + lr * s * (1 - s) * (phi - epsilon)
