"""The trainer: the networks, the state, the phases, and the one loop that drives them.

:class:`SkillTrainer` builds everything from a config and the prepared data, then
:meth:`SkillTrainer.run` drives the algorithm's phases in order
(:mod:`npcskills.algorithms`): each phase is an object with its steps and its finish
(:mod:`npcskills.train.phases`), and every position of the schedule is part of the
:class:`~npcskills.train.state.TrainerState`, so :meth:`state_dict` taken between any two
gradient steps resumes exactly. Callers read the run through a narrow interface
(:meth:`progress`, :attr:`metrics`, :meth:`outcome`), never the trainer's parts.
Symbols follow docs/method.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from npcskills.algorithms import ALGORITHMS, PHASES, Algorithm
from npcskills.config.schema import TrainConfig
from npcskills.networks import EnsembleMLP, TanhGaussianPolicies
from npcskills.train.data import PreparedData
from npcskills.train.doi_loop import LoopPhase, SkillInitPhase
from npcskills.train.estimates import Estimates
from npcskills.train.extraction import PolicyPhase, episode_mass, left_out_rows
from npcskills.train.multipliers import Multipliers
from npcskills.train.phase0 import DiscriminatorPhase, ExpertValuePhase
from npcskills.train.phases import Context, Phase
from npcskills.train.shaping import Sampler, TrainingData, shape
from npcskills.train.state import Networks, initial_state
from npcskills.train.two_groups import Descriptors

__all__ = ["PHASES", "Outcome", "Progress", "SkillTrainer", "StepReport", "TrainingDiverged"]

LOSS_LIMIT = 1e8

PHASE_TYPES: dict[str, Callable[[Context, Tensor | None], Phase]] = {
    "discriminator": lambda ctx, _: DiscriminatorPhase(ctx),
    "expert_value": lambda ctx, _: ExpertValuePhase(ctx),
    "skill_init": lambda ctx, _: SkillInitPhase(ctx),
    "loop": lambda ctx, _: LoopPhase(ctx),
    "policy": lambda ctx, left_out: PolicyPhase(ctx, left_out),
}
"""Every phase name of :data:`~npcskills.algorithms.PHASES` -> how it is built (from
the context and the rows behaviour cloning leaves out)."""


class TrainingDiverged(RuntimeError):
    """A loss became NaN/inf or exploded; the message names phase, step and value."""


@dataclass(frozen=True)
class StepReport:
    phase: str
    iteration: int
    loss: float


@dataclass(frozen=True)
class Progress:
    """Where the run is: the phase in progress (or "done"), loop iterations done, gradient
    steps done of all."""

    phase: str
    iteration: int
    step: int
    steps_done: int
    total_steps: int
    stopped: dict[str, int]  # phase -> the iteration (loop) or step (policy) it stopped at


@dataclass(frozen=True)
class Outcome:
    """What a finished run hands on (summary, ratios.npz, policies.pt): shapes ``Z`` skills,
    ``M`` expert members, ``R`` value rows, of which ``n`` offline, ``T`` expert states."""

    algorithm: Algorithm
    n: int
    absorbing: int  # rows the absorbing row stands for (0: no terminals)
    log_count: Tensor | None  # [R]
    log_eta: Tensor  # [Z, R] unclipped
    weights: Tensor  # [Z, R] the log-weights behaviour cloning used (clipped when asked)
    log_eta_expert: Tensor  # [M, R]
    reward_expert: Tensor  # [M, R]
    expert_state_rewards: Tensor  # [M, T]
    kl: Tensor  # [Z] phi_z, unclipped
    imitation_weights: Tensor  # [Z] the weights behind log_eta
    ratio_iterations: list[int] | None  # per skill, the loop iteration its ratios are from
    expert_accuracy: float
    skill_accuracy: float  # on the held-out episodes
    skill_accuracy_fit: float  # on the rows q trained on
    offline_kl_to_expert: float
    policies: TanhGaussianPolicies
    policy_width: int  # k * P inputs
    action_width: int
    policy_snapshots: dict[int, dict[str, Tensor]]
    rows_left_out: float | None  # share of the rows behaviour cloning left out, or None
    stopped: dict[str, int]  # phase -> the iteration (loop) or step (policy) it stopped at
    held_out: list[list[float]]  # the policies' held-out losses per check, [checks][Z]
    episode_mask: Tensor | None  # [Z, E] the episodes each skill cloned; None: all
    episode: Tensor  # [N] each offline row's episode, 0..E-1 (the mask's columns)
    episode_mass: Tensor  # [Z, E] each skill's share of its weight on every episode
    descriptors: Descriptors | None  # every episode's (two_groups); None: weights uniform (bc)


class SkillTrainer:
    def __init__(self, config: TrainConfig, prepared: PreparedData) -> None:
        self.config = config
        self.algorithm = ALGORITHMS[config.algorithm]
        torch.manual_seed(config.seed)  # the networks' initialisation
        self.data = shape(prepared, config.seed)
        self.left_out = left_out_rows(config, self.data, prepared.dataset_path)
        members = config.skills if self.algorithm.member_per_skill else 1
        self.multipliers = Multipliers.of(config, self.algorithm)
        self.state = initial_state(
            build_networks(config, self.data, members, len(prepared.diversity_columns)),
            lr=config.optimiser.lr, seed=config.seed, first_phase=self.algorithm.phases[0],
            skills=config.skills, members=members, rows=self.data.rows,
            mu_init=config.loop.mu_init, weights_of=self.multipliers.weights,
        )
        self.read = Estimates(self.data, self.algorithm, config.skills,
                              config.optimiser.chunk_size, config.ratios.log_ratio_clip)
        self.context = Context(config, self.algorithm, self.data,
                               Sampler(self.data, config.optimiser.batch_size,
                                       self.state.generator),
                               self.read, self.multipliers, members)
        self.phases = self._build_phases()

    def _build_phases(self) -> dict[str, Phase]:
        """A fresh object per phase (derived caches empty)."""
        return {name: PHASE_TYPES[name](self.context, self.left_out)
                for name in self.algorithm.phases}

    # -- the loop ------------------------------------------------------------------------------
    def run(
        self,
        on_step: Callable[[StepReport], None] = lambda r: None,
        on_boundary: Callable[[], None] = lambda: None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> bool:
        """Train until done (True) or until ``should_stop`` (False, between two steps).

        ``on_boundary`` is called at every phase end and after every outer iteration: the
        moments to write a checkpoint.
        """
        state = self.state
        while state.phase != "done":
            if should_stop():
                return False
            phase = self.phases[state.phase]
            if phase.pending(state):
                self._count(phase.step(state), on_step)
                phase.after_step(state)
                continue
            if phase.finish(state):
                state.phase, state.step = self.algorithm.next_phase(state.phase), 0
                state.recent = []
            on_boundary()
        return True

    def _count(self, loss: float, on_step: Callable[[StepReport], None]) -> None:
        state = self.state
        if not math.isfinite(loss) or abs(loss) > LOSS_LIMIT:
            raise TrainingDiverged(
                f"the {state.phase} loss is {loss:g} at step {state.step}"
                + (f" of outer iteration {state.iteration}" if state.phase == "loop" else "")
                + "; lower 'optimiser.lr' or check the data"
            )
        state.step += 1
        state.recent = (state.recent + [loss])[-50:]
        on_step(StepReport(state.phase, state.iteration, loss))

    # -- what callers read ---------------------------------------------------------------------
    def progress(self) -> Progress:
        state = self.state
        done = 0
        for name in self.algorithm.phases:
            phase = self.phases[name]
            if name == state.phase:
                done += phase.done(state)
                break
            done += phase.total()
        return Progress(state.phase, state.iteration, state.step, done, self.total_steps(),
                        dict(state.stopped))

    def total_steps(self) -> int:
        return sum(self.phases[name].total() for name in self.algorithm.phases)

    @property
    def metrics(self) -> list[dict[str, float]]:
        """One row per loop iteration so far (metrics.jsonl)."""
        return self.state.history

    @property
    def expert_accuracy(self) -> float:
        return self.state.expert_accuracy

    def expert_logits(self, states: Tensor) -> Tensor:
        """The state discriminator's logits [M, H] of normalised expert-feature states."""
        return self.read.expert_logits(self.state, states)

    def offline_kl_to_expert(self) -> float:
        return self.read.offline_kl_to_expert(self.state)

    def expert_log_ratios(self) -> Tensor:
        """[N] log eta_E of the offline rows (the first expert member's)."""
        return self.state.log_eta_expert[0, : self.data.n]

    def ratio_iterations(self) -> list[int] | None:
        if not self.algorithm.doi_loop:
            return None
        return self.multipliers.ratio_iterations(self.state.history)

    @torch.no_grad()
    def outcome(self) -> Outcome:
        state, read, d = self.state, self.read, self.data
        weights = read.weights(state.log_eta)  # [Z, R], once for the ratios and the episodes
        mass = episode_mass(weights[:, : d.n], d.episode)  # [Z, E], once: a [Z, N] float64 pass
        return Outcome(
            algorithm=self.algorithm, n=d.n, absorbing=d.absorbing, log_count=d.log_count,
            log_eta=state.log_eta, weights=weights,
            log_eta_expert=state.log_eta_expert, reward_expert=state.reward_expert,
            expert_state_rewards=read.expert_state_rewards(state),
            kl=read.kl(state), imitation_weights=state.ratio_weights,
            ratio_iterations=self.ratio_iterations(),
            expert_accuracy=state.expert_accuracy,
            skill_accuracy=read.skill_accuracy(state),
            skill_accuracy_fit=read.skill_accuracy(state, d.fit_rows),
            offline_kl_to_expert=read.offline_kl_to_expert(state),
            policies=state.networks.policies, policy_width=d.policy.width,
            action_width=d.unit_actions.width, policy_snapshots=state.policy_snapshots,
            rows_left_out=None if self.left_out is None else float(self.left_out.float().mean()),
            stopped=dict(state.stopped), held_out=[list(c) for c in state.held_out],
            episode_mask=state.episode_mask, episode=d.episode, episode_mass=mass,
            descriptors=(None if self.algorithm.skill_ratios == "uniform"
                         else self.context.descriptors),
        )

    # -- saving --------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return self.state.to_dict()

    def load_state_dict(self, saved: dict[str, object]) -> None:
        """Restore :meth:`state_dict`'s output. The position is checked first: an unknown
        phase would otherwise make :meth:`run` loop forever without a step; a tampered
        tensor raises ``RuntimeError``/``KeyError``/``TypeError`` (the caller names the file)."""
        phase, step, iteration = saved["phase"], saved["step"], saved["iteration"]
        if phase not in (*self.algorithm.phases, "done"):
            raise ValueError(f"phase {phase!r:.40} is not one of {self.config.algorithm}'s: "
                             f"{', '.join(self.algorithm.phases)}, done")
        for name, value in (("step", step), ("iteration", iteration)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} is {value!r:.40}, expected a count")
        self.state.load(saved)
        self.phases = self._build_phases()


def build_networks(config: TrainConfig, data: TrainingData, members: int,
                   diversity_width: int) -> Networks:
    """Every network, in the order that fixes their initialisation (torch's global seed)."""
    z, h = config.skills, list(config.networks.hidden)
    return Networks(
        state_disc=EnsembleMLP(members, data.expert.shape[1], h, 1),
        expert_value=EnsembleMLP(members, data.value_in.width, h, 1),
        values=EnsembleMLP(z, data.value_in.width, h, 1),
        skill_disc=EnsembleMLP(config.loop.discriminator_heads, diversity_width, h, z),
        policies=TanhGaussianPolicies(z, data.policy.width, data.unit_actions.width,
                                      config.policy_layers()),
    )
