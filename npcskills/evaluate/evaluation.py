"""``npcskills eval``: run every skill of a run in its simulator and measure it.

Everything is measured on the same seeds for every skill (and for a ``--baseline`` run), so
the skills start from the same initial states. Figures (docs/evaluation.md):

- task metric per skill (mean and std over episodes), beside the expert traces' own figure;
- imitation divergence: kNN estimate of KL(rollout states || expert states) on the
  run's ``expert_features``, both normalised with the offline data's statistics; the
  expert's own figure is the divergence between two halves of its episodes (the floor);
- successor features psi_z on the normalised ``diversity_features``, mean and minimum
  pairwise L2 distance across skills;
- with ``--blocked`` (runner): a blocker on the start-goal line at several positions and
  sizes; ``any_skill_success`` is the share of settings where at least one skill reaches
  the goal in most of its episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from npcskills.envs import character_class
from npcskills.errors import UserError
from npcskills.evaluate.metrics import (
    closest_pair_separation,
    identifiability,
    knn_kl,
    pairwise_distances,
    successor_features,
)
from npcskills.fileio import finite_for_json
from npcskills.rollout import Episode, feature_means, run_episodes
from npcskills.rundir import CompletedRun, load_completed

__all__ = ["CompletedRun", "TorchSkill", "evaluate", "load_for_eval", "normalised",
           "skill_policy"]
from npcskills.runtime import SkillController

BLOCKER_POSITIONS = (0.35, 0.5, 0.65)
BLOCKER_RADII = (0.6, 0.8, 1.0)
BLOCKED_EPISODES = 3


@dataclass
class TorchSkill:
    """One skill of the torch policies, fed as the exported asset is: ``act`` takes the
    stacked policy inputs ``(B, history * P)``; :meth:`controller` keeps each NPC's history
    (:class:`npcskills.runtime.SkillController`, the runtime's own code)."""

    saved: Any  # SavedPolicies
    network: Any  # TanhGaussianPolicies
    skill: int

    def act(self, inputs: NDArray[np.float32]) -> NDArray[np.float32]:
        saved = self.saved
        with torch.no_grad():
            x = torch.from_numpy(np.array(inputs, dtype=np.float32))  # [B, I], a copy
            x = (x - torch.from_numpy(saved.input_mean)) / torch.from_numpy(saved.input_std)
            unit = self.network.deterministic(x)[self.skill]  # [B, A] in [-1, 1]
            low = torch.from_numpy(np.array(saved.action_low))
            high = torch.from_numpy(np.array(saved.action_high))
            out: NDArray[np.float32] = (low + (unit + 1) / 2 * (high - low)).numpy()
        return out

    def controller(self, npcs: int, observation_names: Sequence[str]) -> SkillController:
        return SkillController(self.act, self.saved.policy_features, self.saved.history, npcs,
                               observation_names, where=f"skill {self.skill}")


def load_for_eval(run_dir: Path) -> CompletedRun:
    """A completed run that has a simulator, or a one-line UserError saying what is missing;
    its traces, ratios and metrics are read now, so a missing or damaged file fails before
    any rollout."""
    run = load_completed(run_dir)
    run.simulator, run.traces, run.ratios(), run.metrics()
    return run


def skill_policy(run: CompletedRun, z: int) -> TorchSkill:
    """Skill z's deterministic action (tanh of the mean, scaled to the bounds) on its
    policy inputs; a rollout asks it for a controller (its features and history)."""
    return TorchSkill(run.policies, run.network, z)


def normalised(run: CompletedRun, states: NDArray[np.float32],
               names: Sequence[str]) -> NDArray[np.float64]:
    """``names``' columns of observations ``states``, in the offline data's std units."""
    saved = run.policies
    cols = [saved.observation_names.index(n) for n in names]
    out = (states[:, cols] - saved.obs_mean[cols]) / saved.obs_std[cols]
    return out.astype(np.float64)


def _states(episodes: list[Episode]) -> NDArray[np.float32]:
    return np.concatenate([e.observations for e in episodes])


def expert_figures(run: CompletedRun) -> dict[str, Any]:
    """The expert traces' task metric and their divergence floor (half against half)."""
    traces = run.traces
    cls = character_class(run.simulator)
    ids = np.unique(traces.episode_ids)
    features = list(run.expert_features)
    saved = run.policies
    cols = [saved.observation_names.index(n) for n in features]
    x = (traces.columns(features) - saved.obs_mean[cols]) / saved.obs_std[cols]
    first = np.isin(traces.episode_ids, ids[: len(ids) // 2])
    floor = knn_kl(x[first], x[~first]) if 1 < len(ids) and first.sum() > 1 else None
    return {
        "task_metric": cls.traces_task_metric(traces),
        "episodes": int(len(ids)),
        "imitation_divergence_floor": floor,
    }


def skill_figures(
    run: CompletedRun, episodes: int, seed: int
) -> tuple[list[dict[str, Any]], dict[str, Any], list[list[Episode]]]:
    """Per-skill figures, the successor-feature distances, and the rollouts themselves."""
    expert_x = _expert_states(run, run.traces)
    gamma = float(run.config.ratios.gamma)
    rollouts, rows, psi = [], [], []
    for z in range(run.skills):
        eps = run_episodes(run.simulator, skill_policy(run, z), episodes, seed)
        rollouts.append(eps)
        states = _states(eps)
        metric = [e.task_metric for e in eps]
        style_names = list(dict.fromkeys([*run.diversity_features, *run.expert_features]))
        rows.append(
            {
                "index": z,
                "task_metric": float(np.mean(metric)),
                "task_metric_std": float(np.std(metric)),
                "falls": int(sum(e.fell for e in eps)),
                "imitation_divergence": knn_kl(
                    normalised(run, states, run.expert_features), expert_x
                ),
                "style": feature_means(eps, run.policies.observation_names, style_names),
            }
        )
        psi.append(
            successor_features(
                [normalised(run, e.observations, run.diversity_features) for e in eps], gamma
            )
        )
    return rows, pairwise_distances(np.stack(psi)), rollouts


def _expert_states(run: CompletedRun, traces: Any) -> NDArray[np.float64]:
    features = list(run.expert_features)
    saved = run.policies
    cols = [saved.observation_names.index(n) for n in features]
    out: NDArray[np.float64] = (traces.columns(features) - saved.obs_mean[cols]) \
        / saved.obs_std[cols]
    return out


def blocked_figures(run: CompletedRun, seed: int) -> dict[str, Any]:
    """Success with a blocker on the straight line, over a grid of positions and sizes."""
    if run.character != "runner":
        raise UserError(
            f"--blocked needs the runner (it places a blocker); this run is {run.character}"
        )
    settings: list[dict[str, Any]] = []
    per_skill = np.zeros(run.skills)
    for position in BLOCKER_POSITIONS:
        for radius in BLOCKER_RADII:
            kwargs = {"blocked": True, "blocker_position": position, "blocker_radius": radius}
            rates = []
            for z in range(run.skills):
                eps = run_episodes(run.simulator, skill_policy(run, z), BLOCKED_EPISODES,
                                   seed, kwargs)
                rates.append(float(np.mean([e.info["goal_reached"] for e in eps])))
            per_skill += np.array(rates)
            settings.append(
                {
                    "position": position,
                    "radius": radius,
                    "per_skill_success": rates,
                    "any": bool(max(rates) > 0.5),
                }
            )
    n = len(settings)
    return {
        "any_skill_success": float(np.mean([s["any"] for s in settings])),
        "per_skill_success": [float(v) for v in per_skill / n],
        "settings": settings,
        "episodes_per_setting": BLOCKED_EPISODES,
    }


def evaluate(
    run: CompletedRun, episodes: int, seed: int, blocked: bool
) -> tuple[dict[str, Any], list[list[Episode]]]:
    rows, distances, rollouts = skill_figures(run, episodes, seed)
    per_episode = [
        np.stack([normalised(run, e.observations, run.diversity_features).mean(axis=0)
                  for e in eps])
        for eps in rollouts
    ]  # Z x (E, |Dv|): each episode's mean diversity features, in offline stds
    separation = closest_pair_separation(np.stack([p.mean(axis=0) for p in per_episode]))
    result: dict[str, Any] = {
        "run_id": run.summary.get("run_id"),
        "algorithm": run.summary["algorithm"],
        "env": run.character,
        "episodes": episodes,
        "seed": seed,
        "expert": expert_figures(run),
        "skills": rows,
        "successor_feature_distance": distances,
        "skill_identifiability": identifiability(per_episode),
        "closest_pair_separation": separation,
        "expert_features": list(run.expert_features),
        "diversity_features": list(run.diversity_features),
    }
    if blocked:
        result["blocked"] = blocked_figures(run, seed)
    return finite_for_json(result), rollouts
