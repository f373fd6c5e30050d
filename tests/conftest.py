"""Shared fixtures: small collected data, made once per test session."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from npcskills.data.collect import collect
from npcskills.data.dataset import OfflineDataset


@pytest.fixture(scope="session")
def runner_dataset() -> OfflineDataset:
    dataset, _ = collect("runner", "mixed", episodes=12, seed=3, progress=False)
    return dataset


def tiny_training(**top: Any) -> dict[str, Any]:
    """A config that trains in seconds on the 12-episode runner data (``runner_dataset``)
    saved as ``d.npz`` with its traces ``t.npz`` beside it; ``top`` adds or replaces keys."""
    return {
        "character": None, "data": {"dataset": "d.npz", "traces": "t.npz"},
        "features": {"expert": ["vx", "goal_dx"], "diversity": ["y"]},
        "skills": 2, "networks": {"hidden": [32]}, "optimiser": {"batch_size": 256},
        "ratios": {"expert_value_steps": 20, "discriminator_steps": 20},
        "loop": {"outer_iterations": 1, "value_steps": 5, "skill_steps": 5,
                 "skill_init_steps": 5},
        "extraction": {"steps": 5},
        **top,
    }


@pytest.fixture(scope="session")
def tiny_config() -> Callable[..., dict[str, Any]]:
    return tiny_training


@pytest.fixture
def run_cli(tmp_path: Path) -> Callable[..., tuple[int, str, str]]:
    """Run the real console entry point in-process; returns (exit code, stdout, stderr)."""
    import contextlib
    import io
    import sys

    from npcskills.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        out, err = io.StringIO(), io.StringIO()
        old_argv = sys.argv
        sys.argv = ["npcskills", *args]
        code = 0
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                main()
        except SystemExit as exc:
            code = int(exc.code or 0)
        finally:
            sys.argv = old_argv
        return code, out.getvalue(), err.getvalue()

    return run
