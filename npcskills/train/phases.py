"""What a phase is, and what every phase is handed.

A phase is a small object with its step count, one gradient step and its finish, driven by
:meth:`npcskills.train.trainer.SkillTrainer.run`, a loop it does not own: while
:meth:`Phase.pending` says a step is due the loop takes :meth:`Phase.step` (and reports its
loss), else it calls :meth:`Phase.finish`, which ends the phase (True) or an inner boundary
such as a loop iteration (False); either way a checkpoint may follow. Every position of the
schedule lives in the :class:`~npcskills.train.state.TrainerState`, so the loop can stop and
resume between any two steps. Adding a phase: docs/architecture.md, "Add a phase".
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

from npcskills.algorithms import Algorithm
from npcskills.config.schema import TrainConfig
from npcskills.train.estimates import Estimates
from npcskills.train.multipliers import Multipliers
from npcskills.train.shaping import Sampler, TrainingData
from npcskills.train.state import TrainerState
from npcskills.train.two_groups import Descriptors, episode_descriptors


@dataclass(frozen=True)
class Context:
    """What every phase reads: the config, the data, the minibatches, the estimates."""

    config: TrainConfig
    algorithm: Algorithm
    data: TrainingData
    sample: Sampler
    read: Estimates
    multipliers: Multipliers
    members: int  # expert members: 1, or one independent SMODICE expert per skill (smodice)

    @cached_property
    def descriptors(self) -> Descriptors:
        """Every episode's descriptors, from one pass over the rows made once a training:
        ``extraction.focus: mode`` splits on them and the summary's mixed-play test reads
        them (through ``Outcome.descriptors``)."""
        return episode_descriptors(self.data, self.config.optimiser.chunk_size)


class Phase(Protocol):
    name: str

    def total(self) -> int:
        """Gradient steps of the phase over the whole run."""
        ...

    def done(self, state: TrainerState) -> int:
        """Of those, the steps done at ``state`` (the phase in progress)."""
        ...

    def pending(self, state: TrainerState) -> bool:
        """Whether a gradient step is due now."""
        ...

    def step(self, state: TrainerState) -> float:
        """One gradient step; returns its loss (the loop then counts the step)."""
        ...

    def after_step(self, state: TrainerState) -> None:
        """What follows a counted step (a snapshot, the ratios after the value steps)."""
        ...

    def finish(self, state: TrainerState) -> bool:
        """No step is due: end the phase (True) or an inner boundary (False)."""
        ...
