"""One trial of a sweep: an ordinary training run in its own run directory, then its eval.

Nothing here knows Ray: :func:`run_trial` is what a Ray Tune worker calls, and a test can
call it directly. A trial interrupted mid-training resumes from its run's checkpoint when
the sweep is resumed; a trial whose run completed only runs what is missing (the eval).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from npcskills import rundir
from npcskills.sweep.plan import SweepPlan, TrialSpec

RUNS_DIR = "runs"
EVAL_SEED = 0


def trial_run_dir(sweep_dir: Path, trial: TrialSpec) -> Path:
    return sweep_dir / RUNS_DIR / trial.name


def run_trial(sweep_dir: Path, plan: SweepPlan, trial: TrialSpec) -> dict[str, Any]:
    """Train (or finish training) the trial's run, evaluate it when the config has a
    character, and return its figures (:func:`trial_figures`)."""
    from npcskills.evaluate.selection import select_policies
    from npcskills.train.lifecycle import train

    run_dir = trial_run_dir(sweep_dir, trial)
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
    return trial_figures(rundir.read_summary(run_dir), evaluation)


def trial_figures(summary: dict[str, Any], evaluation: dict[str, Any] | None) -> dict[str, Any]:
    """What sweep.json keeps of a trial: the offline figures of its summary and, with an
    eval, the rollout figures (worst skill's task metric, falls, spread, identifiability)."""
    kl = summary["kl_estimates"]
    figures: dict[str, Any] = {
        "epsilon": summary["epsilon"],
        "seed": summary["seed"],
        "ratio_l1_pairwise": summary["ratio_l1_pairwise"],
        "kl_max": max(kl) if kl else None,
        "kl_mean": sum(kl) / len(kl) if kl else None,
        "kl_estimates": kl,
        "constraints_met": summary["constraints_met"],
        "skill_accuracy": summary["discriminator"]["skill_accuracy"],
        "wall_seconds": summary["wall_seconds"],
        "eval": None,
    }
    if evaluation is not None:
        skills = evaluation["skills"]
        metrics = [s["task_metric"] for s in skills]
        expert = evaluation["expert"]["task_metric"]
        worst = min(metrics)
        figures["eval"] = {
            "episodes": evaluation["episodes"],
            "task_metrics": metrics,
            "worst_task_metric": worst,
            "expert_task_metric": expert,
            "worst_relative_to_expert": (
                worst / expert if expert is not None and expert > 0 else None
            ),
            "falls": [s["falls"] for s in skills],
            "sf_spread": evaluation["successor_feature_distance"]["mean_pairwise"],
            "identifiability": evaluation.get("skill_identifiability"),
        }
    return figures
