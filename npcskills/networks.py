"""Batched ensembles: every skill's network in one set of tensors, one forward pass for all.

A ``VectorizedLinear`` holds ``[Z, in, out]`` weights and maps ``[Z, B, in]`` to
``[Z, B, out]`` with one batched matmul (the CORL "vectorised linear" layer), so |Z| skills
cost one kernel launch per layer instead of |Z| (docs/method.md, "What is computed").
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class VectorizedLinear(nn.Module):
    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        # the same initialisation as nn.Linear, independently for every member
        bound = 1.0 / math.sqrt(in_features) if in_features > 0 else 0.0
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        # x: [Z, B, in] -> [Z, B, out]
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleMLP(nn.Module):
    """``members`` independent MLPs ``in -> hidden... -> out`` with ReLU between layers."""

    def __init__(
        self, members: int, in_features: int, hidden: list[int], out_features: int
    ) -> None:
        super().__init__()
        sizes = [in_features, *hidden, out_features]
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(VectorizedLinear(members, a, b))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)
        self.members = members

    def forward(self, x: Tensor) -> Tensor:
        # x: [Z, B, in] (or [B, in], shared by every member) -> [Z, B, out]
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.members, -1, -1)
        out: Tensor = self.net(x)
        return out

    def linear_layers(self) -> list[tuple[Tensor, Tensor]]:
        """Every linear layer in order as ``(weight [Z, in, out], bias [Z, out])``, ReLU
        between consecutive ones: what an exporter needs to rebuild the network."""
        return [
            (layer.weight.detach(), layer.bias.detach()[:, 0, :])
            for layer in self.net
            if isinstance(layer, VectorizedLinear)
        ]


LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
ACTION_EPS = 1e-3  # dataset actions at the bounds are pulled in by this much before atanh


class TanhGaussianPolicies(nn.Module):
    """|Z| Gaussian policies squashed by tanh into [-1, 1] (scaling to bounds is the caller's).

    The deterministic action is ``tanh(mean)``; that is what the export bakes in.
    """

    def __init__(self, members: int, obs_dim: int, act_dim: int, hidden: list[int]) -> None:
        super().__init__()
        self.body = EnsembleMLP(members, obs_dim, hidden, 2 * act_dim)
        self.act_dim = act_dim

    @classmethod
    def from_state(
        cls, members: int, obs_dim: int, act_dim: int, hidden: list[int],
        state: dict[str, Tensor],
    ) -> TanhGaussianPolicies:
        """The policies rebuilt from saved weights, in eval mode (the one place that does)."""
        net = cls(members, obs_dim, act_dim, hidden)
        net.load_state_dict(state)
        net.eval()
        return net

    def mean_layers(self) -> list[tuple[Tensor, Tensor]]:
        """The layers of the deterministic action's pre-tanh mean: every linear layer, the
        last one cut to its first ``act_dim`` outputs (the rest are the log std)."""
        layers = self.body.linear_layers()
        weight, bias = layers[-1]
        layers[-1] = (weight[:, :, : self.act_dim], bias[:, : self.act_dim])
        return layers

    def distribution(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        out = self.body(obs)  # [Z, B, 2A]
        mean, log_std = out[..., : self.act_dim], out[..., self.act_dim :]
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def log_prob(self, obs: Tensor, unit_action: Tensor) -> Tensor:
        """log pi(a | s) up to the tanh Jacobian (a constant for BC); unit_action in [-1, 1]."""
        mean, log_std = self.distribution(obs)
        u = torch.atanh(unit_action.clamp(-1 + ACTION_EPS, 1 - ACTION_EPS))
        z = (u - mean) / log_std.exp()
        return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(dim=-1)  # [Z, B]

    def deterministic(self, obs: Tensor) -> Tensor:
        mean, _ = self.distribution(obs)
        return torch.tanh(mean)
