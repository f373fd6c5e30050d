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

    from npcskills.train.lifecycle import train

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
        assert isinstance(skill["imitation_divergence"], float)
        assert set(skill["style"]) >= {"y", "vx"}
    sf = saved["successor_feature_distance"]
    assert sf["mean_pairwise"] >= sf["min_pairwise"] >= 0
    blocked = saved["blocked"]
    assert len(blocked["per_skill_success"]) == 3 and len(blocked["settings"]) == 9
    settings = blocked["settings"]
    any_skill = [max(s["per_skill_success"]) > 0.5 for s in settings]
    assert blocked["any_skill_success"] == pytest.approx(np.mean(any_skill))


def test_expert_divergence_floor_is_below_a_random_policy(
    tiny_run: Path, evaluated: dict[str, object]
) -> None:
    """The expert's two halves are far closer to each other than a random policy's states
    are to the expert (measured: floor 0.25 nats, random 4.9), and a random policy does not
    do the task the expert does."""
    from npcskills.evaluate.evaluation import _expert_states, load_for_eval, normalised
    from npcskills.evaluate.metrics import knn_kl
    from npcskills.rollout import run_episodes

    run = load_for_eval(tiny_run)
    rng = np.random.default_rng(0)

    def random_policy(obs: np.ndarray) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, size=(len(obs), 2)).astype(np.float32)

    episodes = run_episodes("runner", random_policy, 2, 0)
    states = np.concatenate([e.observations for e in episodes])
    random_divergence = knn_kl(
        normalised(run, states, run.expert_features), _expert_states(run, run.traces)
    )
    expert = evaluated["expert"]
    assert isinstance(expert, dict)
    assert expert["imitation_divergence_floor"] < 0.25 * random_divergence
    assert max(e.task_metric for e in episodes) < expert["task_metric"]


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


def test_report_leads_with_the_skills_and_folds_the_config_away(
    run_cli: Run, tiny_run: Path, evaluated: dict[str, object]
) -> None:
    import base64
    import io

    code, _, err = run_cli("report", str(tiny_run))
    assert code == 0, err
    page = (tiny_run / "report.html").read_text()
    at = [page.index(f'<section id="{s}">') for s in ("skills", "gifs", "plots", "config")]
    assert at == sorted(at)  # the table and the GIFs first, the config last
    assert '<section id="config"><details><summary>Config</summary>' in page
    wide = re.search(r'<figure class="wide"><img alt="skills" src="data:image/gif;base64,'
                     r'([^"]+)"', page)
    assert wide and page.index("<table>") < wide.start()
    with Image.open(io.BytesIO(base64.b64decode(wide.group(1)))) as gif:  # 3 skills, a row
        assert gif.size[0] == 3 * pictures.PANEL_WIDTH and pictures.PANEL_WIDTH >= 320
    assert "figure.wide img { max-width: none; }" in page  # shown at its own size


def test_report_lists_the_training_warnings_escaped(
    run_cli: Run, tiny_run: Path, evaluated: dict[str, object], tmp_path: Path
) -> None:
    """summary.json's unlike-expert and mixed-play lines reach the page as text; a line
    that is not text is one error naming the field."""
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    summary = json.loads((run / "summary.json").read_text())
    summary["unlike_expert"] = ["skill 1 clones play unlike the expert's: <b>vx</b> & more"]
    summary["mixed_play"] = ["skill 0 clones episodes of two kinds of play: <i>x</i>"]
    (run / "summary.json").write_text(json.dumps(summary))
    code, _, err = run_cli("report", str(run))
    assert code == 0, err
    page = (run / "report.html").read_text()
    assert "<li>warning: skill 1 clones play unlike the expert&#x27;s: &lt;b&gt;vx&lt;/b&gt; " \
        "&amp; more</li>" in page
    assert "<li>warning: skill 0 clones episodes of two kinds of play: &lt;i&gt;x&lt;/i&gt;" \
        "</li>" in page
    summary["unlike_expert"] = [7]
    (run / "summary.json").write_text(json.dumps(summary))
    code, _, err = run_cli("report", str(run))
    assert code == 2 and "summary.json: 'unlike_expert'[0] is 7, expected text" in err


def test_eval_prints_a_table_and_compares_with_a_baseline(
    run_cli: Run, tiny_run: Path, tmp_path: Path
) -> None:
    """A genuinely different run as the baseline (bc on the same data): both columns in the
    table, and the baseline's own figures, not a copy of the run's."""
    from test_training import write_config

    from npcskills.train.lifecycle import train

    cache = tiny_run.parent / "cache"  # the tiny run's data, cached by content
    config = write_config(tmp_path / "bc.yaml", cache, algorithm="bc", policy_steps=200)
    train(config, out=tmp_path / "bc", quiet=True)
    code, out, err = run_cli(
        "eval", str(tiny_run), "--episodes", "2", "--baseline", str(tmp_path / "bc")
    )
    assert code == 0, err
    assert out.count("doi:task") == 1 and out.count("bc:task") == 1
    assert "doi: successor features mean pairwise" in out and "bc: successor" in out
    saved = json.loads((tiny_run / "eval" / "eval.json").read_text())
    base = saved["baseline"]
    assert base["algorithm"] == "bc" and base["run_id"] == "bc"
    assert base["expert"] == saved["expert"]  # the same traces, the same seeds
    divergences = [s["imitation_divergence"] for s in saved["skills"]]
    assert [s["imitation_divergence"] for s in base["skills"]] != divergences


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
