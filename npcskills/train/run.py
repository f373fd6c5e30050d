"""A training run: start or resume, checkpoints, Ctrl-C, metrics and the summary.

The run directory's files are :mod:`npcskills.rundir`'s: this module says what goes into
them and when, that one how they are named, written and read.

One process trains a run at a time (:class:`~npcskills.rundir.RunLock`). A run that stopped
before its first checkpoint (bad data, Ctrl-C during collection, a full disk) holds nothing
to resume, so the same command starts it over. A resume trains the run that was started:
an edited ``config.yaml`` is refused, and so is a dataset or trace file whose bytes changed,
unless ``allow_data_change`` (``--allow-dataset-change``) says to go on with the new data.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

import npcskills
from npcskills import rundir
from npcskills.errors import Diverged, Interrupted, UserError
from npcskills.fileio import file_sha256, finite_for_json
from npcskills.train.config import (
    CONSTRAINT_TOLERANCE,
    TrainConfig,
    check_data_paths,
    load_config,
    to_dict,
)

__all__ = ["Diverged", "Interrupted", "RunResult", "skills_table", "train"]

COVERAGE_ACCURACY = 0.99
"""Expert-vs-offline accuracy at or above which the traces count as not covered."""


@dataclass
class RunResult:
    run_dir: Path
    summary: dict[str, Any]


def default_run_dir(config: TrainConfig) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{config.character or 'custom'}-{config.algorithm}-{stamp}"


def _setup_torch(config: TrainConfig) -> None:
    import torch

    from npcskills.train.heap import fix_mmap_threshold

    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True)
    fix_mmap_threshold()  # else the full-dataset passes fragment the heap (heap.py)


class _Log:
    def __init__(self, path: Path, quiet: bool) -> None:
        self.path, self.quiet = path, quiet

    def __call__(self, message: str, warn: bool = False, echo: bool = True) -> None:
        """Append to train.log; print on stderr unless quiet (or ``echo`` is false)."""
        stamp = datetime.now(timezone.utc).strftime("%H:%M:%S")
        with rundir.open_log(self.path) as f:
            f.write(f"{stamp} {'WARNING ' if warn else ''}{message}\n")
        if warn or (echo and not self.quiet):
            print(("warning: " if warn else "") + message, file=sys.stderr)


def train(
    config_path: Path | None,
    overrides: tuple[str, ...] = (),
    out: Path | None = None,
    resume: Path | None = None,
    quiet: bool = False,
    allow_data_change: bool = False,
) -> RunResult:
    """Start (or resume) a run and train it to the end."""
    if resume is not None:
        run_dir = resume
        if not run_dir.is_dir():
            raise UserError(f"{run_dir}: no such run directory")
        with rundir.RunLock(run_dir) as lock:
            config = rundir.read_config(run_dir)
            saved = run_dir / rundir.CONFIG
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
            if rundir.is_completed(run_dir):
                raise UserError(f"{run_dir}: this run is already completed")
            if not rundir.checkpoint_path(run_dir).is_file():
                raise UserError(
                    f"{run_dir}: no checkpoint to resume from (training stopped before its "
                    f"first one); start it over with the command that started it, "
                    f"npcskills train CONFIG --out {run_dir}"
                )
            return _train_in(run_dir, config, True, quiet, lock, allow_data_change)
    if config_path is None:
        raise UserError("give a CONFIG file (or --resume RUN_DIR)")
    config = load_config(config_path, overrides)
    check_data_paths(config)  # before a run directory exists
    run_dir = out if out is not None else default_run_dir(config)
    if rundir.has_run(run_dir):
        raise UserError(
            f"{run_dir}: already holds a run; use --resume {run_dir} or another --out"
        )
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(
            f"{run_dir}: cannot create the run directory ({exc.strerror})"
        ) from None
    with rundir.RunLock(run_dir) as lock:
        if rundir.has_run(run_dir):  # another process got there first and is done
            raise UserError(
                f"{run_dir}: already holds a run; use --resume {run_dir} or another --out"
            )
        over = rundir.has_config(run_dir)
        rundir.write_config(run_dir, config)
        if over:
            _Log(rundir.log_path(run_dir), quiet=True)(
                "starting over: the earlier start stopped before its first checkpoint"
            )
        return _train_in(run_dir, config, False, quiet, lock, allow_data_change)


def _first_difference(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> str:
    for key in a:
        if a[key] != b.get(key):
            if isinstance(a[key], dict) and isinstance(b.get(key), dict):
                return _first_difference(a[key], b[key], f"{prefix}{key}.")
            return f"{prefix}{key}"
    return prefix.rstrip(".")


def _check_resume(
    run_dir: Path, config: TrainConfig, checkpoint: rundir.Checkpoint
) -> None:
    """The config the run started with is the one in config.yaml (before data is loaded)."""
    then = checkpoint.started.get("config")
    if then is not None and then != to_dict(config):
        key = _first_difference(then, to_dict(config)) or _first_difference(to_dict(config), then)
        raise UserError(
            f"{run_dir / rundir.CONFIG}: edited since the run started: '{key}' is "
            f"{_at(to_dict(config), key)!r:.60} there, {_at(then, key)!r:.60} in "
            f"{rundir.CHECKPOINT}; a resume trains the run that was started (put it back, or "
            "start a new run)"
        )


def _at(tree: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        tree = tree.get(part) if isinstance(tree, dict) else None  # type: ignore[assignment]
    return tree


def _inputs(data: Any) -> dict[str, str]:
    """The files a run trains on and their sha256, as the checkpoint and summary keep them."""
    return {
        "dataset": str(Path(data.dataset_path).resolve()),
        "dataset_sha256": data.data_sha256,
        "traces": str(Path(data.traces_path).resolve()),
        "traces_sha256": file_sha256(data.traces_path),
    }


def _check_inputs(
    then: dict[str, Any], now: dict[str, str], allow_change: bool, log: _Log
) -> None:
    """Refuse (or, allowed, log) a dataset or trace file whose bytes changed since the start."""
    for kind in ("dataset", "traces"):
        old, new = then.get(f"{kind}_sha256"), now[f"{kind}_sha256"]
        if old is None or old == new:
            continue
        line = (f"{now[kind]}: the {kind} changed since the run started (sha256 {old} then, "
                f"{new} now)")
        if not allow_change:
            raise UserError(f"{line}; resume with --allow-dataset-change to go on with the new "
                            "data")
        log(f"{line}; going on with the new data (--allow-dataset-change)", warn=True)


def _train_in(
    run_dir: Path,
    config: TrainConfig,
    resuming: bool,
    quiet: bool,
    lock: rundir.RunLock,
    allow_data_change: bool = False,
) -> RunResult:
    log = _Log(rundir.log_path(run_dir), quiet)
    if lock.stale_pid is not None:
        log(f"took over {rundir.LOCK} from process {lock.stale_pid}, which is no longer running",
            echo=False)
    started = time.perf_counter()
    resumed = rundir.load_checkpoint(run_dir) if resuming else None
    if resumed is not None:
        _check_resume(run_dir, config, resumed)
    _setup_torch(config)
    from tqdm import tqdm

    from npcskills.progress import stderr_is_terminal
    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer, TrainingDiverged

    notes: list[str] = []
    data = prepare(config, notes, progress=not quiet)
    for note in notes:
        log(note)
    for warning in data.warnings:
        log(warning, warn=True)
    inputs = _inputs(data)
    if resumed is not None:
        _check_inputs(resumed.started, inputs, allow_data_change, log)
    log(f"config: {json.dumps(to_dict(config), sort_keys=True)}")
    log(
        f"data: {data.dataset.size} offline transitions in {data.dataset.num_episodes} episodes, "
        f"{len(data.traces.observations)} expert states in {data.traces.num_episodes} episodes; "
        f"expert features {list(data.expert_features)}; the policies read "
        f"{len(data.policy_features)} features x history {data.history}"
    )
    trainer = SkillTrainer(config, data)
    if trainer.policy_skipped is not None:
        episodes = int(np.count_nonzero(data.dataset.terminals))  # a terminal ends its episode
        log(f"behaviour cloning skips the {episodes} episodes that end in a terminal "
            f"({float(trainer.policy_skipped.float().mean()):.1%} of the rows; "
            "policy_skip_terminal_episodes)")
    checkpoint = rundir.checkpoint_path(run_dir)
    previous_seconds = 0.0
    if resumed is not None:
        try:
            trainer.load_state_dict(resumed.trainer)
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            detail = " ".join(str(exc).split())[:200]
            raise UserError(f"{checkpoint}: the trainer state does not fit this run "
                            f"({type(exc).__name__}: {detail})") from None
        previous_seconds = resumed.wall_seconds
        log(f"resumed from {checkpoint} at phase {trainer.phase}, iteration {trainer.iteration}")
    begun = {"config": to_dict(config), **inputs}
    warned = {"coverage": False}

    def save() -> None:
        wall = previous_seconds + time.perf_counter() - started
        rundir.save_checkpoint(run_dir, rundir.Checkpoint(trainer.state_dict(), wall, begun))
        rundir.write_metrics(run_dir, trainer.history)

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

    # signal handlers can only be set from the main thread; a sweep's trial runs elsewhere
    # (a Ray Tune worker thread) and is stopped by Ray instead
    in_main = threading.current_thread() is threading.main_thread()
    old_handler = signal.signal(signal.SIGINT, on_sigint) if in_main else None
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
        if in_main:
            signal.signal(signal.SIGINT, old_handler)
        bar.close()
    if not finished:
        save()
        log("interrupted by the user; checkpoint written")
        raise Interrupted(run_dir)
    if trainer.algorithm.doi_loop:
        for z, it in enumerate(trainer.ratio_iterations()):
            if 0 <= it < len(trainer.history) - 1:
                kl = [trainer.history[i][f"train/kl/{z}"] for i in (-1, it)]
                log(f"skill {z}: KL {kl[0]:.3f} at the last iteration is above "
                    f"{CONSTRAINT_TOLERANCE:g} x epsilon; its policy trains on the ratios of "
                    f"iteration {it + 1} of {config.outer_iterations} (KL {kl[1]:.3f}), its "
                    "last within")
    summary = build_summary(config, data, trainer, run_dir)  # no figure in it reads policies
    summary["policy_selection"] = None
    if config.policy_selection_episodes and trainer.policy_snapshots:
        record = select_policies(config, data, trainer, summary["style"], log)
        summary["policy_selection"] = finite_for_json(record)
    summary["wall_seconds"] = previous_seconds + time.perf_counter() - started
    rundir.write_policies(run_dir, saved_policies(config, data, trainer))
    rundir.write_ratios(run_dir, ratios_of(trainer))
    rundir.write_summary(run_dir, summary)  # last: its presence marks the run completed
    for line in summary["terminal_diagnostics"]["warnings"]:
        log(line, warn=True)
    if summary["terminal_diagnostics"]["warnings"] and trainer.policy_skipped is not None:
        log("behaviour cloning left the episodes that end in a terminal out "
            "(policy_skip_terminal_episodes): the ratios' weight on them did not reach "
            "the policies")
    if summary["constraints_met"] is False:
        above = [
            f"{z} ({v:.3f})"
            for z, (v, ok) in enumerate(zip(summary["kl_estimates"], summary["kl_within_eps"]))
            if not ok
        ]
        log(
            f"constraints not met: skill{'s' if len(above) > 1 else ''} {', '.join(above)} "
            f"above {CONSTRAINT_TOLERANCE:g} x epsilon {config.epsilon:g} (unclipped KL)",
            warn=True,
        )
    log(f"completed in {summary['wall_seconds']:.1f} s")
    return RunResult(run_dir, summary)


def build_summary(config: TrainConfig, data: Any, trainer: Any, run_dir: Path) -> dict[str, Any]:
    """Every figure of summary.json but the policy selection and the wall time, which the
    caller adds once the policies are final."""
    import torch

    from npcskills.train import dice
    from npcskills.train.diagnostics import terminal_diagnostics

    with torch.no_grad():
        phi = trainer.kl_estimates()  # unclipped: the constraint as it stands
        # the ratios as BC weighs them (clipped when log_ratio_clip is set), [Z, R]; with
        # policy_skip_terminal_episodes BC leaves the falling episodes' rows out of these
        used = trainer.weight_log_ratios(trainer.log_eta)
        ess = dice.effective_sample_size(used[:, : trainer.n])  # over the offline rows
    within = constraint_check(config, [float(v) for v in phi], trainer.algorithm.doi_loop)
    raw = data.dataset.observations
    eta = used[:, : trainer.n].exp().numpy()  # [Z, N], the offline rows
    means = weighted_column_means(eta / eta.mean(axis=1, keepdims=True), raw)  # [Z, D]
    def named(z: int, names: Any, columns: Any) -> dict[str, float]:
        return {name: float(means[z, col]) for name, col in zip(names, columns)}

    styles = [
        named(z, data.diversity_features, data.diversity_columns) for z in range(config.skills)
    ]
    expert_means = [
        named(z, data.expert_features, data.expert_columns) for z in range(config.skills)
    ]
    traces_means = {
        name: float(v)
        for name, v in zip(
            data.expert_features, data.traces.columns(list(data.expert_features)).mean(axis=0)
        )
    }
    accuracy = trainer.expert_accuracy
    n = trainer.n
    with torch.no_grad():
        failure = terminal_diagnostics(
            episode_ids=data.dataset.episode_ids,
            terminals=data.dataset.terminals,
            observations=raw,
            observation_names=tuple(data.dataset.metadata.observation_names),
            trace_states=data.traces.observations,
            trace_names=tuple(data.traces.feature_names),
            expert_features=tuple(data.expert_features),
            log_eta_expert=trainer.log_eta_expert[:, :n].numpy(),
            log_eta=used[:, :n].numpy(),
            reward_rows=trainer.reward_expert[0, :n].numpy(),
            reward_expert_states=trainer.expert_state_rewards()[0].numpy(),
            skills_have_own_ratios=trainer.algorithm.skill_ratios != "uniform",
        )
    summary = {
        "status": "completed",
        "env": config.character or data.dataset.metadata.env,
        "algorithm": config.algorithm,
        "skills": config.skills,
        "epsilon": config.epsilon,
        "seed": config.seed,
        "kl_estimates": [float(v) for v in phi],
        "kl_within_eps": within,
        "constraints_met": None if within is None else all(within),
        "imitation_weights": [float(v) for v in trainer.ratio_weights],
        # the loop iteration whose ratios each skill's policy trained on: the last, or the
        # skill's last iterate within 1.1 epsilon when the last was above (docs/method.md)
        "ratio_iteration": trainer.ratio_iterations() if trainer.algorithm.doi_loop else None,
        "ratio_l1_pairwise": dice.pairwise_l1(used, trainer.log_count),
        "effective_sample_size": [float(v) for v in ess],
        "discriminator": {
            "expert_vs_offline_accuracy": accuracy,
            "skill_accuracy": trainer.skill_accuracy(),
            "skill_accuracy_fit_rows": trainer.skill_accuracy(trainer.skill_fit_rows),
        },
        "style": styles,
        "expert_feature_means": expert_means,
        "expert_traces_means": traces_means,
        "coverage_warning": bool(accuracy >= COVERAGE_ACCURACY),
        "terminal_diagnostics": failure,
        "absorbing_rows": int(trainer.absorbing),
        # KL(d_O || d_E): what uniform weighting of the offline data would score, a reference
        # figure. An epsilon above it makes uniform weights feasible, which does not make the
        # constraint slack at the diversity optimum (docs/method.md, "Choosing epsilon").
        "offline_kl_to_expert": trainer.offline_kl_to_expert(),
        "data": {
            **_inputs(data),
            "transitions": data.dataset.size,
            "expert_states": int(len(data.traces.observations)),
        },
        "npcskills_version": npcskills.__version__,
        "run_id": run_dir.name,
    }
    finite: dict[str, Any] = finite_for_json(summary)
    return finite


def select_policies(
    config: TrainConfig, data: Any, trainer: Any, styles: list[dict[str, float]], log: _Log
) -> dict[str, Any]:
    """Per skill, the snapshot of the policy phase that its rollouts rate best
    (npcskills/train/selection.py); the trainer's policies become the chosen ones.
    ``styles``: the summary's per-skill weighted means of the diversity features. Returns
    the record for ``summary.json``."""
    from npcskills.envs import character_class
    from npcskills.evaluate.evaluation import TorchSkill
    from npcskills.train.networks import TanhGaussianPolicies
    from npcskills.train.selection import select

    assert config.character is not None
    saved = saved_policies(config, data, trainer)  # the inputs' normalisation and the bounds

    def source(state: dict[str, Any], z: int) -> TorchSkill:
        net = TanhGaussianPolicies.from_state(
            config.skills, trainer.policy_width, trainer.unit_actions.width,
            config.policy_layers(), state,
        )
        return TorchSkill(saved, net, z)

    expert = character_class(config.character).traces_task_metric(data.traces)
    composed, record = select(
        config.character,
        trainer.policy_snapshots,
        source,
        styles=np.array([[row[f] for f in data.diversity_features] for row in styles]),
        style_names=list(data.diversity_features),
        style_std=np.asarray(data.obs_std, dtype=np.float64)[data.diversity_columns],
        expert_task=expert,
        episodes=config.policy_selection_episodes,
        seed=config.seed,
        log=log,
    )
    trainer.policies.load_state_dict(composed)
    log(f"policy selection: chose the snapshots at steps {record['chosen_step']}")
    return record


def weighted_column_means(
    eta: np.ndarray, raw: np.ndarray, chunk: int = 1 << 16
) -> np.ndarray:
    """mean_N(eta_z * x[:, d]) for every skill and column, [Z, D], over row blocks in float64
    (``raw`` (N, D) may be a memory map: read once, in order, never whole)."""
    total = np.zeros((eta.shape[0], raw.shape[1]))
    for start in range(0, len(raw), chunk):
        block = np.asarray(raw[start : start + chunk], dtype=np.float64)
        total += eta[:, start : start + chunk].astype(np.float64) @ block
    out: np.ndarray = total / len(raw)
    return out


def ratios_of(trainer: Any) -> rundir.Ratios:
    """The final log-ratios over the offline rows, and the absorbing state's apart."""
    n = trainer.n
    log_eta, log_eta_e = trainer.log_eta.numpy(), trainer.log_eta_expert.numpy()
    return rundir.Ratios(
        log_eta=log_eta[:, :n],
        log_eta_expert=log_eta_e[:, :n],
        log_eta_absorbing=log_eta[:, n:].reshape(-1)
        if trainer.absorbing
        else np.zeros(0, np.float32),
        log_eta_expert_absorbing=log_eta_e[:, n:].reshape(-1)
        if trainer.absorbing
        else np.zeros(0, np.float32),
        absorbing_count=int(trainer.absorbing),
        reward_expert=trainer.reward_expert[:, :n].numpy(),
    )


def constraint_check(config: TrainConfig, phi: list[float], loop: bool) -> list[bool] | None:
    """Per skill, unclipped phi_z <= CONSTRAINT_TOLERANCE * epsilon; None without a DOI loop
    (the baselines have no constraint)."""
    if not loop:
        return None
    return [v <= CONSTRAINT_TOLERANCE * config.epsilon for v in phi]


def saved_policies(config: TrainConfig, data: Any, trainer: Any) -> rundir.SavedPolicies:
    """Everything an export needs, without the trainer: weights, normalisation, names,
    bounds, and the parity sample of offline observations."""
    meta = data.dataset.metadata
    rows, low, high = rundir.parity_sample(
        data.dataset.observations, data.dataset.episode_ids, data.policy_columns, data.history
    )
    return rundir.SavedPolicies(
        skills=config.skills,
        hidden=tuple(config.policy_layers()),
        state_dict=trainer.policies.state_dict(),
        obs_mean=np.array(data.obs_mean, dtype=np.float32),
        obs_std=np.array(data.obs_std, dtype=np.float32),
        action_low=np.array(meta.action_low, dtype=np.float32),
        action_high=np.array(meta.action_high, dtype=np.float32),
        observation_names=tuple(meta.observation_names),
        action_names=tuple(meta.action_names),
        control_dt=float(meta.control_dt),
        env=config.character or meta.env,
        env_id=meta.extra.get("env_id"),
        algorithm=config.algorithm,
        epsilon=config.epsilon,
        kl_estimates=tuple(float(v) for v in trainer.kl_estimates()),
        data_sha256=data.data_sha256,
        parity_observations=rows,
        data_low=low,
        data_high=high,
        policy_features=tuple(data.policy_features),
        history=data.history,
    )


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
