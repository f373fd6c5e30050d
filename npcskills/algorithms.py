"""The training algorithms, each a small declared record that the trainer reads.

What differs between ``doi``, ``smodice`` and ``bc`` is written here once: how many expert
members Phase 0 trains, whether the DOI loop runs, the imitation weight, what the KL
estimates are measured against, what the skills' ratios start from, and the phases in
order. ``SkillTrainer.total_steps`` and ``steps_done`` walk the same phase list that
``run`` follows. Adding an algorithm is one record here plus any step functions it needs
in the trainer (docs/architecture.md, "Add an algorithm"). This module imports no torch.
"""

from __future__ import annotations

from dataclasses import dataclass

PHASES = ("discriminator", "expert_value", "skill_init", "loop", "policy")
"""Every phase the trainer knows, in the only order they may run."""


@dataclass(frozen=True)
class Algorithm:
    name: str
    description: str
    member_per_skill: bool
    """Phase 0 trains one expert (False) or an independent one per skill (True)."""
    imitation_weight: float | None
    """The fixed weight on imitation, or None: sigma(mu_z), learned by the DOI loop."""
    kl_reference: str
    """``"expert"``: phi_z against eta_E; ``"members_mean"``: against the members' mean."""
    skill_ratios: str
    """What the skills' ratios are after Phase 0: ``"expert"`` (eta_E for every skill,
    then the loop), ``"members"`` (each skill its own member's eta_E), ``"uniform"`` (1)."""
    phases: tuple[str, ...]

    def __post_init__(self) -> None:
        assert all(p in PHASES for p in self.phases), self.phases
        assert list(self.phases) == sorted(self.phases, key=PHASES.index), self.phases
        assert self.kl_reference in ("expert", "members_mean")
        assert self.skill_ratios in ("expert", "members", "uniform")

    @property
    def doi_loop(self) -> bool:
        return "loop" in self.phases

    def next_phase(self, phase: str) -> str:
        """The phase after ``phase``; ``"done"`` after the last."""
        i = self.phases.index(phase)
        return self.phases[i + 1] if i + 1 < len(self.phases) else "done"


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm(
            name="doi",
            description="diverse skills under KL constraints (the DOI loop)",
            member_per_skill=False,
            imitation_weight=None,
            kl_reference="expert",
            skill_ratios="expert",
            phases=("discriminator", "expert_value", "skill_init", "loop", "policy"),
        ),
        Algorithm(
            name="smodice",
            description="every skill an independent SMODICE expert (the seed-noise floor)",
            member_per_skill=True,
            imitation_weight=1.0,
            kl_reference="members_mean",
            skill_ratios="members",
            phases=("discriminator", "expert_value", "policy"),
        ),
        Algorithm(
            name="bc",
            description="behaviour cloning of all the offline data (uniform weights)",
            member_per_skill=False,
            imitation_weight=0.0,
            kl_reference="expert",
            skill_ratios="uniform",
            phases=("discriminator", "expert_value", "policy"),
        ),
    )
}
