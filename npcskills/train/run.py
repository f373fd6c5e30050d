"""A training run on disk: run directory, checkpoints, resume, Ctrl-C, metrics and summary.

Run directory layout:
- ``config.yaml``    the resolved config (loading it back gives the same config)
- ``checkpoint.pt``  the trainer's whole state at the last phase end / outer iteration
                     (``torch.load(weights_only=True)``), written atomically
- ``metrics.jsonl``  one line per outer iteration (and per phase of the baselines)
- ``train.log``      what happened, in words
- ``policies.pt``    the skill policies with everything the export needs
- ``summary.json``   the figures of the finished run (``status: completed``)
"""

from __future__ import annotations

import io
import json
import signal
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

import npcskills
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_bytes, atomic_write_text, finite_for_json
from npcskills.train.config import TrainConfig, dump_yaml, load_config, to_dict

COVERAGE_ACCURACY = 0.99
"""Expert-vs-offline accuracy at or above which the traces count as not covered."""


class Interrupted(Exception):
    """Ctrl-C: a checkpoint was written; the run can be resumed."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(
            f"interrupted; checkpoint written. Resume with: npcskills train --resume {run_dir}"
        )
        self.run_dir = run_dir


class Diverged(Exception):
    """Training stopped on a NaN or exploding loss."""


@dataclass
class RunResult:
    run_dir: Path
    summary: dict[str, Any]


def default_run_dir(config: TrainConfig) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{config.character or 'custom'}-{config.algorithm}-{stamp}"


def _setup_torch(config: TrainConfig) -> None:
    import torch

    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True)


class _Log:
    def __init__(self, path: Path, quiet: bool) -> None:
        self.path, self.quiet = path, quiet

    def __call__(self, message: str, warn: bool = False, echo: bool = True) -> None:
        """Append to train.log; print on stderr unless quiet (or ``echo`` is false)."""
        stamp = datetime.now(timezone.utc).strftime("%H:%M:%S")
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(f"{stamp} {'WARNING ' if warn else ''}{message}\n")
        if warn or (echo and not self.quiet):
            print(("warning: " if warn else "") + message, file=sys.stderr)


def train(
    config_path: Path | None,
    overrides: tuple[str, ...] = (),
    out: Path | None = None,
    resume: Path | None = None,
    quiet: bool = False,
) -> RunResult:
    """Start (or resume) a run and train it to the end."""
    if resume is not None:
        run_dir = resume
        saved = run_dir / "config.yaml"
        if not saved.is_file():
            raise UserError(f"{run_dir}: not a run directory (no config.yaml)")
        config = load_config(saved)
        if config_path is not None or overrides:
            asked = (
                load_config(config_path, overrides)
                if config_path
                else load_config(saved, overrides)
            )
            if to_dict(asked) != to_dict(config):
                diff = _first_difference(to_dict(config), to_dict(asked))
                raise UserError(
                    f"--resume {run_dir}: the config differs from the run's at '{diff}'"
                )
        if (run_dir / "summary.json").is_file():
            raise UserError(f"{run_dir}: this run is already completed")
        if not (run_dir / "checkpoint.pt").is_file():
            raise UserError(f"{run_dir}: no checkpoint to resume from")
    else:
        if config_path is None:
            raise UserError("give a CONFIG file (or --resume RUN_DIR)")
        config = load_config(config_path, overrides)
        run_dir = out if out is not None else default_run_dir(config)
        if (run_dir / "config.yaml").exists():
            raise UserError(
                f"{run_dir}: already holds a run; use --resume {run_dir} or another --out"
            )
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(
                f"{run_dir}: cannot create the run directory ({exc.strerror})"
            ) from None
        atomic_write_text(run_dir / "config.yaml", dump_yaml(config))
    return _train_in(run_dir, config, resume is not None, quiet)


def _first_difference(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> str:
    for key in a:
        if a[key] != b.get(key):
            if isinstance(a[key], dict) and isinstance(b.get(key), dict):
                return _first_difference(a[key], b[key], f"{prefix}{key}.")
            return f"{prefix}{key}"
    return prefix.rstrip(".")


def _train_in(run_dir: Path, config: TrainConfig, resuming: bool, quiet: bool) -> RunResult:
    log = _Log(run_dir / "train.log", quiet)
    started = time.perf_counter()
    _setup_torch(config)
    import torch
    from tqdm import tqdm

    from npcskills.progress import stderr_is_terminal
    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer, TrainingDiverged

    notes: list[str] = []
    data = prepare(config, notes, progress=not quiet)
    for note in notes:
        log(note)
    log(f"config: {json.dumps(to_dict(config), sort_keys=True)}")
    log(
        f"data: {data.dataset.size} offline transitions in {data.dataset.num_episodes} episodes, "
        f"{len(data.traces.observations)} expert states in {data.traces.num_episodes} episodes; "
        f"expert features {list(data.expert_features)}"
    )
    trainer = SkillTrainer(config, data)
    checkpoint = run_dir / "checkpoint.pt"
    previous_seconds = 0.0
    if resuming:
        state = torch.load(checkpoint, weights_only=True)
        trainer.load_state_dict(state["trainer"])
        previous_seconds = float(state["wall_seconds"])
        log(f"resumed from {checkpoint} at phase {trainer.phase}, iteration {trainer.iteration}")
    warned = {"coverage": False}

    def save() -> None:
        buffer = io.BytesIO()
        wall = previous_seconds + time.perf_counter() - started
        torch.save({"trainer": trainer.state_dict(), "wall_seconds": wall}, buffer)
        atomic_write_bytes(checkpoint, buffer.getvalue())
        lines = "".join(json.dumps(m, sort_keys=True) + "\n" for m in trainer.history)
        atomic_write_text(run_dir / "metrics.jsonl", lines)

    # On a terminal a bar; redirected, one line per phase end and outer iteration instead
    # (train.log gets those lines either way).
    bar_on = not quiet and stderr_is_terminal()
    total = trainer.total_steps()
    log(f"training: {total} gradient steps, from step {trainer.steps_done()}", echo=not bar_on)
    bar = tqdm(
        total=total,
        initial=trainer.steps_done(),
        disable=not bar_on,
        file=sys.stderr,
        dynamic_ncols=True,
        unit="step",
    )

    def on_step(report: Any) -> None:
        bar.update(1)
        if trainer.step % 25 == 0:
            bar.set_description(
                f"{report.phase}" + (f" it {report.iteration}" if report.phase == "loop" else ""),
                refresh=False,
            )
            if trainer.history:
                kl = ",".join(
                    f"{trainer.history[-1][f'train/kl/{z}']:.2f}" for z in range(config.skills)
                )
                bar.set_postfix_str(f"KL [{kl}] eps {config.epsilon:g}", refresh=False)

    position: dict[str, Any] = {"phase": trainer.phase, "iteration": trainer.iteration}

    def progress_line() -> str | None:
        """What the last phase end or outer iteration finished, in one line (or None)."""
        phase, iteration = position["phase"], position["iteration"]
        position.update(phase=trainer.phase, iteration=trainer.iteration)
        elapsed = f"step {trainer.steps_done()}/{total}, {time.perf_counter() - started:.0f} s"
        if phase == "loop" and trainer.iteration > iteration and trainer.history:
            last = trainer.history[-1]
            kl = ", ".join(f"{last[f'train/kl/{z}']:.2f}" for z in range(config.skills))
            return (
                f"loop iteration {trainer.iteration}/{config.outer_iterations}: "
                f"KL [{kl}] eps {config.epsilon:g}; {elapsed}"
            )
        if phase != trainer.phase and phase != "loop":
            return f"{phase} done; {elapsed}"
        return None

    def on_boundary() -> None:
        line = progress_line()
        if line is not None:
            log(line, echo=not bar_on)
        if not warned["coverage"] and trainer.expert_accuracy >= COVERAGE_ACCURACY:
            warned["coverage"] = True
            bar.clear()
            log(
                f"the state discriminator separates expert from offline states almost perfectly "
                f"(accuracy {trainer.expert_accuracy:.3f}): the offline data does not cover the "
                "expert traces, so the ratios are unreliable. Add expert-like episodes to the "
                "offline data or choose fewer expert_features.",
                warn=True,
            )
        save()

    stop = {"now": False}

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        if stop["now"]:
            raise KeyboardInterrupt
        stop["now"] = True

    old_handler = signal.signal(signal.SIGINT, on_sigint)
    try:
        finished = trainer.run(on_step, on_boundary, lambda: stop["now"])
    except TrainingDiverged as exc:
        bar.close()
        log(f"stopped: {exc}")
        last = (
            f"the last good checkpoint is {checkpoint}"
            if checkpoint.exists()
            else "no checkpoint was written"
        )
        raise Diverged(f"training diverged: {exc}; {last}") from None
    finally:
        signal.signal(signal.SIGINT, old_handler)
        bar.close()
    if not finished:
        save()
        log("interrupted by the user; checkpoint written")
        raise Interrupted(run_dir)
    wall = previous_seconds + time.perf_counter() - started
    summary = build_summary(config, data, trainer, wall, run_dir)
    _save_policies(run_dir, config, data, trainer)
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    log(f"completed in {wall:.1f} s")
    return RunResult(run_dir, summary)


def build_summary(
    config: TrainConfig, data: Any, trainer: Any, wall: float, run_dir: Path
) -> dict[str, Any]:
    import torch

    from npcskills.train import dice

    with torch.no_grad():
        phi = trainer.kl_estimates()
        eta = trainer.log_eta.exp().numpy()  # [Z, N]
        ess = dice.effective_sample_size(trainer.log_eta)
    raw = data.dataset.observations
    styles, expert_means = [], []
    for z in range(config.skills):
        styles.append(
            {
                name: float(np.mean(eta[z] * raw[:, col]))
                for name, col in zip(data.diversity_features, data.diversity_columns)
            }
        )
        expert_means.append(
            {
                name: float(np.mean(eta[z] * raw[:, col]))
                for name, col in zip(data.expert_features, data.expert_columns)
            }
        )
    traces_means = {
        name: float(v)
        for name, v in zip(
            data.expert_features, data.traces.columns(list(data.expert_features)).mean(axis=0)
        )
    }
    accuracy = trainer.expert_accuracy
    summary = {
        "status": "completed",
        "env": config.character or data.dataset.metadata.env,
        "algorithm": config.algorithm,
        "skills": config.skills,
        "epsilon": config.epsilon,
        "seed": config.seed,
        "kl_estimates": [float(v) for v in phi],
        "imitation_weights": [float(v) for v in trainer.imitation_weights()],
        "ratio_l1_pairwise": dice.pairwise_l1(trainer.log_eta),
        "effective_sample_size": [float(v) for v in ess],
        "discriminator": {
            "expert_vs_offline_accuracy": accuracy,
            "skill_accuracy": trainer.skill_accuracy(),
        },
        "style": styles,
        "expert_feature_means": expert_means,
        "expert_traces_means": traces_means,
        "coverage_warning": bool(accuracy >= COVERAGE_ACCURACY),
        # KL(d_O || d_E): what uniform weighting of the offline data would score. An epsilon
        # at or above it does not constrain the skills at all.
        "offline_kl_to_expert": float(-trainer.log_eta_expert.mean()),
        "data": {
            "dataset": str(data.dataset_path),
            "traces": str(data.traces_path),
            "dataset_sha256": data.data_sha256,
            "transitions": data.dataset.size,
            "expert_states": int(len(data.traces.observations)),
        },
        "npcskills_version": npcskills.__version__,
        "run_id": run_dir.name,
        "wall_seconds": wall,
    }
    finite: dict[str, Any] = finite_for_json(summary)
    return finite


def _save_policies(run_dir: Path, config: TrainConfig, data: Any, trainer: Any) -> None:
    """Everything an export needs, without the trainer: weights, normalisation, names, bounds."""
    import torch

    meta = data.dataset.metadata
    payload = {
        "policies": trainer.policies.state_dict(),
        "hidden": list(config.policy_hidden if config.policy_hidden is not None else config.hidden),
        "skills": config.skills,
        "obs_mean": torch.from_numpy(data.obs_mean),
        "obs_std": torch.from_numpy(data.obs_std),
        "action_low": torch.tensor(meta.action_low, dtype=torch.float32),
        "action_high": torch.tensor(meta.action_high, dtype=torch.float32),
        "observation_names": list(meta.observation_names),
        "action_names": list(meta.action_names),
        "control_dt": meta.control_dt,
        "env": config.character or meta.env,
        "env_id": meta.extra.get("env_id"),
        "algorithm": config.algorithm,
        "epsilon": config.epsilon,
        "kl_estimates": [float(v) for v in trainer.kl_estimates()],
        "data_sha256": data.data_sha256,
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(run_dir / "policies.pt", buffer.getvalue())


def skills_table(summary: dict[str, Any]) -> str:
    """The closing table: one row per skill, KL, imitation weight, ESS and style means."""
    features = list(summary["style"][0]) if summary["style"] else []
    shown = features[:6]
    head = ["skill", "KL", "weight", "ESS", *shown]
    rows = [head]
    for z in range(summary["skills"]):
        rows.append(
            [
                str(z),
                f"{summary['kl_estimates'][z]:.3f}",
                f"{summary['imitation_weights'][z]:.2f}",
                f"{summary['effective_sample_size'][z]:.0f}",
                *(f"{summary['style'][z][f]:.3f}" for f in shown),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    extra = (
        f" (+{len(features) - len(shown)} more style features in summary.json)"
        if len(features) > len(shown)
        else ""
    )
    return "\n".join(lines) + extra
