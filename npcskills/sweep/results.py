"""``sweep.json``: every trial with its overrides, status, run directory and figures, and the
recommended epsilon.

The rule (stated on sweep.html too): the recommended epsilon is the largest epsilon at which
every trial (every seed) completed and was evaluated, and every skill of every one of them
kept at least ``TASK_SHARE`` x the expert's task metric without a single fall. It answers
"how far may the skills stray and all still do the job", in rollouts, not in the offline
estimates that the constraint uses.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text, finite_for_json
from npcskills.sweep.plan import PLAN_FILE, SweepPlan, TrialSpec
from npcskills.sweep.trial import trial_run_dir
from npcskills.untrusted import read_json

RESULTS_FILE = "sweep.json"
PAGE_FILE = "sweep.html"
STATUSES = ("completed", "failed", "not run")
TASK_SHARE = 0.8
RULE = (
    f"the largest epsilon at which every seed's trial completed and was evaluated, and every "
    f"skill of each kept at least {TASK_SHARE:g} x the expert's task metric without a fall"
)


def figures_line(figures: dict[str, Any]) -> str:
    """One line of a trial's figures, for the progress line."""
    parts = [
        f"ratio L1 {_fmt(figures.get('ratio_l1_pairwise'))}",
        f"KL max {_fmt(figures.get('kl_max'))} (eps {figures.get('epsilon')})",
    ]
    ev = figures.get("eval")
    if ev:
        rel = ev.get("worst_relative_to_expert")
        parts.append(
            f"worst skill task {_fmt(ev['worst_task_metric'])}"
            + (f" ({rel:.2f} x expert)" if rel is not None else "")
            + f", falls {sum(ev['falls'])}, SF spread {_fmt(ev['sf_spread'])}"
        )
    return "; ".join(parts)


def _fmt(value: Any) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def keeps_the_task(figures: dict[str, Any] | None) -> bool | None:
    """Whether every skill of this trial kept >= TASK_SHARE x the expert's task metric with
    no fall; None without an evaluation."""
    if not figures or not figures.get("eval"):
        return None
    ev = figures["eval"]
    expert = ev["expert_task_metric"]
    if expert is None:
        return None
    return bool(ev["worst_task_metric"] >= TASK_SHARE * expert and sum(ev["falls"]) == 0)


def series_key(trial: dict[str, Any]) -> str:
    """The grid values other than epsilon and the seed: trials with the same key form one
    curve over epsilon."""
    return ", ".join(f"{k}={v}" for k, v in trial["grid"].items() if k not in ("epsilon", "seed"))


def recommend(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """Per series: each epsilon's verdict and the recommended one (None if none qualifies)."""
    out: dict[str, Any] = {}
    for key in sorted({series_key(t) for t in trials}):
        by_eps: dict[float, list[dict[str, Any]]] = {}
        for t in trials:
            if series_key(t) == key:
                by_eps.setdefault(float(t["epsilon"]), []).append(t)
        verdicts = {}
        for eps, group in sorted(by_eps.items()):
            keeps = [keeps_the_task(t.get("figures")) if t["status"] == "completed" else None
                     for t in group]
            verdicts[eps] = all(k is True for k in keeps)
        good = [eps for eps, ok in verdicts.items() if ok]
        out[key] = {
            "recommended_epsilon": max(good) if good else None,
            "qualifies": [{"epsilon": e, "qualifies": ok} for e, ok in verdicts.items()],
        }
    return out


def build_results(
    sweep_dir: Path, plan: SweepPlan, outcomes: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    trials = []
    for spec in plan.trials:
        outcome = outcomes.get(spec.name, {"status": "not run"})
        trials.append(_trial_entry(sweep_dir, plan, spec, outcome))
    series = recommend(trials)
    single = next(iter(series.values())) if len(series) == 1 else None
    content: dict[str, Any] = finite_for_json(
        {
            "sweep_dir": str(sweep_dir),
            "plan": plan.to_json() | {"trials": len(plan.trials)},
            "counts": {s: sum(t["status"] == s for t in trials) for s in STATUSES},
            "rule": RULE,
            "recommended_epsilon": single["recommended_epsilon"] if single else None,
            "series": series,
            "trials": trials,
        }
    )
    return content


def _trial_entry(
    sweep_dir: Path, plan: SweepPlan, spec: TrialSpec, outcome: dict[str, Any]
) -> dict[str, Any]:
    figures = outcome.get("figures")
    epsilon = figures["epsilon"] if figures else plan.config_of(spec).epsilon
    return {
        "name": spec.name,
        "overrides": list(spec.overrides),
        "grid": spec.grid,
        "epsilon": epsilon,
        "status": outcome["status"],
        "error": outcome.get("error"),
        "run_dir": str(trial_run_dir(sweep_dir, spec)),
        "figures": figures,
    }


def write_results(
    sweep_dir: Path, plan: SweepPlan, outcomes: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    """Write sweep.json; returns its content (sweep.html is drawn from it:
    :func:`npcskills.sweep.page.write_page`)."""
    content = build_results(sweep_dir, plan, outcomes)
    atomic_write_text(sweep_dir / RESULTS_FILE, json.dumps(content, indent=2) + "\n")
    return content


MAX_ERROR = 2000
"""The longest error line kept from an earlier session's sweep.json."""


def read_failures(sweep_dir: Path, plan: SweepPlan) -> dict[str, str]:
    """The trials an earlier session's ``sweep.json`` records as failed, with their error
    lines (none when there is no sweep.json yet). It is the only thing read from it (a
    completed trial's figures come from its run directory), and it must list the plan's
    trials: a sweep.json that disagrees with the plan is refused in one line."""
    path = sweep_dir / RESULTS_FILE
    if not os.path.lexists(path):
        return {}
    content = read_json(path, follow=False)
    trials = content.get("trials") if isinstance(content, dict) else None
    if not isinstance(trials, list) or not all(isinstance(t, dict) for t in trials):
        raise UserError(f"{path}: 'trials' must be a list of trial entries")
    names = [t.get("name") for t in trials]
    if names != [t.name for t in plan.trials]:
        raise UserError(f"{path}: its trials are not the plan's ({PLAN_FILE}); not resumed")
    failed = {}
    for i, entry in enumerate(trials):
        if entry.get("status") not in STATUSES:
            raise UserError(f"{path}: trials[{i}].status must be one of {', '.join(STATUSES)}")
        if entry["status"] == "failed":
            error = entry.get("error")
            if not isinstance(error, str):
                raise UserError(f"{path}: trials[{i}].error must be the failure's line")
            failed[str(entry["name"])] = " ".join(error.split())[:MAX_ERROR]
    return failed
