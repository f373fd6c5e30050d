"""``npcskills eval`` and ``npcskills report`` on a tiny trained run."""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from npcskills.evaluate import pictures

Run = Callable[..., tuple[int, str, str]]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from test_training import write_config

    from npcskills.train.run import train

    root = tmp_path_factory.mktemp("evalrun")
    config = write_config(root / "c.yaml", root / "cache", policy_steps=200)
    train(config, out=root / "run", quiet=True)
    return root / "run"


@pytest.fixture(scope="module")
def evaluated(tiny_run: Path) -> dict[str, object]:
    from npcskills.evaluate.command import run_eval

    result, _ = run_eval(tiny_run, episodes=2, seed=0, baseline=None, blocked=True)
    return result


def test_eval_json_holds_every_figure(tiny_run: Path, evaluated: dict[str, object]) -> None:
    saved = json.loads((tiny_run / "eval" / "eval.json").read_text())
    assert saved == evaluated
    assert saved["episodes"] == 2 and saved["expert"]["task_metric"] == 1.0
    skills = saved["skills"]
    assert [s["index"] for s in skills] == [0, 1, 2]
    for skill in skills:
        assert 0.0 <= skill["task_metric"] <= 1.0 and skill["task_metric_std"] >= 0
        assert isinstance(skill["imitation_divergence"], float)
        assert set(skill["style"]) >= {"y", "vx"}
    sf = saved["successor_feature_distance"]
    assert sf["mean_pairwise"] >= sf["min_pairwise"] >= 0
    blocked = saved["blocked"]
    assert len(blocked["per_skill_success"]) == 3 and len(blocked["settings"]) == 9
    assert 0.0 <= blocked["any_skill_success"] <= 1.0


def test_pictures_are_written_and_gifs_fit_the_limits(
    tiny_run: Path, evaluated: dict[str, object]
) -> None:
    out = tiny_run / "eval"
    names = evaluated["pictures"]
    assert isinstance(names, list)
    assert {
        "skills.gif",
        "skill_0.gif",
        "trajectories.png",
        "trajectories_blocked.png",
        "training_curves.png",
        "ratio_split.png",
    } <= set(names)
    for name in names:
        assert (out / name).stat().st_size > 1000
    with Image.open(out / "skill_0.gif") as gif:
        frames = gif.n_frames
        duration = sum(_durations(gif))
    assert 50 <= frames <= 100 and duration <= 10_000  # 200 steps at 20 Hz, 10 fps
    assert (out / "skills.gif").stat().st_size <= pictures.MAX_GIF_BYTES


def _durations(gif: Image.Image) -> list[int]:
    out = []
    for i in range(gif.n_frames):
        gif.seek(i)
        out.append(int(gif.info["duration"]))
    return out


def test_gif_encoder_shrinks_to_the_byte_limit() -> None:
    rng = np.random.default_rng(0)
    noise = [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(150)]
    data = pictures.gif_bytes(noise, max_bytes=1_000_000)
    assert len(data) <= 1_000_000
    with Image.open(__import__("io").BytesIO(data)) as gif:
        assert gif.n_frames <= 100  # at most 10 s at 10 fps


def test_report_is_one_self_contained_page(
    run_cli: Run, tiny_run: Path, evaluated: dict[str, object]
) -> None:
    code, out, err = run_cli("report", str(tiny_run))
    assert code == 0, err
    page = (tiny_run / "report.html").read_text()
    for section in ("config", "skills", "gifs", "plots"):
        assert f'<section id="{section}">' in page
    images = re.findall(r'src="data:image/(gif|png);base64,', page)
    assert len(images) == len(evaluated["pictures"])  # type: ignore[arg-type]
    assert "http://" not in page and "https://" not in page  # nothing from the network
    assert "<table>" in page and "epsilon" in page


def test_eval_prints_a_table_and_compares_with_a_baseline(
    run_cli: Run, tiny_run: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other"
    shutil.copytree(tiny_run, other)
    code, out, err = run_cli("eval", str(tiny_run), "--episodes", "2", "--baseline", str(other))
    assert code == 0, err
    assert "doi:task" in out and out.count("doi:task") == 2  # the run and its baseline
    assert "successor features mean pairwise" in out
    saved = json.loads((tiny_run / "eval" / "eval.json").read_text())
    # the same policies on the same seeds give the same figures
    assert saved["baseline"]["skills"] == saved["skills"]


@pytest.mark.parametrize(
    "damage", ["missing", "no_summary", "bad_json", "not_completed", "no_policies"]
)
def test_bad_run_directory_exits_2(
    run_cli: Run, tiny_run: Path, tmp_path: Path, damage: str
) -> None:
    run = tmp_path / "run"
    if damage != "missing":
        shutil.copytree(tiny_run, run)
    if damage == "no_summary":
        (run / "summary.json").unlink()
    elif damage == "bad_json":
        (run / "summary.json").write_text('{"status": "comp')
    elif damage == "not_completed":
        (run / "summary.json").write_text('{"status": "running"}')
    elif damage == "no_policies":
        (run / "policies.pt").unlink()
    for command in ("eval", "report"):
        if command == "report" and damage in ("no_policies",):
            continue
        code, _, err = run_cli(command, str(run))
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (command, err)
