"""A training run's life: start or resume, the lock, checkpoints, Ctrl-C, the files at the end.

The run directory's files are :mod:`npcskills.rundir`'s: this module says what goes into
them and when, that one how they are named, written and read; the figures are
:mod:`npcskills.train.summary`'s.

One process trains a run at a time (:class:`~npcskills.rundir.RunLock`). A run that stopped
before its first checkpoint (bad data, Ctrl-C during collection, a full disk) holds nothing
to resume, so the same command starts it over. A resume trains the run that was started:
an edited ``config.yaml`` is refused, and so is a dataset or trace file whose bytes changed,
unless ``allow_data_change`` (``--allow-dataset-change``) says to go on with the new data.
Policy selection by rollouts (``experimental.policy_selection_episodes``) is the
evaluation's (:mod:`npcskills.evaluate.selection`): the caller hands it in as ``selector``.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from npcskills import progress, rundir
from npcskills.config.bounds import check_data_paths
from npcskills.config.loading import load_config, normalised, to_dict
from npcskills.config.schema import CONSTRAINT_TOLERANCE, TrainConfig
from npcskills.errors import Diverged, Interrupted, UserError
from npcskills.fileio import finite_for_json
from npcskills.train.data import PreparedData, prepare
from npcskills.train.summary import (
    COVERAGE_ACCURACY,
    build_summary,
    inputs_of,
    ratios_of,
    saved_policies,
)
from npcskills.train.trainer import Outcome, SkillTrainer, StepReport, TrainingDiverged

__all__ = ["Diverged", "Interrupted", "PolicySelector", "RunResult", "train"]

PolicySelector = Callable[[TrainConfig, PreparedData, Outcome, list[dict[str, float]],
                           Callable[[str], None]], dict[str, Any]]
"""Chooses each skill's policy among ``Outcome.policy_snapshots`` (loading the choice into
``Outcome.policies``) given the summary's styles and a log; returns the summary's record."""


@dataclass
class RunResult:
    run_dir: Path
    summary: dict[str, Any]


def default_run_dir(config: TrainConfig) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{config.character or 'custom'}-{config.algorithm}-{stamp}"


class RunLog:
    """``train.log``: every line appended with its time; printed on stderr unless quiet."""

    def __init__(self, path: Path, quiet: bool) -> None:
        self.path, self.quiet = path, quiet

    def __call__(self, message: str, warn: bool = False, echo: bool = True) -> None:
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
    selector: PolicySelector | None = None,
) -> RunResult:
    """Start (or resume) a run and train it to the end."""
    run = _Run(quiet, allow_data_change, selector)
    if resume is not None:
        return run.resume(resume, config_path, overrides)
    if config_path is None:
        raise UserError("give a CONFIG file (or --resume RUN_DIR)")
    return run.start(config_path, overrides, out)


@dataclass
class _Run:
    quiet: bool
    allow_data_change: bool
    selector: PolicySelector | None

    def start(self, config_path: Path, overrides: tuple[str, ...], out: Path | None) -> RunResult:
        notes: list[str] = []
        warnings: list[str] = []
        config = load_config(config_path, overrides, notes, warnings)
        check_data_paths(config)  # before a run directory exists
        self.check_selector(config)
        run_dir = out if out is not None else default_run_dir(config)
        taken = (f"{run_dir}: already holds a run; use --resume {run_dir} or another --out")
        if rundir.has_run(run_dir):
            raise UserError(taken)
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"{run_dir}: cannot create the run directory ({exc.strerror})") \
                from None
        with rundir.RunLock(run_dir) as lock:
            if rundir.has_run(run_dir):  # another process got there first and is done
                raise UserError(taken)
            over = rundir.has_config(run_dir)
            rundir.write_config(run_dir, config)
            log = RunLog(rundir.log_path(run_dir), self.quiet)
            if over:
                log("starting over: the earlier start stopped before its first checkpoint",
                    echo=False)
            for line in notes:
                log(line)
            for line in warnings:
                log(line, warn=True)
            return self.train_in(run_dir, config, None, lock, log)

    def resume(self, run_dir: Path, config_path: Path | None,
               overrides: tuple[str, ...]) -> RunResult:
        if not run_dir.is_dir():
            raise UserError(f"{run_dir}: no such run directory")
        with rundir.RunLock(run_dir) as lock:
            config = rundir.read_config(run_dir)
            if config_path is not None or overrides:
                asked = load_config(config_path or run_dir / rundir.CONFIG, overrides)
                if to_dict(asked) != to_dict(config):
                    diff = _first_difference(to_dict(config), to_dict(asked))
                    raise UserError(
                        f"--resume {run_dir}: the config differs from the run's at '{diff}'")
            if rundir.is_completed(run_dir):
                raise UserError(f"{run_dir}: this run is already completed")
            if not rundir.checkpoint_path(run_dir).is_file():
                raise UserError(
                    f"{run_dir}: no checkpoint to resume from (training stopped before its "
                    f"first one); start it over with the command that started it, "
                    f"npcskills train CONFIG --out {run_dir}")
            checkpoint = rundir.load_checkpoint(run_dir)
            _check_resume(run_dir, config, checkpoint)
            self.check_selector(config)
            log = RunLog(rundir.log_path(run_dir), self.quiet)
            return self.train_in(run_dir, config, checkpoint, lock, log)

    def check_selector(self, config: TrainConfig) -> None:
        """Before any work: selection by rollouts is asked for, so a selector must be given."""
        if config.experimental.policy_selection_episodes and self.selector is None:
            raise UserError("'experimental.policy_selection_episodes' needs the evaluation's "
                            "policy selection (npcskills.evaluate.selection.select_policies, "
                            "which `npcskills train` passes as the selector)")

    def train_in(self, run_dir: Path, config: TrainConfig,
                 resumed: rundir.Checkpoint | None, lock: rundir.RunLock,
                 log: RunLog) -> RunResult:
        if lock.stale_pid is not None:
            log(f"took over {rundir.LOCK} from process {lock.stale_pid}, which is no longer "
                "running", echo=False)
        started = time.perf_counter()
        _setup_torch(config)
        data, trainer = _prepare(config, log, self.quiet)
        inputs = inputs_of(data)
        previous = 0.0
        if resumed is not None:
            _check_inputs(resumed.started, inputs, self.allow_data_change, log)
            _restore(trainer, resumed, run_dir)
            previous = resumed.wall_seconds
            where = trainer.progress()
            log(f"resumed from {rundir.checkpoint_path(run_dir)} at phase {where.phase}, "
                f"iteration {where.iteration}")
        begun = {"config": to_dict(config), **inputs}

        def save() -> None:
            wall = previous + time.perf_counter() - started
            rundir.save_checkpoint(run_dir, rundir.Checkpoint(trainer.state_dict(), wall, begun))
            rundir.write_metrics(run_dir, trainer.metrics)

        finished = _drive(trainer, config, log, save, self.quiet, run_dir)
        if not finished:
            save()
            log("interrupted by the user; checkpoint written")
            raise Interrupted(run_dir)
        return self.finish(run_dir, config, data, trainer, log,
                           lambda: previous + time.perf_counter() - started)

    def finish(self, run_dir: Path, config: TrainConfig, data: PreparedData,
               trainer: SkillTrainer, log: RunLog, wall: Callable[[], float]) -> RunResult:
        """The run's files, the last of them summary.json (which marks it completed)."""
        _log_fall_backs(trainer, config, log)
        out = trainer.outcome()
        summary = build_summary(config, data, out, run_dir.name)  # no figure reads policies
        summary["policy_selection"] = None
        if self.selector is not None and out.policy_snapshots:
            record = self.selector(config, data, out, summary["style"], log)
            summary["policy_selection"] = finite_for_json(record)
        summary["wall_seconds"] = wall()
        rundir.write_policies(run_dir, saved_policies(config, data, out))
        rundir.write_ratios(run_dir, ratios_of(out))
        rundir.write_summary(run_dir, summary)  # last: its presence marks the run completed
        _log_closing_warnings(summary, out, config, log)
        log(f"completed in {summary['wall_seconds']:.1f} s")
        return RunResult(run_dir, summary)


def _setup_torch(config: TrainConfig) -> None:
    torch.set_num_threads(config.optimiser.threads)
    # no torch.use_deterministic_algorithms: on the CPU every op the trainer uses is
    # deterministic already (the golden files reproduce bit for bit without it), and the
    # flag imported torch._inductor (4 s at every start) and filled each new tensor with NaN


def _prepare(config: TrainConfig, log: RunLog, quiet: bool) -> tuple[PreparedData, SkillTrainer]:
    """The data (collected or read, then checked) and the trainer built on it."""
    notes: list[str] = []
    data = prepare(config, notes, progress=not quiet)
    for note in notes:
        log(note)
    for warning in data.warnings:
        log(warning, warn=True)
    log(f"config: {json.dumps(to_dict(config), sort_keys=True)}")
    log(
        f"data: {data.dataset.size} offline transitions in {data.dataset.num_episodes} episodes, "
        f"{len(data.traces.observations)} expert states in {data.traces.num_episodes} episodes; "
        f"expert features {list(data.expert_features)}; the policies read "
        f"{len(data.policy_features)} features x history {data.history}"
    )
    trainer = SkillTrainer(config, data)
    if trainer.left_out is not None:
        episodes = int(data.dataset.terminals.sum())  # a terminal ends its episode
        log(f"behaviour cloning leaves out the {episodes} episodes that end in a terminal "
            f"({float(trainer.left_out.float().mean()):.1%} of the rows; "
            "extraction.leave_out)")
    return data, trainer


def _restore(trainer: SkillTrainer, resumed: rundir.Checkpoint, run_dir: Path) -> None:
    try:
        trainer.load_state_dict(resumed.trainer)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        detail = " ".join(str(exc).split())[:200]
        raise UserError(f"{rundir.checkpoint_path(run_dir)}: the trainer state does not fit "
                        f"this run ({type(exc).__name__}: {detail})") from None


def _drive(trainer: SkillTrainer, config: TrainConfig, log: RunLog, save: Callable[[], None],
           quiet: bool, run_dir: Path) -> bool:
    """Train to the end (True) or to a Ctrl-C (False), a checkpoint at every boundary."""
    shown = _Display(trainer, config, log, quiet)
    warned = {"coverage": False}

    def on_boundary() -> None:
        shown.boundary()
        if not warned["coverage"] and trainer.expert_accuracy >= COVERAGE_ACCURACY:
            warned["coverage"] = True
            shown.bar.clear()
            log(
                f"the state discriminator separates expert from offline states almost perfectly "
                f"(accuracy {trainer.expert_accuracy:.3f}): the offline data does not cover the "
                "expert traces, so the ratios are unreliable. Add expert-like episodes to the "
                "offline data or choose fewer features.expert.",
                warn=True,
            )
        save()

    checkpoint = rundir.checkpoint_path(run_dir)
    with _sigint_stops() as stopped:
        try:
            return trainer.run(shown.step, on_boundary, stopped)
        except TrainingDiverged as exc:
            log(f"stopped: {exc}")
            last = (f"the last good checkpoint is {checkpoint}" if checkpoint.exists()
                    else "no checkpoint was written")
            raise Diverged(f"training diverged: {exc}; {last}") from None
        finally:
            shown.bar.close()


class _Display:
    """On a terminal a progress bar; redirected, one line per phase end and outer iteration
    instead (train.log gets those lines either way)."""

    def __init__(self, trainer: SkillTrainer, config: TrainConfig, log: RunLog,
                 quiet: bool) -> None:
        self.trainer, self.config, self.log = trainer, config, log
        self.bar_on = not quiet and progress.stderr_is_terminal()
        where = trainer.progress()
        self.total = where.total_steps
        self.phase, self.iteration = where.phase, where.iteration
        self.started = time.perf_counter()
        self.stopped = set(where.stopped)  # said before a resume
        log(f"training: {self.total} gradient steps, from step {where.steps_done}",
            echo=not self.bar_on)
        self.bar = tqdm(total=self.total, initial=where.steps_done, disable=not self.bar_on,
                        file=sys.stderr, dynamic_ncols=True, unit="step")

    def _stopped_line(self, name: str, at: int) -> str:
        c = self.config
        if name == "loop":
            return (f"loop settled at iteration {at} of {c.loop.outer_iterations}: every "
                    f"skill's KL within {CONSTRAINT_TOLERANCE:g} x epsilon and its ratios moved "
                    f"under 5% for {c.loop.settle_iterations} iterations in a row "
                    "(loop.settle_iterations)")
        return (f"behaviour cloning stopped at step {at} of {c.extraction.steps}: the weighted "
                f"loss on held-out episodes did not fall for {c.extraction.patience} checks in a "
                "row (extraction.patience)")

    def _kl(self, sep: str) -> str:
        last = self.trainer.metrics[-1]
        return sep.join(f"{last[f'train/kl/{z}']:.2f}" for z in range(self.config.skills))

    def step(self, report: StepReport) -> None:
        self.bar.update(1)
        if self.trainer.progress().step % 25 == 0:
            self.bar.set_description(
                f"{report.phase}" + (f" it {report.iteration}" if report.phase == "loop" else ""),
                refresh=False)
            if self.trainer.metrics:
                self.bar.set_postfix_str(f"KL [{self._kl(',')}] eps {self.config.epsilon:g}",
                                         refresh=False)

    def boundary(self) -> None:
        """What the last phase end or outer iteration finished, in one line; a phase that
        stopped early says so."""
        where = self.trainer.progress()
        for name, at in where.stopped.items():
            if name not in self.stopped:
                self.stopped.add(name)
                self.log(self._stopped_line(name, at), echo=not self.bar_on)
        phase, iteration = self.phase, self.iteration
        self.phase, self.iteration = where.phase, where.iteration
        elapsed = (f"step {where.steps_done}/{self.total}, "
                   f"{time.perf_counter() - self.started:.0f} s")
        if phase == "loop" and where.iteration > iteration and self.trainer.metrics:
            line = (f"loop iteration {where.iteration}/{self.config.loop.outer_iterations}: "
                    f"KL [{self._kl(', ')}] eps {self.config.epsilon:g}; {elapsed}")
        elif phase != where.phase and phase != "loop":
            line = f"{phase} done; {elapsed}"
        else:
            return
        self.log(line, echo=not self.bar_on)


@contextmanager
def _sigint_stops() -> Iterator[Callable[[], bool]]:
    """While inside, a first Ctrl-C asks the loop to stop between two steps (the callable
    says so), a second one raises KeyboardInterrupt. Signal handlers can only be set from
    the main thread; a sweep's trial runs elsewhere (a Ray Tune worker) and Ray stops it."""
    stop = {"now": False}

    def on_sigint(signum: int, frame: Any) -> None:
        if stop["now"]:
            raise KeyboardInterrupt
        stop["now"] = True

    in_main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, on_sigint) if in_main else None
    try:
        yield lambda: stop["now"]
    finally:
        if in_main:
            signal.signal(signal.SIGINT, old)


def _log_fall_backs(trainer: SkillTrainer, config: TrainConfig, log: RunLog) -> None:
    history = trainer.metrics
    for z, it in enumerate(trainer.ratio_iterations() or []):
        if 0 <= it < len(history) - 1:
            kl = [history[i][f"train/kl/{z}"] for i in (-1, it)]
            log(f"skill {z}: KL {kl[0]:.3f} at the last iteration is above "
                f"{CONSTRAINT_TOLERANCE:g} x epsilon; its policy trains on the ratios of "
                f"iteration {it + 1} of {config.loop.outer_iterations} (KL {kl[1]:.3f}), its "
                "last within")


def _log_closing_warnings(summary: dict[str, Any], out: Outcome, config: TrainConfig,
                          log: RunLog) -> None:
    focus = summary.get("focus")
    if focus:
        log(f"behaviour cloning (extraction.focus: {focus['rule']}): the skills cloned "
            f"{', '.join(str(e) for e in focus['episodes'])} of {focus['of']} episodes, "
            f"holding {', '.join(f'{s:.0%}' for s in focus['weight_share'])} of each "
            "skill's weight")
    for line in summary["unlike_expert"] + summary["mixed_play"]:
        log(line, warn=True)
    if summary.get("expert_indistinct"):
        log(summary["expert_indistinct"], warn=True)
    for line in summary["terminal_diagnostics"]["warnings"]:
        log(line, warn=True)
    if summary["terminal_diagnostics"]["warnings"] and out.rows_left_out is not None:
        log("behaviour cloning left the episodes that end in a terminal out "
            "(extraction.leave_out): the ratios' weight on them did not reach the policies")
    if summary["constraints_met"] is False:
        above = [f"{z} ({v:.3f})" for z, (v, ok)
                 in enumerate(zip(summary["kl_estimates"], summary["kl_within_eps"])) if not ok]
        log(f"constraints not met: skill{'s' if len(above) > 1 else ''} {', '.join(above)} "
            f"above {CONSTRAINT_TOLERANCE:g} x epsilon {config.epsilon:g} (unclipped KL)",
            warn=True)


def _first_difference(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> str:
    for key in a:
        if a[key] != b.get(key):
            if isinstance(a[key], dict) and isinstance(b.get(key), dict):
                return _first_difference(a[key], b[key], f"{prefix}{key}.")
            return f"{prefix}{key}"
    return prefix.rstrip(".")


def _check_resume(run_dir: Path, config: TrainConfig, checkpoint: rundir.Checkpoint) -> None:
    """The config the run started with is the one in config.yaml (before data is loaded);
    a checkpoint from before the config had sections is compared in today's form."""
    then = checkpoint.started.get("config")
    if then is None:
        return
    then, now = normalised(then), to_dict(config)
    if then == now:
        return
    key = _first_difference(then, now) or _first_difference(now, then)
    raise UserError(
        f"{run_dir / rundir.CONFIG}: edited since the run started: '{key}' is "
        f"{_at(now, key)!r:.60} there, {_at(then, key)!r:.60} in "
        f"{rundir.CHECKPOINT}; a resume trains the run that was started (put it back, or "
        "start a new run)"
    )


def _at(tree: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        tree = tree.get(part) if isinstance(tree, dict) else None  # type: ignore[assignment]
    return tree


def _check_inputs(then: dict[str, Any], now: dict[str, str], allow_change: bool,
                  log: RunLog) -> None:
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
