"""Everything training changes, in one dataclass that saves and loads itself from its fields.

:class:`TrainerState` is the whole of a run's mutable state: the networks and their
optimisers, the minibatch generator, the position in the schedule, the ratios, the
multipliers and the metrics so far. :meth:`TrainerState.to_dict` walks its fields, so a new
field is in every checkpoint without being listed again; :meth:`TrainerState.load` restores
them in place. Taken between any two gradient steps, the state resumes exactly. Values
derived from it (a loop iteration's reward, the behaviour-cloning weights) are not state:
the phases rebuild them. Shapes: ``Z`` skills, ``M`` expert members, ``R`` value rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import torch
from torch import Tensor, nn

from npcskills.networks import EnsembleMLP, TanhGaussianPolicies
from npcskills.train.adam import Adam


@dataclass
class Networks:
    """The trained networks, in the order they are built (which fixes their initialisation)."""

    state_disc: EnsembleMLP  # [M] the state discriminator D(Pi_E(s))
    expert_value: EnsembleMLP  # [M] the expert's KL dual V_E
    values: EnsembleMLP  # [Z] the skills' duals V_z
    skill_disc: EnsembleMLP  # [K] heads of the skill discriminator q(z | Pi_D(s))
    policies: TanhGaussianPolicies  # [Z]

    def named(self) -> dict[str, nn.Module]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


OPTIONAL: dict[str, Any] = {"mu_scale": None, "policy_snapshots": {}, "feasible_log_eta": None,
                            "ratio_change": [], "settled": 0, "held_out": [], "stopped": {},
                            "episode_mask": None}
"""Fields that checkpoints from before they existed lack, and what they then start as
(``mu_scale`` None: ones, as a new run's)."""


@dataclass
class TrainerState:
    networks: Networks  # saved as "modules": each network's state_dict
    optimizers: dict[str, Adam]  # one Adam per network, by its name
    generator: torch.Generator  # every minibatch draw; saved as its state
    phase: str  # the phase in progress, or "done"
    step: int  # gradient steps done in the phase (in the loop: in the iteration)
    iteration: int  # loop iterations done
    mu: Tensor  # [Z] the logit of the imitation weight w in use
    mu_integral: Tensor  # [Z] the gradient-step (integral) part of mu
    last_error: Tensor | None  # [Z] (phi - eps) / eps of the last iteration
    mu_scale: Tensor  # [Z] each multiplier's step size (dice.step_scale)
    reward_expert: Tensor  # [M, R] R_E(s) = D(Pi_E(s))
    log_eta_expert: Tensor  # [M, R]
    log_eta: Tensor  # [Z, R] the skills' ratios, unclipped
    ratio_weights: Tensor  # [Z] the imitation weights behind log_eta
    expert_accuracy: float  # the state discriminator's expert-vs-offline accuracy
    history: list[dict[str, float]]  # one metrics row per loop iteration
    recent: list[float]  # the last losses of the phase in progress (at most 50)
    skill_labels: Tensor | None  # [N] the k-means partition skill_init fits
    # the policies' snapshots for selection by rollouts, by step
    policy_snapshots: dict[int, dict[str, Tensor]] = field(default_factory=dict)
    # each skill's ratios at its last loop iterate within budget (multipliers.settle)
    feasible_log_eta: Tensor | None = None  # [Z, R]
    # when training stops (docs/training.md, "When training stops"): each skill's total
    # variation between its last two ratios, loop iterations settled in a row, the
    # policies' held-out losses per check ([checks][Z]), and where a phase stopped early
    ratio_change: list[float] = field(default_factory=list)  # [Z]
    settled: int = 0
    held_out: list[list[float]] = field(default_factory=list)
    stopped: dict[str, int] = field(default_factory=dict)  # phase -> its step (loop: iteration)
    # the episodes each skill clones (extraction.focus), [Z, E] bool; None: all
    episode_mask: Tensor | None = None

    def to_dict(self) -> dict[str, Any]:
        """Every field, the networks and optimisers as their state_dicts, the generator as
        its state: what ``checkpoint.pt`` holds (``torch.save``, read ``weights_only``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "networks":
                out["modules"] = {k: m.state_dict() for k, m in value.named().items()}
            elif f.name == "optimizers":
                out["optimizers"] = {k: o.state_dict() for k, o in value.items()}
            elif f.name == "generator":
                out["generator"] = value.get_state()
            else:
                out[f.name] = value
        return out

    def load(self, saved: dict[str, Any]) -> None:
        """Restore :meth:`to_dict`'s output in place (a key missing raises ``KeyError``, a
        tensor that does not fit ``RuntimeError``: the caller names the file)."""
        for name, module in self.networks.named().items():
            module.load_state_dict(saved["modules"][name])
        for name, optimizer in self.optimizers.items():
            optimizer.load_state_dict(saved["optimizers"][name])
        self.generator.set_state(saved["generator"])
        for f in fields(self):
            if f.name in ("networks", "optimizers", "generator"):
                continue
            value = saved[f.name] if f.name not in OPTIONAL else saved.get(f.name, OPTIONAL[f.name])
            if isinstance(value, (list, dict)):
                value = type(value)(value)  # a copy: the saved dict stays as it was
            setattr(self, f.name, value)
        if self.mu_scale is None:
            self.mu_scale = torch.ones_like(self.mu)

    def apply(self, name: str, loss: Tensor, lr: float) -> None:
        """One Adam step of network ``name`` on ``loss`` at learning rate ``lr``."""
        optimizer = self.optimizers[name]
        for group in optimizer.param_groups:
            group["lr"] = lr
        optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        optimizer.step()


def initial_state(
    networks: Networks, lr: float, seed: int, first_phase: str, skills: int, members: int,
    rows: int, mu_init: float, weights_of: Callable[[Tensor], Tensor],
) -> TrainerState:
    """A new run's state: nothing trained, every skill's ratios zero, mu at ``mu_init``;
    ``weights_of`` gives the imitation weights [Z] at a mu."""
    mu = torch.full((skills,), float(mu_init))
    return TrainerState(
        networks=networks,
        optimizers={name: Adam(module.parameters(), lr=lr)
                    for name, module in networks.named().items()},
        generator=torch.Generator().manual_seed(seed + 1),
        phase=first_phase, step=0, iteration=0,
        mu=mu, mu_integral=mu.clone(), last_error=None, mu_scale=torch.ones(skills),
        reward_expert=torch.zeros(members, rows),
        log_eta_expert=torch.zeros(members, rows),
        log_eta=torch.zeros(skills, rows),
        ratio_weights=weights_of(mu).clone(),
        expert_accuracy=math.nan,
        history=[], recent=[], skill_labels=None,
    )
