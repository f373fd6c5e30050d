"""Run a sweep's trials on Ray Tune: locally in-process by default, or on a Ray cluster.

Ray Tune schedules the trials (as many at once as the CPUs allow, ``--cpus-per-trial``
each) and keeps a failed trial from stopping the others (``FailureConfig(max_failures=0)``:
a failure is reported, not retried). Ray is the optional ``[sweep]`` extra; this is the
only module that imports it.

A sweep is resumed from the project's own files only: the JSON plan (``sweep_plan.json``,
checked field by field, :meth:`SweepPlan.from_json`), the trials' ordinary run directories
(each resumed by ``npcskills train --resume``'s code: ``weights_only`` checkpoints, the
config and data hashes) and the failures recorded in ``sweep.json``. Ray Tune's own state
is never read back: it pickles (``tuner.pkl``, cloudpickle inside ``experiment_state-*.json``),
and unpickling a file from a sweep folder runs whatever code it names. Each session gives
Ray a fresh experiment folder under ``SWEEP_DIR/ray/`` and leaves it there for Ray's logs.
A folder the tool did not write, or whose files disagree with the plan, is refused in one
line (:func:`check_folder`); docs/sweep.md says what is trusted and what is not.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from npcskills import rundir
from npcskills.errors import NpcskillsError, UserError
from npcskills.fileio import atomic_write_text, real_folder
from npcskills.sweep.plan import PLAN_FILE, SweepPlan, TrialSpec, check_trials
from npcskills.sweep.trial import RUNS_DIR, finished_figures, trial_run_dir
from npcskills.untrusted import read_json

RAY_NAME = "ray"
PLAN_MAX_BYTES = 64 * 1024 * 1024
INSTALL_HINT = (
    "npcskills sweep needs Ray Tune, the optional [sweep] extra: "
    'pip install -e ".[sweep]" (from a checkout) or pip install "npcskills[sweep]"'
)


class SweepInterrupted(NpcskillsError):
    """Ctrl-C during a sweep: ``--resume`` finishes the trials that did not."""

    exit_code = 130
    prefix = ""


def require_ray() -> Any:
    """The ``ray`` module, or a one-line UserError saying how to install it."""
    try:
        import ray
        import ray.tune  # noqa: F401
    except ImportError:
        raise UserError(INSTALL_HINT) from None
    return ray


def write_plan(sweep_dir: Path, plan: SweepPlan) -> None:
    atomic_write_text(sweep_dir / PLAN_FILE, json.dumps(plan.to_json(), indent=2) + "\n")


def read_plan(sweep_dir: Path) -> SweepPlan:
    """The folder's plan, every field checked; a folder without one is not a sweep."""
    path = sweep_dir / PLAN_FILE
    if not os.path.lexists(path):
        raise UserError(f"{sweep_dir}: not a sweep directory (no {PLAN_FILE}); --resume "
                        "continues only a sweep that npcskills started")
    return SweepPlan.from_json(read_json(path, PLAN_MAX_BYTES, follow=False), str(path))


def check_folder(sweep_dir: Path, plan: SweepPlan) -> None:
    """The sweep folder agrees with its plan: ``runs/`` and ``ray/`` are folders, not links;
    ``runs/`` holds only the plan's trials, each a folder whose ``config.yaml`` (if any) is
    the config the plan gives that trial. One line names what disagrees."""
    real_folder(sweep_dir / RAY_NAME, "Ray Tune's folder of the sweep")
    runs = real_folder(sweep_dir / RUNS_DIR, "the sweep's runs folder")
    if not runs.is_dir():
        return
    trials = {t.name: t for t in plan.trials}
    for entry in sorted(runs.iterdir()):
        trial = trials.get(entry.name)
        if trial is None:
            raise UserError(f"{entry}: not a trial of {PLAN_FILE} (a sweep folder holds its "
                            "plan's trials only)")
        real_folder(entry, "a trial's run directory")
        if os.path.lexists(entry / rundir.CONFIG):
            saved = _plain(rundir.read_config(entry))
            planned = _plain(plan.config_of(trial))
            if saved != planned:
                key = next(k for k in planned if saved.get(k) != planned[k])
                raise UserError(f"{entry / rundir.CONFIG}: '{key}' differs from the config the "
                                f"plan gives trial {trial.name}; not resumed")


def _plain(config: Any) -> dict[str, Any]:
    from npcskills.config.loading import to_dict

    return to_dict(config)


def _ray_trial(params: dict[str, Any]) -> None:
    """The Ray Tune function trainable: one trial, its figures reported once at the end.
    An expected failure travels as one line (the exception's message), not a traceback."""
    from ray import tune

    from npcskills.sweep.trial import run_trial

    sweep_dir = Path(params["sweep_dir"])
    try:
        plan = read_plan(sweep_dir)
        trial = next(t for t in plan.trials if t.name == params["trial"]["name"])
        figures = run_trial(sweep_dir, plan, trial)
    except NpcskillsError as exc:
        raise TrialFailed(str(exc)) from None
    tune.report({"figures": json.dumps(figures)})


class TrialFailed(RuntimeError):
    """A trial's expected failure (a UserError, a diverged run), its message as it is."""


def _quiet_ray() -> None:
    """Keep Ray's own log lines out of the user's terminal (they stay in Ray's log files)."""
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no prompt, no usage file
    # CRITICAL: Ray Tune logs a failed trial's traceback at ERROR; the sweep reports it as
    # one line instead (the traceback stays in the trial's error.txt under SWEEP_DIR/ray/)
    for name in ("ray", "ray.tune", "ray.train", "ray.air", "ray.data"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _session_token() -> None:
    """A local Ray instance authenticates its processes with a token; unless the user set
    one up (``RAY_AUTH_TOKEN``, ``RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``), Ray writes
    a new one to ``~/.ray/auth_token``. Give this session's instance a token of its own in
    its environment instead (the workers inherit it), so nothing lands in the home folder."""
    if any(k in os.environ for k in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")):
        return
    if (Path.home() / ".ray" / "auth_token").exists():
        return
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)


def _start_ray(address: str | None, num_cpus: int | None) -> Any:
    ray = require_ray()
    _quiet_ray()
    if ray.is_initialized():
        return ray
    kwargs: dict[str, Any] = {
        "logging_level": logging.ERROR,
        "log_to_driver": False,
        "include_dashboard": False,
        "configure_logging": True,
    }
    if address is None:
        _session_token()
        kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise UserError(f"cannot start {where}: {str(exc).splitlines()[0]}") from None
    return ray


def _prepare_folder(sweep_dir: Path, plan: SweepPlan | None, echo: Callable[[str], None]
                    ) -> tuple[SweepPlan, bool]:
    """The plan to run and whether the folder held it already: ``plan`` None reads it back
    (``--resume``); a new plan goes into a new or empty folder, or into one holding the very
    same plan (an earlier start that stopped before its trials: the rerun continues it)."""
    if plan is None:
        plan = read_plan(sweep_dir)
        plan.check_config_file()
        return plan, True
    if os.path.lexists(sweep_dir / PLAN_FILE):
        if read_plan(sweep_dir).to_json() != plan.to_json():
            raise UserError(f"{sweep_dir}: already holds another sweep; use --resume "
                            f"{sweep_dir}, or another --out")
        echo(f"{sweep_dir} holds this sweep's plan already: continuing it")
        return plan, True
    if sweep_dir.is_dir() and any(sweep_dir.iterdir()):
        raise UserError(f"{sweep_dir}: holds files but no {PLAN_FILE}; give a new or empty "
                        "folder for the sweep")
    try:
        sweep_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{sweep_dir}: cannot create the sweep folder ({exc.strerror})") from None
    write_plan(sweep_dir, plan)
    return plan, False


def _state(sweep_dir: Path, plan: SweepPlan) -> tuple[list[TrialSpec], dict[str, Any]]:
    """The trials still to run, and the outcomes of the others: a trial whose run directory
    is complete (and evaluated, when the plan evaluates) is done, a trial ``sweep.json``
    records as failed stays failed; every other one runs (deleted run folders included)."""
    from npcskills.sweep.results import read_failures

    check_folder(sweep_dir, plan)
    failed = read_failures(sweep_dir, plan)
    pending: list[TrialSpec] = []
    outcomes: dict[str, Any] = {}
    for trial in plan.trials:
        if trial.name in failed:
            outcomes[trial.name] = {"status": "failed", "error": failed[trial.name]}
            continue
        figures = finished_figures(trial_run_dir(sweep_dir, trial), plan, trial)
        if figures is None:
            pending.append(trial)
        else:
            outcomes[trial.name] = {"status": "completed", "figures": figures}
    return pending, outcomes


def run_sweep(
    sweep_dir: Path,
    plan: SweepPlan | None,
    *,
    address: str | None = None,
    cpus_per_trial: float = 1.0,
    max_concurrent: int | None = None,
    num_cpus: int | None = None,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run ``plan`` into ``sweep_dir`` (``plan`` None: resume the sweep there); returns
    sweep.json's content after writing sweep.json and sweep.html. Raises
    :class:`SweepInterrupted` after Ctrl-C, with the results so far written."""
    from npcskills.sweep.callback import echo_stderr
    from npcskills.sweep.page import write_page
    from npcskills.sweep.results import write_results

    echo = echo or echo_stderr
    sweep_dir = sweep_dir.resolve()
    plan, existed = _prepare_folder(sweep_dir, plan, echo)
    if existed:
        check_trials(plan)  # the same checks a new plan had, data paths included
        pending, outcomes = _state(sweep_dir, plan)
        echo(f"resuming {sweep_dir}: {len(pending)} of {len(plan.trials)} trials left")
    else:
        pending, outcomes = list(plan.trials), {}
    if pending:
        prefetch_data(plan, echo)
        outcomes.update(_run_on_ray(sweep_dir, pending, address, cpus_per_trial,
                                    max_concurrent, num_cpus, echo))
    content = write_results(sweep_dir, plan, outcomes)
    write_page(sweep_dir, content)
    missing = [t.name for t in plan.trials if t.name not in outcomes]
    if missing:
        raise SweepInterrupted(
            f"interrupted: {len(plan.trials) - len(missing)} of {len(plan.trials)} trials "
            f"finished; resume with: npcskills sweep --resume {sweep_dir}"
        )
    return content


def _run_on_ray(
    sweep_dir: Path, trials: list[TrialSpec], address: str | None, cpus_per_trial: float,
    max_concurrent: int | None, num_cpus: int | None, echo: Callable[[str], None],
) -> dict[str, Any]:
    """Run ``trials`` as one fresh Ray Tune experiment; their outcomes by name."""
    ray = require_ray()
    from ray import tune

    from npcskills.sweep.callback import Progress, last_line

    _start_ray(address, num_cpus)
    try:
        tuner = tune.Tuner(
            tune.with_resources(_ray_trial, {"cpu": cpus_per_trial}),
            param_space={
                "sweep_dir": str(sweep_dir),
                "trial": tune.grid_search([{"name": t.name} for t in trials]),
            },
            tune_config=tune.TuneConfig(
                max_concurrent_trials=max_concurrent,
                trial_name_creator=_trial_name,
                trial_dirname_creator=_trial_name,
            ),
            run_config=_run_config(sweep_dir, Progress(len(trials), echo)),
        )
        grid = tuner.fit()
    finally:
        ray.shutdown()
    outcomes: dict[str, Any] = {}
    for result in (grid[i] for i in range(len(grid))):
        name = (result.config or {}).get("trial", {}).get("name")
        if name is None:
            continue
        raw = (result.metrics or {}).get("figures")
        if result.error is not None:
            outcomes[name] = {"status": "failed", "error": last_line(result.error)}
        elif raw:
            outcomes[name] = {"status": "completed", "figures": json.loads(raw)}
    return outcomes


def _trial_name(trial: Any) -> str:
    return str(trial.config["trial"]["name"])


def _run_config(sweep_dir: Path, callback: Any) -> Any:
    """A new experiment folder per session (``ray/session-<time>-<pid>``): Ray never finds,
    and npcskills never reads, an earlier one."""
    from ray import tune

    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return tune.RunConfig(
        name=f"session-{stamp}-{os.getpid()}",
        storage_path=str(sweep_dir / RAY_NAME),
        failure_config=tune.FailureConfig(max_failures=0, fail_fast=False),
        verbose=0,
        callbacks=[callback],
    )


def prefetch_data(plan: SweepPlan, echo: Callable[[str], None]) -> None:
    """Collect (or find in the cache) every distinct dataset the trials need, once, before
    the trials start: concurrent trials would otherwise each collect the same data."""
    from npcskills.config.loading import to_dict
    from npcskills.train.data import prepare

    seen: set[str] = set()
    for trial in plan.trials:
        config = plan.config_of(trial)
        key = json.dumps([config.character, to_dict(config)["data"]], sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        notes: list[str] = []
        prepare(config, notes)
        for note in notes:
            echo(note)
