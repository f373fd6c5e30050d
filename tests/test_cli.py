"""The command line: real output files, closing summaries, and exit 2 on user mistakes."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces

Run = Callable[..., tuple[int, str, str]]


def test_envs_lists_every_character_with_its_features(run_cli: Run) -> None:
    code, out, _ = run_cli("envs")
    assert code == 0
    for name in ("runner", "walker", "quadruped"):
        assert f"{name} (npcskills/" in out
    assert "goal_dx" in out and "torso_height" in out and "base_vx" in out


def test_collect_writes_a_dataset_and_summarises(run_cli: Run, tmp_path: Path) -> None:
    out_path = tmp_path / "sub" / "d.npz"
    code, out, _ = run_cli(
        "collect", "runner", "-o", str(out_path), "--episodes", "4", "--seed", "1", "--quiet"
    )
    assert code == 0
    dataset = OfflineDataset.load(out_path)
    assert dataset.num_episodes == 4 and dataset.metadata.behaviour == "mixed"
    assert "4 episodes" in out and f"{dataset.size} transitions" in out and "steps/s" in out
    assert "goal_reached" in out
    assert not list(out_path.parent.glob(".*"))  # no temporary files left behind


def test_collect_state_only_writes_csv_traces(run_cli: Run, tmp_path: Path) -> None:
    out_path = tmp_path / "expert.csv"
    code, _, _ = run_cli(
        "collect",
        "runner",
        "-o",
        str(out_path),
        "--behaviour",
        "expert",
        "--episodes",
        "2",
        "--state-only",
        "--quiet",
    )
    assert code == 0
    traces = ExpertTraces.load(out_path)
    assert traces.num_episodes == 2 and traces.feature_names[:2] == ("x", "y")


@pytest.mark.parametrize(
    "args, expected",
    [
        (["collect", "dragon", "-o", "{tmp}/d.npz"], "unknown character 'dragon'"),
        (
            ["collect", "runner", "-o", "{tmp}/d.npz", "--behaviour", "zigzag"],
            "unknown behaviour 'zigzag'",
        ),
        (["collect", "runner", "-o", "{tmp}/d.txt"], "must end in .npz"),
        (["collect", "runner", "-o", "{tmp}/d.npz", "--episodes", "0"], "at least 1"),
        (["collect", "runner", "-o", "{tmp}/d.npz", "--episodes", "many"], "not a valid integer"),
        (["collect", "runner", "-o", "{tmp}/d.npz", "--seed", "-4"], "non-negative"),
        (["collect", "runner", "-o", "{tmp}/file.npz/d.npz"], "cannot write here"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(
    run_cli: Run, tmp_path: Path, args: list[str], expected: str
) -> None:
    (tmp_path / "file.npz").write_text("a file, not a folder")
    code, out, err = run_cli(*[a.format(tmp=tmp_path) for a in args])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0]
    assert "Traceback" not in err


def test_installed_console_script_runs() -> None:
    """The entry point a user types, in a fresh interpreter (catches packaging mistakes)."""
    result = subprocess.run(
        [sys.executable, "-c", "from npcskills.cli import main; main()", "envs"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "quadruped" in result.stdout


def test_help_gives_the_order_of_work_and_each_command_an_example(run_cli: Run) -> None:
    code, out, _ = run_cli("--help")
    assert code == 0
    order = "init -> collect -> validate -> train -> eval -> report -> export -> demo"
    assert f"Order of work: {order}" in " ".join(out.split())  # click wraps the epilog
    listed = [line.split()[0] for line in out.split("Commands:")[1].splitlines()[1:10]]
    assert listed == [
        "init", "envs", "collect", "validate", "train", "eval", "report", "export", "demo"
    ]
    for command in listed:
        code, text, _ = run_cli(command, "--help")
        assert code == 0
        examples = [line.strip() for line in text.splitlines() if "Example:" in line]
        assert len(examples) == 1 and examples[0].startswith(f"Example: npcskills {command}")
