"""The progress line per finished trial, as a Ray Tune callback (imports Ray: load it only
after :func:`npcskills.sweep.tune.require_ray`). Module-level, so that Ray Tune can pickle
it with the experiment's state."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from ray import tune

from npcskills.sweep.results import figures_line


def echo_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def last_line(error: Any) -> str:
    """A trial's error as one line: the failing exception's own message."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    for line in reversed(lines):
        if "TrialFailed:" in line:
            return line.split("TrialFailed:", 1)[1].strip()
    return lines[-1] if lines else type(error).__name__


class Progress(tune.Callback):  # type: ignore[misc]
    """``[3/6] epsilon=1_seed=0: <figures> (412 s)`` as each trial finishes or fails."""

    def __init__(self, total: int, echo: Any = echo_stderr) -> None:
        self.total, self.echo = total, echo
        self.done = 0
        self.started = time.perf_counter()

    def _line(self, trial: Any, text: str) -> None:
        self.done += 1
        elapsed = time.perf_counter() - self.started
        name = trial.config["trial"]["name"]
        self.echo(f"[{self.done}/{self.total}] {name}: {text} ({elapsed:.0f} s)")

    def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
        raw = (trial.last_result or {}).get("figures")
        self._line(trial, figures_line(json.loads(raw)) if raw else "completed")

    def on_trial_error(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
        error = "failed"
        if trial.error_file and Path(trial.error_file).is_file():
            error = "failed: " + last_line(Path(trial.error_file).read_text(errors="replace"))
        self._line(trial, error)
