"""``npcskills validate``: the preflight a studio runs before a long training.

It does what ``npcskills train`` does before its first gradient step, and reports instead
of stopping at the first problem of each kind: the config and its bounds, the data files
(and the cached collection train would read), the traces against the dataset (features,
rate, columns left out or unused), then a short fit of Phase 0 (the state discriminator and
the expert's KL dual, by the trainer's own code and with the config's own steps) on most of
the episodes, scored on the rest. It gives the held-out expert-vs-offline accuracy, the
coverage verdict, and ``offline_kl_to_expert``: the KL to the expert that uniform weights
would score (what ``bc`` measures), a reference for choosing epsilon, not a bound above
which epsilon is slack (docs/method.md, "Choosing epsilon").

Exit status: 0 clean, 1 with warnings, 2 with errors (the first error also as the usual one
line on stderr).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from npcskills.config.bounds import BOUNDS, check_data_paths
from npcskills.config.loading import config_from_dict, load_config, parse_overrides, to_dict
from npcskills.config.schema import TrainConfig
from npcskills.errors import UserError
from npcskills.fileio import finite_for_json
from npcskills.train.data import PreparedData, prepare
from npcskills.train.shaping import holdout_split
from npcskills.train.singling import NEAR_CHANCE, NEAR_CHANCE_STEPS, indistinct
from npcskills.train.summary import COVERAGE_ACCURACY, expert_singling
from npcskills.train.trainer import SkillTrainer

HOLDOUT_SHARE = 0.2
"""Share of the episodes (of the rows, for a single episode) the fit never sees."""
LEVELS = ("error", "warning", "note", "ok")


@dataclass(frozen=True)
class Finding:
    level: str  # one of LEVELS
    check: str  # what was checked: config, dataset, traces, features, rate, fit, kl
    message: str


@dataclass
class Report:
    findings: list[Finding] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)

    def add(self, level: str, check: str, message: str) -> None:
        assert level in LEVELS, level
        self.findings.append(Finding(level, check, message))

    def count(self, level: str) -> int:
        return sum(f.level == level for f in self.findings)

    @property
    def status(self) -> str:
        if self.count("error"):
            return "errors"
        return "warnings" if self.count("warning") else "ok"

    @property
    def exit_code(self) -> int:
        return {"errors": 2, "warnings": 1, "ok": 0}[self.status]

    def to_json(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "exit_code": self.exit_code,
            "errors": self.count("error"),
            "warnings": self.count("warning"),
            "findings": [dataclasses.asdict(f) for f in self.findings],
            "figures": self.figures,
        }

    def text(self) -> str:
        counts = ", ".join(
            f"{n} {level}{'' if n == 1 else 's'}"
            for level in ("error", "warning", "note")
            for n in [self.count(level)]
        )
        head = f"validate: {self.status} ({counts})"
        width = max(len(level) for level in LEVELS)
        lines = [head] + [
            f"  {f.level:<{width}}  {f.check}: {f.message}" for f in self.findings
        ]
        return "\n".join(lines)


def run_validate(
    config_path: Path | None,
    dataset: Path | None = None,
    traces: Path | None = None,
    overrides: tuple[str, ...] = (),
    progress: bool = False,
) -> Report:
    """Every check of the preflight; never raises a UserError (it becomes an error line)."""
    report = Report()
    started = time.perf_counter()
    stage = "config"
    try:
        config = _config(config_path, dataset, traces, overrides, report)
        stage = "data"
        data = _data(config, report, progress)
        stage = "fit"
        _fit(config, data, report)
    except UserError as exc:
        report.add("error", stage, str(exc))
    report.figures["wall_seconds"] = round(time.perf_counter() - started, 2)
    return report


def _config(
    config_path: Path | None,
    dataset: Path | None,
    traces: Path | None,
    overrides: tuple[str, ...],
    report: Report,
) -> TrainConfig:
    if config_path is not None:
        notes: list[str] = []
        warnings: list[str] = []
        config = load_config(config_path, overrides, notes, warnings)
        for line in notes:
            report.add("note", "config", line)
        for line in warnings:
            report.add("warning", "config", line)
        raw = to_dict(config)
    elif dataset is not None and traces is not None:
        raw = {"character": None, **parse_overrides(overrides)}
    else:
        raise UserError("give a CONFIG file, or --dataset and --traces (a game's own files)")
    data = dict(raw.get("data") or {})
    for key, value in (("dataset", dataset), ("traces", traces)):
        if value is not None:
            data[key] = str(Path(value).expanduser().resolve())
    config = config_from_dict({**raw, "data": data})
    where = str(config_path) if config_path is not None else "the defaults"
    report.add("ok", "config", f"{where}: all {len(BOUNDS)} keys within their bounds "
               "(docs/training.md, \"Bounds\")")
    cores = os.cpu_count() or 1
    if config.optimiser.threads > cores:
        report.add("warning", "config", f"'optimiser.threads' is {config.optimiser.threads}, "
                   f"this machine has "
                   f"{cores} cores (more threads than cores only slow a run)")
    check_data_paths(config)
    return config


def _data(config: TrainConfig, report: Report, progress: bool) -> PreparedData:
    notes: list[str] = []
    data = prepare(config, notes, progress=progress)
    ds, tr = data.dataset, data.traces
    dt = ds.metadata.control_dt
    report.add("ok", "dataset", f"{data.dataset_path} ({ds.size} transitions, "
               f"{ds.num_episodes} episodes, {len(ds.metadata.observation_names)} features, "
               f"{1 / dt:.4g} Hz)")
    rate = (
        f"{1 / tr.control_dt:.4g} Hz, as the dataset" if tr.control_dt is not None
        else "no rate stated (a 't' column in seconds states it), taken as the dataset's"
    )
    report.add("ok", "traces", f"{data.traces_path} ({len(tr.observations)} states, "
               f"{tr.num_episodes} episodes, features {', '.join(tr.feature_names)}; {rate})")
    for note in notes:
        report.add("note", "data", note.removeprefix("data: "))
    for warning in data.warnings:
        report.add("warning", "data", warning)
    report.figures.update(
        transitions=ds.size,
        expert_states=int(len(tr.observations)),
        expert_features=list(data.expert_features),
        diversity_features=list(data.diversity_features),
        dataset_control_dt=dt,
        traces_control_dt=tr.control_dt,
    )
    return data


def _split(episode_ids: np.ndarray, share: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Fit and held-out row indices: whole episodes (the trainer's own split) when there
    are several, else the last ``share`` of the one episode's rows."""
    fit, held = holdout_split(episode_ids, share, seed)
    if len(held):
        return fit.numpy(), held.numpy()
    cut = max(1, int(round(len(episode_ids) * (1 - share))))
    rows = np.arange(len(episode_ids))
    return rows[:cut], rows[cut:]


def _fit(config: TrainConfig, data: PreparedData, report: Report) -> None:
    """Phase 0 by the trainer on the fit rows; accuracy on the held-out rows."""
    started = time.perf_counter()
    torch.set_num_threads(config.optimiser.threads)  # as train does: fixed, so the figures repeat
    ds, seed = data.dataset, config.seed
    fit_o, held_o = _split(ds.episode_ids, HOLDOUT_SHARE, seed)
    fit_e, held_e = _split(data.traces.episode_ids, HOLDOUT_SHARE, seed)
    if not len(held_o) or not len(held_e) or not len(fit_e):
        report.add("warning", "fit", "too few rows to hold any out; no discriminator fit")
        return
    # Phase 0 of one expert, as doi and bc train it (smodice trains one per skill)
    one = dataclasses.replace(config, algorithm="doi")
    trainer = SkillTrainer(one, _fit_rows(data, fit_o, fit_e))
    trainer.run(should_stop=lambda: trainer.progress().phase
                not in ("discriminator", "expert_value"))
    accuracy = _held_out_accuracy(trainer, data, held_o, held_e)
    kl = trainer.offline_kl_to_expert()
    seconds = time.perf_counter() - started
    held_out_rows = {"offline": int(len(held_o)), "expert": int(len(held_e))}
    _report_fit(report, config, accuracy, trainer.expert_accuracy, kl, seconds, held_out_rows)
    _singles_out(accuracy, kl, config.ratios.discriminator_steps, data, trainer, fit_o,
                 report)


def _fit_rows(data: PreparedData, fit_o: np.ndarray, fit_e: np.ndarray) -> PreparedData:
    """``data`` with only the fit rows of the dataset (``fit_o``) and the traces (``fit_e``)."""
    ds = data.dataset
    fit_ds = dataclasses.replace(
        ds,
        **{k: getattr(ds, k)[fit_o] for k in ("observations", "actions", "next_observations",
                                              "terminals", "timeouts", "episode_ids")},
    )
    fit_tr = dataclasses.replace(
        data.traces,
        observations=data.traces.observations[fit_e],
        episode_ids=data.traces.episode_ids[fit_e],
    )
    return dataclasses.replace(
        data, dataset=fit_ds, traces=fit_tr, expert_states=data.expert_states[fit_e]
    )


def _held_out_accuracy(
    trainer: SkillTrainer, data: PreparedData, held_o: np.ndarray, held_e: np.ndarray
) -> float:
    """The discriminator's balanced accuracy on the held-out expert and offline states."""

    def logits(states: np.ndarray) -> torch.Tensor:
        return trainer.expert_logits(torch.from_numpy(states))[0]  # [H]

    expert_held = data.expert_states[held_e]
    offline_held = data.normalise(data.dataset.observations[held_o])[:, data.expert_columns]
    return float(
        ((logits(expert_held) > 0).float().mean() + (logits(offline_held) < 0).float().mean())
        / 2
    )


def _report_fit(
    report: Report,
    config: TrainConfig,
    accuracy: float,
    fit_accuracy: float,
    kl: float,
    seconds: float,
    held_out_rows: dict[str, int],
) -> None:
    """The fit's figures, and its two findings: coverage and the uniform weights' KL."""
    report.figures.update(
        expert_vs_offline_accuracy_held_out=accuracy,
        expert_vs_offline_accuracy_fit=fit_accuracy,
        held_out_rows=held_out_rows,
        offline_kl_to_expert=kl if math.isfinite(kl) else None,
        fit_seconds=round(seconds, 2),
        fit_steps={"discriminator": config.ratios.discriminator_steps,
                   "expert_value": config.ratios.expert_value_steps},
    )
    verdict = (
        f"the traces are not covered (>= {COVERAGE_ACCURACY}): the offline data hold no "
        "states like the expert's, so no weighting of them can imitate it"
        if accuracy >= COVERAGE_ACCURACY
        else f"covered (< {COVERAGE_ACCURACY})"
    )
    report.add(
        "warning" if accuracy >= COVERAGE_ACCURACY else "ok",
        "fit",
        f"expert vs offline accuracy {accuracy:.3f} on held-out episodes "
        f"({fit_accuracy:.3f} on the fit rows; "
        f"{config.ratios.discriminator_steps} discriminator and "
        f"{config.ratios.expert_value_steps} dual steps, {seconds:.1f} s): {verdict}",
    )
    report.add(
        "ok" if math.isfinite(kl) else "warning",
        "kl",
        f"offline_kl_to_expert {kl:.3f} nats: the KL to the expert that uniform weights would "
        f"score, a reference for choosing epsilon ({config.epsilon:g} here), not a bound above "
        "which epsilon is slack (docs/method.md, \"Choosing epsilon\")",
    )


def _singles_out(accuracy: float, kl: float, steps: int, data: PreparedData,
                 trainer: SkillTrainer, fit_rows: np.ndarray, report: Report) -> None:
    """Whether the expert features can single out the expert: a warning only when the
    held-out accuracy is near chance and the uniform weights' KL is next to 0 (both;
    :func:`npcskills.train.singling.indistinct` says why), null before a fit of
    NEAR_CHANCE_STEPS; and the singling lift as a figure (npcskills/train/singling.py)."""
    judged = steps >= NEAR_CHANCE_STEPS
    warning = indistinct(accuracy, kl, steps)
    report.figures["expert_vs_offline_near_chance"] = (accuracy < NEAR_CHANCE) if judged else None
    report.figures["expert_indistinct"] = (warning is not None) if judged else None
    if warning is not None:
        report.add("warning", "fit", warning)
    found = expert_singling(data, trainer.expert_log_ratios().numpy(), fit_rows)
    report.figures["singling"] = None if found is None else dataclasses.asdict(found)
    if found is not None:
        report.add("note", "singling", found.line() + ": a figure, not a verdict "
                   "(docs/training.md, \"Preflight\")")


def show(report: Report, as_json: bool) -> int:
    """Print ``report`` (text or one JSON line) on stdout, each error and warning also as
    one line on stderr; returns the exit status."""
    if as_json:
        print(json.dumps(finite_for_json(report.to_json())))
    else:
        print(report.text())
    for finding in report.findings:
        if finding.level in ("error", "warning"):
            print(f"{finding.level}: {finding.message}", file=sys.stderr)
    return report.exit_code
