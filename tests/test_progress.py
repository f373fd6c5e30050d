"""Progress on stderr: a bar on a terminal, one line per phase when redirected."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from test_training import write_config

import npcskills.progress

Run = Callable[..., tuple[int, str, str]]


def test_redirected_train_writes_one_line_per_phase_and_iteration(
    run_cli: Run, tmp_path: Path
) -> None:
    config = write_config(tmp_path / "c.yaml", tmp_path / "cache")  # empty cache: collects
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "run"))
    assert code == 0, err
    assert "\r" not in err and "it/s" not in err and "step/s" not in err
    lines = err.splitlines()
    # 2 collections, notes, config, data, start, 3 phases, 3 iterations, policy
    assert len(lines) <= 20, err
    assert sum(line.startswith("collect runner/") for line in lines) == 2
    for text in ("discriminator done", "expert_value done", "skill_init done",
                 "loop iteration 1/3", "loop iteration 3/3", "policy done"):
        assert sum(text in line for line in lines) == 1, (text, err)
    assert "loop iteration 3/3: KL [" in (tmp_path / "run" / "train.log").read_text()


def test_on_a_terminal_train_draws_the_bar(
    run_cli: Run, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(npcskills.progress, "stderr_is_terminal", lambda: True)
    config = write_config(tmp_path / "c.yaml", tmp_path / "cache")
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "run"))
    assert code == 0, err
    assert "\r" in err and "step" in err  # tqdm's refreshes
    assert "loop iteration" not in err  # the bar shows it; train.log keeps the line
    assert "loop iteration 3/3" in (tmp_path / "run" / "train.log").read_text()


def test_redirected_collect_prints_one_line(run_cli: Run, tmp_path: Path) -> None:
    code, out, err = run_cli("collect", "runner", "-o", str(tmp_path / "d.npz"), "--episodes", "3")
    assert code == 0, err
    assert err == "collect runner/mixed: 3 episodes\n"
    assert "wrote" in out
