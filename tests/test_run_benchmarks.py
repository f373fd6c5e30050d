"""The benchmarks that read a trained run, on tiny runs: benchmarks/eval_speed.py,
failure_weights.py, runtime_nonfinite_check.py, demo_step_overhead.py and quickstart.py's
train.log parser. eval_speed's tiny run and failure_weights had not followed the config's
sections (issue 24) and crashed; the others are cheap beside the runs trained here once."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from benchmark_import import BENCHMARKS, benchmarks_importable
from test_training import tiny

from npcskills.config.loading import load_config
from npcskills.train.lifecycle import train

with benchmarks_importable():
    import demo_step_overhead
    import eval_speed
    import failure_weights
    import quickstart
    import runtime_nonfinite_check

DEMOS = Path(__file__).resolve().parent.parent / "demos"


@pytest.fixture(scope="module")
def runner_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 runner skills, tiny data and steps (tests/test_training.py's config; each skill
    is a GIF in the eval, the slowest part of eval_speed's test)."""
    root = tmp_path_factory.mktemp("runner")
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny(root / "cache", skills=2)))
    return train(config, out=root / "run", quiet=True).run_dir


@pytest.fixture(scope="module")
def walker_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny config on the walker, whose mixed data hold falls (terminals)."""
    root = tmp_path_factory.mktemp("walker")
    raw = tiny(root / "cache", character="walker",
               features={"expert": ["torso_vx"], "diversity": ["torso_height"]})
    raw["data"].update(episodes=6, expert_episodes=2)
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(raw))
    return train(config, out=root / "run", quiet=True).run_dir


def test_eval_speed_trains_the_runner_demo_with_its_tiny_step_counts(tmp_path: Path) -> None:
    config = load_config(eval_speed.tiny_runner_config(tmp_path))
    demo = load_config(DEMOS / "runner.yaml")
    for section, keys in eval_speed.TINY_STEPS.items():
        for key, value in keys.items():
            assert getattr(getattr(config, section), key) == value, f"{section}.{key}"
    # the demo's own choices are kept: the skills, the features and the layer sizes
    assert (config.character, config.skills) == (demo.character, demo.skills)
    assert config.features == demo.features and config.networks == demo.networks
    assert config.data.cache_dir == str(tmp_path / "cache")


def test_eval_speed_times_the_figures_the_whole_eval_and_rendering(runner_run: Path) -> None:
    report: dict[str, Any] = eval_speed.runner_eval(runner_run, 1, episodes=2)
    assert report["skills"] == 2 and report["episodes"] == 2
    assert len(report["figures_runs"]) == 1 and report["whole_eval_with_pictures_seconds"] > 0
    written = json.loads((runner_run / "eval" / "eval.json").read_text())
    assert written["pictures"]  # the whole eval ran: figures and pictures
    # in a process of its own: a test before this one may have terminated the process's
    # EGL display (the whole suite failed here with EGL_NOT_INITIALIZED; alone it passed)
    code = (f"import sys; sys.path.insert(0, {str(BENCHMARKS)!r}); import eval_speed; "
            "print(eval_speed.render_rate(False, 3), eval_speed.render_rate(True, 3))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "MUJOCO_GL": "egl"}, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    plain, shadows = (float(v) for v in done.stdout.split())
    assert plain > 0 and shadows > 0


def test_failure_weights_tables_weights_on_falling_and_expert_episodes(walker_run: Path) -> None:
    result = failure_weights.main([str(walker_run), "--baseline", str(walker_run)])
    table = result["run"]
    assert result["baseline"] == table
    assert table["expert_features"] == ["torso_vx"] and table["algorithm"] == "doi"
    assert table["terminal_rows"] > 0, "the walker's tiny data should hold a fall"
    assert 0 < table["uniform"]["falling_episodes"] < 1
    assert 0 < table["uniform"]["expert_episodes"] < 1  # the mixed data's labels were read
    names = set(table["weights"])
    assert {"skill_0", "skill_1", "skill_2", "expert_member_0"} <= names
    for row in table["weights"].values():
        assert 0 <= row["falling_episodes_share"] <= 1 and 0 <= row["expert_episodes_share"] <= 1
        assert row["falling_mean_row_weight"] > 0 and row["expert_mean_row_weight"] > 0
    assert "0" in table["before_terminal"]  # the terminal row itself
    assert set(table["before_terminal"]["0"]) == {"mean_weight", "median_weight", "mean_R_E"}
    assert isinstance(table["expert_rows_mean_R_E"], float)


def test_runtime_nonfinite_check_times_the_call_the_model_and_the_check(
    runner_run: Path,
) -> None:
    report: dict[str, Any] = runtime_nonfinite_check.main(["--run", str(runner_run),
                                                            "--blocks", "1"])
    for batch in ("batch_1", "batch_1024"):
        figures = report[batch]
        assert set(figures) == {"call_us", "model_only_us", "finite_check_alone_us"}
        assert all(v > 0 for v in figures.values())


def test_demo_step_overhead_compares_the_onnx_and_the_scripted_loops(runner_run: Path) -> None:
    report: dict[str, Any] = demo_step_overhead.main([
        "--run", str(runner_run), "--characters", "runner", "--steps", "30", "--blocks", "1"])
    (row,) = report["results"]
    assert row["character"] == "runner" and row["run"] == str(runner_run)
    for key in ("onnx_loop_step_us", "scripted_loop_step_us", "onnx_policy_call_us",
                "scripted_act_us", "loop_ratio_onnx_over_scripted"):
        assert row[key] > 0, key


def test_quickstart_reads_every_phase_end_from_train_log(runner_run: Path) -> None:
    figures = quickstart.phases((runner_run / "train.log").read_text())
    assert set(figures["phase_end_seconds"]) == {"discriminator", "expert_value", "skill_init",
                                                 "policy"}
    assert figures["loop_iterations"] == 3  # the tiny config's outer_iterations
    assert figures["train_seconds"] > 0


def test_quickstart_hands_its_overrides_to_the_training(tmp_path: Path) -> None:
    """--set reaches `npcskills train` (how the stop rules, off by default, are timed): the
    command it builds gives the demo's config with them on."""
    argv = quickstart.train_argv(tmp_path / "run", ["loop.settle_iterations=2",
                                                    "extraction.patience=2"])
    assert argv[argv.index("train") + 1] == "demos/runner.yaml"
    assert argv[-4:] == ["--set", "loop.settle_iterations=2", "--set", "extraction.patience=2"]
    config = load_config(DEMOS / "runner.yaml", [a for a in argv[-4:] if a != "--set"])
    assert (config.loop.settle_iterations, config.extraction.patience) == (2, 2)


@pytest.mark.parametrize("demo", ["walker", "quadruped"])
def test_quickstart_times_the_demo_it_is_given(tmp_path: Path, demo: str) -> None:
    """--demo picks the config each side trains, and every demo it offers has a goal."""
    argv = quickstart.train_argv(tmp_path / "run", [], demo)
    assert argv[argv.index("train") + 1] == f"demos/{demo}.yaml"
    assert (DEMOS / f"{demo}.yaml").is_file()
    assert quickstart.WALL_GOALS[demo] == 180.0
