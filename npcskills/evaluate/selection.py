"""Policy selection by rollouts (experimental): each skill's policy is the snapshot of the
policy phase that keeps the task in the character's simulator and moves most like its own
ratios. Training takes the snapshots (``npcskills.train.extraction``) and hands them here
(:func:`select_policies`, the ``selector`` of ``npcskills.train.lifecycle.train``).

Weighted BC fits the same weighted data about equally well offline from any start and at
any late step, yet closed-loop behaviour differs widely between such fits (on the walker
demo's ratios, between fit seeds and between snapshots of one fit:
docs/results/2026-12-15-policy-extraction.md).
Rolling the snapshots out picks among fits the offline loss cannot tell apart. On the
demos' final trainings it did not help (the same report), so it is off by default and in the
demos.

The rule, per skill, over the snapshots (at ``extraction.SNAPSHOT_FRACTIONS`` of the
policy steps), E episodes each:

1. a snapshot *keeps the task* when none of its episodes ends in a fall and its mean task
   metric is at least :data:`TASK_SHARE` x the expert traces' (0.9: above the 0.8 of the
   sweep's rule and of the closed-loop bars, since a few episodes estimate it with noise);
2. among those, the one whose rollouts' diversity-feature means lie nearest the skill's
   offline weighted means (``summary.json`` ``style``): the largest deviation over the
   features, in offline standard deviations;
3. when none keeps the task: the fewest falls, then the highest task metric.

The episodes come from seed stream :data:`SELECTION_STREAM` (``rollout.run_episodes``):
no evaluation seed reaches them. A run from files has no simulator and keeps the last step's
policies; so does a run with ``experimental.policy_selection_episodes: 0``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from npcskills import envs
from npcskills.config.schema import TrainConfig
from npcskills.evaluate.evaluation import TorchSkill
from npcskills.networks import TanhGaussianPolicies
from npcskills.rollout import feature_means, run_episodes
from npcskills.train.data import PreparedData
from npcskills.train.summary import saved_policies
from npcskills.train.trainer import Outcome

SELECTION_STREAM = 0x5E1EC7
"""The selection's seed stream (``npcskills.data.collect.episode_seeds``)."""
TASK_SHARE = 0.9
"""A snapshot keeps the task at or above this share of the expert traces' task metric."""

State = dict[str, Tensor]


@dataclass(frozen=True)
class Candidate:
    """One snapshot of one skill, as its rollouts scored it."""

    step: int
    task_metric: float
    falls: int
    style_distance: float  # max over diversity features of |rollout - offline| / offline std
    keeps_task: bool


def pick(candidates: Sequence[Candidate]) -> int:
    """The index of the chosen candidate (the module docstring's rule; ties: the later)."""
    order = range(len(candidates) - 1, -1, -1)  # later snapshots first among equals
    keeping = [i for i in order if candidates[i].keeps_task]
    if keeping:
        return min(keeping, key=lambda i: candidates[i].style_distance)
    return min(order, key=lambda i: (candidates[i].falls, -candidates[i].task_metric))


def compose(snapshots: Mapping[int, State], chosen: Sequence[int]) -> State:
    """One ensemble state whose member z is member z of snapshot ``chosen[z]`` (every
    parameter of the policies carries the skill as its first dimension)."""
    first = snapshots[chosen[0]]
    return {
        key: torch.stack([snapshots[step][key][z] for z, step in enumerate(chosen)])
        for key in first
    }


def select(
    character: str,
    snapshots: Mapping[int, State],
    skill_source: Callable[[State, int], Any],
    styles: NDArray[np.float64],
    style_names: Sequence[str],
    style_std: NDArray[np.float64],
    expert_task: float | None,
    episodes: int,
    seed: int,
    log: Callable[[str], None] = lambda line: None,
) -> tuple[State, dict[str, Any]]:
    """Roll out every snapshot of every skill and compose the chosen ones.

    ``skill_source(state, z)`` makes skill z of the policies with weights ``state`` a
    rollout policy; ``styles`` [Z, F] are the skills' offline weighted means of
    ``style_names``, ``style_std`` [F] the offline data's spread of them; ``expert_task``
    None (traces without the task's features): no task share is asked, only no falls.
    Returns the composed state and the record ``summary.json`` keeps.
    """
    names = envs.character_class(character).observation_names
    bar = -np.inf if expert_task is None else TASK_SHARE * expert_task
    skills = styles.shape[0]
    table: list[list[Candidate]] = [[] for _ in range(skills)]
    for step, state in sorted(snapshots.items()):
        for z in range(skills):
            eps = run_episodes(character, skill_source(state, z), episodes, seed,
                               stream=SELECTION_STREAM)
            means = feature_means(eps, names, style_names)
            rolled = np.array([means[f] for f in style_names])
            task = float(np.mean([e.task_metric for e in eps]))
            falls = int(sum(e.fell for e in eps))
            table[z].append(Candidate(
                step=step,
                task_metric=task,
                falls=falls,
                style_distance=float(np.max(np.abs(rolled - styles[z]) / style_std)),
                keeps_task=falls == 0 and task >= bar,
            ))
        log(f"policy selection: snapshot at step {step} rolled out "
            f"({episodes} episodes per skill)")
    chosen = [table[z][pick(table[z])].step for z in range(skills)]
    record = {
        "episodes": episodes,
        "seed": seed,
        "stream": SELECTION_STREAM,
        "snapshots": sorted(snapshots),
        "task_share": TASK_SHARE,
        "expert_task_metric": expert_task,
        "chosen_step": chosen,
        "candidates": [[asdict(c) for c in row] for row in table],
    }
    return compose(snapshots, chosen), record


def select_policies(config: TrainConfig, data: PreparedData, out: Outcome,
                    styles: list[dict[str, float]], log: Callable[[str], None]) -> dict[str, Any]:
    """Per skill, the snapshot of the policy phase that its rollouts rate best; the run's
    policies (``out.policies``) become the chosen ones. ``styles``: the summary's per-skill
    weighted means of the diversity features. Returns the record for ``summary.json``
    (a :data:`npcskills.train.lifecycle.PolicySelector`)."""
    assert config.character is not None
    saved = saved_policies(config, data, out)  # the inputs' normalisation and the bounds

    def source(state: dict[str, Any], z: int) -> TorchSkill:
        net = TanhGaussianPolicies.from_state(config.skills, out.policy_width,
                                              out.action_width, config.policy_layers(), state)
        return TorchSkill(saved, net, z)

    expert = envs.character_class(config.character).traces_task_metric(data.traces)
    composed, record = select(
        config.character,
        out.policy_snapshots,
        source,
        styles=np.array([[row[f] for f in data.diversity_features] for row in styles]),
        style_names=list(data.diversity_features),
        style_std=np.asarray(data.obs_std, dtype=np.float64)[data.diversity_columns],
        expert_task=expert,
        episodes=config.experimental.policy_selection_episodes,
        seed=config.seed,
        log=log,
    )
    out.policies.load_state_dict(composed)
    log(f"policy selection: chose the snapshots at steps {record['chosen_step']}")
    return record
