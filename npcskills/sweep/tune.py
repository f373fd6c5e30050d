"""Run a sweep's trials on Ray Tune: locally in-process by default, or on a Ray cluster.

Ray Tune schedules the trials (as many at once as the CPUs allow, ``--cpus-per-trial``
each), keeps a failed trial from stopping the others (``FailureConfig(max_failures=0)``:
a failure is reported, not retried), and records the experiment's state under
``SWEEP_DIR/ray/`` so that ``Tuner.restore`` finishes only what did not complete. Ray is
the optional ``[sweep]`` extra; this is the only module that imports it.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from npcskills.errors import NpcskillsError, UserError
from npcskills.fileio import atomic_write_text
from npcskills.sweep.plan import SweepPlan, TrialSpec

PLAN_FILE = "sweep_plan.json"
RAY_NAME = "ray"
INSTALL_HINT = (
    "npcskills sweep needs Ray Tune, the optional [sweep] extra: "
    'pip install -e ".[sweep]" (from a checkout) or pip install "npcskills[sweep]"'
)


class SweepInterrupted(NpcskillsError):
    """Ctrl-C during a sweep: Ray Tune saved its state; ``--resume`` finishes the rest."""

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
    path = sweep_dir / PLAN_FILE
    if not path.is_file():
        raise UserError(f"{sweep_dir}: not a sweep directory (no {PLAN_FILE})")
    try:
        return SweepPlan.from_json(json.loads(path.read_text(encoding="utf-8")))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: not a readable sweep plan ({exc})") from None


def _ray_trial(params: dict[str, Any]) -> None:
    """The Ray Tune function trainable: one trial, its figures reported once at the end.
    An expected failure travels as one line (the exception's message), not a traceback."""
    from ray import tune

    from npcskills.sweep.trial import run_trial

    sweep_dir = Path(params["sweep_dir"])
    trial = TrialSpec.from_json(params["trial"])
    try:
        figures = run_trial(sweep_dir, read_plan(sweep_dir), trial)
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
    # CRITICAL: Ray Tune logs a failed trial's traceback at ERROR; the sweep reports it as
    # one line instead (the traceback stays in the trial's error.txt under SWEEP_DIR/ray/)
    for name in ("ray", "ray.tune", "ray.train", "ray.air", "ray.data"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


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
        kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise UserError(f"cannot start {where}: {str(exc).splitlines()[0]}") from None
    return ray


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
    ray = require_ray()
    from ray import tune

    from npcskills.sweep.callback import Progress, echo_stderr, last_line
    from npcskills.sweep.results import write_results

    echo = echo or echo_stderr

    sweep_dir = sweep_dir.resolve()
    resuming = plan is None
    if plan is None:
        plan = read_plan(sweep_dir)
        experiment = sweep_dir / RAY_NAME
        if not tune.Tuner.can_restore(str(experiment)):
            raise UserError(f"{sweep_dir}: no Ray Tune state to resume from under {experiment}")
    else:
        if (sweep_dir / PLAN_FILE).exists():
            raise UserError(f"{sweep_dir}: already holds a sweep; use --resume {sweep_dir}")
        sweep_dir.mkdir(parents=True, exist_ok=True)
        write_plan(sweep_dir, plan)
    prefetch_data(plan, echo)
    _start_ray(address, num_cpus)
    try:
        trainable = tune.with_resources(_ray_trial, {"cpu": cpus_per_trial})
        done_before = _completed_names(sweep_dir) if resuming else set()
        total = len(plan.trials) - len(done_before)
        callback = Progress(total, echo)
        if resuming:
            tuner = tune.Tuner.restore(
                str(sweep_dir / RAY_NAME), trainable, resume_unfinished=True,
                resume_errored=False, restart_errored=False,
            )
            # the restored RunConfig holds the first session's callback: this session counts
            # only the trials left
            local = tuner._local_tuner  # None through a ray:// client: no progress lines
            if local is not None:
                local.get_run_config().callbacks = [callback]
            echo(f"resuming {sweep_dir}: {total} of {len(plan.trials)} trials left")
        else:
            tuner = tune.Tuner(
                trainable,
                param_space={
                    "sweep_dir": str(sweep_dir),
                    "trial": tune.grid_search([t.to_json() for t in plan.trials]),
                },
                tune_config=tune.TuneConfig(
                    max_concurrent_trials=max_concurrent,
                    trial_name_creator=_trial_name,
                    trial_dirname_creator=_trial_name,
                ),
                run_config=_run_config(sweep_dir, callback),
            )
        grid = tuner.fit()
    finally:
        ray.shutdown()
    outcomes = {}
    for result in (grid[i] for i in range(len(grid))):
        name = (result.config or {}).get("trial", {}).get("name")
        if name is None:
            continue
        raw = (result.metrics or {}).get("figures")
        if result.error is not None:
            outcomes[name] = {"status": "failed", "error": last_line(result.error)}
        elif raw:
            outcomes[name] = {"status": "completed", "figures": json.loads(raw)}
    content = write_results(sweep_dir, plan, outcomes)
    missing = [t.name for t in plan.trials if t.name not in outcomes]
    if missing:
        raise SweepInterrupted(
            f"interrupted: {len(plan.trials) - len(missing)} of {len(plan.trials)} trials "
            f"finished; resume with: npcskills sweep --resume {sweep_dir}"
        )
    return content


def _trial_name(trial: Any) -> str:
    return str(trial.config["trial"]["name"])


def _run_config(sweep_dir: Path, callback: Any) -> Any:
    from ray import tune

    return tune.RunConfig(
        name=RAY_NAME,
        storage_path=str(sweep_dir),
        failure_config=tune.FailureConfig(max_failures=0, fail_fast=False),
        verbose=0,
        callbacks=[callback],
    )


def _completed_names(sweep_dir: Path) -> set[str]:
    from npcskills.sweep.results import read_results

    previous = read_results(sweep_dir)
    return {t["name"] for t in previous.get("trials", []) if t["status"] in ("completed", "failed")}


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
