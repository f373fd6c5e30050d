"""The skills' Lagrange multipliers: the weight on imitation each skill trains with.

After every loop iteration the controller moves each skill's logit mu_z by the relative excess
of its KL over epsilon (``dice.multiplier_step``, with Rprop's adaptive step size and the PID
Lagrangian's proportional and derivative terms), keeps each skill's last iterate within the
budget, and at the loop's end falls back to it for a skill whose last iterate is above
(docs/method.md, "The multiplier step"). Its numbers live in the
:class:`~npcskills.train.state.TrainerState`; the rules are here.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from npcskills.algorithms import Algorithm
from npcskills.config.schema import CONSTRAINT_TOLERANCE, TrainConfig
from npcskills.train import dice
from npcskills.train.state import TrainerState

EPSILON_FLOOR = 0.05  # the PID terms' scale for epsilon near 0 (nats)
MU_LIMIT = 5.0  # |mu_z| bound: sigma(mu) in [0.0067, 0.9933], so R_z / sigma(mu) stays finite


@dataclass(frozen=True)
class Multipliers:
    """The rules, for one config; every method reads or moves the state's multipliers."""

    skills: int
    epsilon: float
    lr_mu: float
    kp: float
    kd: float
    fixed: float | None  # the algorithm's (or experimental.imitation_weight's) pinned weight

    @classmethod
    def of(cls, config: TrainConfig, algorithm: Algorithm) -> Multipliers:
        fixed = algorithm.imitation_weight
        if fixed is None:
            fixed = config.experimental.imitation_weight
        return cls(config.skills, config.epsilon, config.loop.lr_mu,
                   config.experimental.mu_kp, config.experimental.mu_kd, fixed)

    def weights(self, mu: Tensor) -> Tensor:
        """[Z] the imitation weights: sigma(mu_z), or the pinned weight."""
        if self.fixed is None:
            return torch.sigmoid(mu)
        return torch.full_like(mu, self.fixed)

    def within(self, row: dict[str, float]) -> list[bool]:
        """Per skill, whether a metrics row's KL is within CONSTRAINT_TOLERANCE x epsilon."""
        bound = CONSTRAINT_TOLERANCE * self.epsilon
        return [row[f"train/kl/{z}"] <= bound for z in range(self.skills)]

    @torch.no_grad()
    def after_iteration(self, state: TrainerState, phi: Tensor) -> None:
        """Keep the iterate of every skill within budget, then step the multipliers (unless
        they are pinned). ``state.history[-1]`` is the iteration's metrics row."""
        ok = torch.tensor(self.within(state.history[-1]))  # [Z], the rule ratio_iterations reads
        if bool(ok.any()):
            if state.feasible_log_eta is None:
                state.feasible_log_eta = state.log_eta.clone()
            else:
                state.feasible_log_eta[ok] = state.log_eta[ok]
        if self.fixed is None:
            self.step(state, phi)

    def step(self, state: TrainerState, phi: Tensor) -> None:
        """The preconditioned, bounded step of ``dice.multiplier_step`` with each skill's
        adaptive step size (the integral), plus the PID Lagrangian's proportional and
        derivative terms (Stooke, Achiam and Abbeel, ICML 2020) on the same relative excess
        (docs/method.md, "The multiplier step")."""
        error = dice.relative_excess(phi, self.epsilon, EPSILON_FLOOR)  # [Z]
        state.mu_scale = dice.step_scale(state.mu_scale, error, state.last_error)
        integral = dice.multiplier_step(state.mu_integral, error, self.lr_mu, state.mu_scale)
        state.mu_integral = integral.clamp(-MU_LIMIT, MU_LIMIT)
        last = state.last_error
        rise = (error - last).clamp_min(0) if last is not None else 0.0
        state.last_error = error
        mu = state.mu_integral + self.kp * error + self.kd * rise
        state.mu = mu.clamp(-MU_LIMIT, MU_LIMIT)

    def ratio_iterations(self, history: list[dict[str, float]]) -> list[int]:
        """The loop iteration (from 0, as in metrics.jsonl) whose ratios each skill's policy
        trains on: the last, or, when the last was above budget, the skill's last iteration
        within it (:meth:`settle`); -1 before any iteration. Derived from the history."""
        last = len(history) - 1
        within = [self.within(row) for row in history]
        out = []
        for z in range(self.skills):
            ok = [i for i in range(last + 1) if within[i][z]]
            out.append(ok[-1] if last >= 0 and not within[last][z] and ok else last)
        return out

    @torch.no_grad()
    def settle(self, state: TrainerState) -> None:
        """At the loop's end, a skill above CONSTRAINT_TOLERANCE x epsilon falls back to its
        last iterate within the budget (its ratios and the weight behind them), when it had
        one. The multipliers do not always settle: an oscillation about the boundary was
        measured on the walker demo (docs/method.md, "The multiplier step"); keeping a
        feasible iterate is the usual answer of constrained optimisation to iterates that
        oscillate about the boundary."""
        last = len(state.history) - 1
        for z, it in enumerate(self.ratio_iterations(state.history)):
            if it != last:
                assert state.feasible_log_eta is not None
                state.log_eta[z] = state.feasible_log_eta[z]
                state.ratio_weights[z] = state.history[it][f"train/imitation_weight/{z}"]
        state.feasible_log_eta = None  # [Z, R] freed before the policies train
