"""One trial of a sweep: an ordinary training run in its own run directory, then its eval.

Nothing here knows Ray: :func:`run_trial` is what a Ray Tune worker calls, and a test can
call it directly. A trial interrupted mid-training resumes from its run's checkpoint when
the sweep is resumed; a trial whose run completed only runs what is missing (the eval).
A resume takes a finished trial's figures from its run directory (:func:`finished_figures`),
each checked for its type, never from an earlier session's sweep.json.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path
from typing import Any

from npcskills import rundir
from npcskills.errors import UserError
from npcskills.fileio import real_folder
from npcskills.sweep.plan import SweepPlan, TrialSpec

RUNS_DIR = "runs"
EVAL_SEED = 0
EVAL_FILE = "eval.json"


def trial_run_dir(sweep_dir: Path, trial: TrialSpec) -> Path:
    return sweep_dir / RUNS_DIR / trial.name


def run_trial(sweep_dir: Path, plan: SweepPlan, trial: TrialSpec) -> dict[str, Any]:
    """Train (or finish training) the trial's run, evaluate it when the config has a
    character, and return its figures (:func:`trial_figures`)."""
    from npcskills.evaluate.selection import select_policies
    from npcskills.train.lifecycle import train

    run_dir = real_folder(trial_run_dir(sweep_dir, trial), "a trial's run directory")
    config = plan.config_of(trial)
    if not rundir.is_completed(run_dir):
        if rundir.checkpoint_path(run_dir).is_file():
            train(None, (), resume=run_dir, quiet=True, selector=select_policies)
        else:
            if run_dir.exists():  # started, but stopped before its first checkpoint
                shutil.rmtree(run_dir)
            train(plan.config_path, trial.overrides, out=run_dir, quiet=True,
                  selector=select_policies)
    evaluation = None
    if config.character is not None and plan.eval_episodes > 0:
        from npcskills.evaluate.command import run_eval

        evaluation, _ = run_eval(run_dir, plan.eval_episodes, EVAL_SEED, None, False)
    return trial_figures(rundir.read_summary(run_dir), evaluation, str(run_dir))


def finished_figures(run_dir: Path, plan: SweepPlan, trial: TrialSpec) -> dict[str, Any] | None:
    """A finished trial's figures from its run directory (summary.json, and eval/eval.json
    of the plan's episodes when the plan evaluates), or None when something is missing or
    does not read: the trial then runs again (a completed run only evaluates again)."""
    if not rundir.is_completed(run_dir):
        return None
    from npcskills.untrusted import read_json

    try:
        evaluation = None
        if plan.eval_episodes > 0 and plan.config_of(trial).character is not None:
            path = run_dir / rundir.EVAL_DIR / EVAL_FILE
            if not os.path.lexists(path):
                return None
            evaluation = read_json(path, follow=False)
            if not isinstance(evaluation, dict) or evaluation.get("episodes") != plan.eval_episodes:
                return None
        return trial_figures(rundir.read_summary(run_dir), evaluation, str(run_dir))
    except UserError:
        return None


class _Figures:
    """Numbers taken from a summary or an evaluation, each checked for its type."""

    def __init__(self, where: str, tree: Any) -> None:
        self.where, self.tree = where, tree

    def get(self, dotted: str, none: bool = False) -> Any:
        node = self.tree
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                raise UserError(f"{self.where}: '{dotted}' is missing")
            node = node[part]
        if node is None and none:
            return None
        if isinstance(node, bool) or not isinstance(node, (int, float)) \
                or not math.isfinite(node):
            raise UserError(f"{self.where}: '{dotted}' is {str(node)[:40]!r}, expected a number")
        return node

    def each(self, dotted: str, key: str | None = None) -> list[Any]:
        items = self.tree.get(dotted) if isinstance(self.tree, dict) else None
        if not isinstance(items, list):
            raise UserError(f"{self.where}: '{dotted}' must be a list")
        return [_Figures(self.where, {"v": v if key is None else
                                      (v.get(key) if isinstance(v, dict) else None)}).get("v")
                for v in items]


def trial_figures(
    summary: dict[str, Any], evaluation: dict[str, Any] | None, where: str = "run"
) -> dict[str, Any]:
    """What sweep.json keeps of a trial: the offline figures of its summary and, with an
    eval, the rollout figures (worst skill's task metric, falls, spread, identifiability),
    each checked to be a number (the files may come from an earlier session)."""
    s = _Figures(f"{where}/{rundir.SUMMARY}", summary)
    kl = s.each("kl_estimates")
    met = summary.get("constraints_met")
    figures: dict[str, Any] = {
        "epsilon": s.get("epsilon"),
        "seed": s.get("seed"),
        "ratio_l1_pairwise": s.get("ratio_l1_pairwise"),
        "kl_max": max(kl) if kl else None,
        "kl_mean": sum(kl) / len(kl) if kl else None,
        "kl_estimates": kl,
        "constraints_met": met if isinstance(met, bool) else None,
        "skill_accuracy": s.get("discriminator.skill_accuracy", none=True),
        "wall_seconds": s.get("wall_seconds"),
        "eval": None,
    }
    if evaluation is not None:
        e = _Figures(f"{where}/{rundir.EVAL_DIR}/{EVAL_FILE}", evaluation)
        metrics = e.each("skills", "task_metric")
        if not metrics:
            raise UserError(f"{e.where}: 'skills' is empty")
        expert = e.get("expert.task_metric", none=True)
        worst = min(metrics)
        figures["eval"] = {
            "episodes": e.get("episodes"),
            "task_metrics": metrics,
            "worst_task_metric": worst,
            "expert_task_metric": expert,
            "worst_relative_to_expert": (
                worst / expert if expert is not None and expert > 0 else None
            ),
            "falls": e.each("skills", "falls"),
            "sf_spread": e.get("successor_feature_distance.mean_pairwise", none=True),
            "identifiability": e.get("skill_identifiability", none=True)
            if "skill_identifiability" in evaluation else None,
        }
    return figures
