"""Shared fixtures: small collected data, made once per test session."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from npcskills.data.collect import collect
from npcskills.data.dataset import OfflineDataset


@pytest.fixture(scope="session")
def runner_dataset() -> OfflineDataset:
    dataset, _ = collect("runner", "mixed", episodes=12, seed=3, progress=False)
    return dataset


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
