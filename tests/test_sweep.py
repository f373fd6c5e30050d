"""``npcskills sweep`` on Ray Tune: tiny trials, a failing trial, the files it writes.

These tests need the [sweep] extra (Ray Tune), which the README's test install and .ci/run
include: under CI (CI=true) a missing Ray fails them instead of skipping.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

try:
    import ray  # noqa: F401
except ImportError:
    if os.environ.get("CI") == "true":
        raise
    pytest.skip('Ray Tune missing: pip install -e ".[test,sweep]"', allow_module_level=True)

Run = Callable[..., tuple[int, str, str]]

TINY: dict[str, Any] = {
    "algorithm": "doi",
    "skills": 2,
    "epsilon": 0.5,
    "seed": 0,
    "character": "runner",
    "data": {"episodes": 8, "expert_episodes": 2, "seed": 0, "expert_seed": 1},
    "expert_features": ["vx", "goal_dx"],
    "diversity_features": ["y"],
    "hidden": [16],
    "batch_size": 128,
    "discriminator_steps": 10,
    "expert_value_steps": 10,
    "skill_init_steps": 5,
    "outer_iterations": 2,
    "value_steps": 5,
    "skill_steps": 5,
    "policy_steps": 10,
    "disdain_heads": 1,
}


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sweep")
    raw = json.loads(json.dumps(TINY))
    raw["data"]["cache_dir"] = str(folder / "cache")
    path = folder / "tiny <b>.yaml"  # a name that must be escaped on the page
    path.write_text(yaml.safe_dump(raw))
    return path


def test_a_tiny_sweep_runs_two_trials_with_eval(
    run_cli: Run, config: Path, tmp_path: Path
) -> None:
    out = tmp_path / "sweep"
    code, stdout, err = run_cli(
        "sweep", str(config), "--grid", "epsilon=0.5,1", "--eval-episodes", "2", "--out", str(out)
    )
    assert code == 0, err
    content = json.loads((out / "sweep.json").read_text())
    assert content["counts"] == {"completed": 2, "failed": 0, "not run": 0}
    assert [t["epsilon"] for t in content["trials"]] == [0.5, 1.0]
    for trial in content["trials"]:
        run_dir = Path(trial["run_dir"])
        assert run_dir.parent == out / "runs"
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["epsilon"] == trial["epsilon"]  # the grid's value reached the run
        assert trial["figures"]["ratio_l1_pairwise"] == summary["ratio_l1_pairwise"]
        ev = trial["figures"]["eval"]
        assert ev["episodes"] == 2 and len(ev["task_metrics"]) == TINY["skills"]
        assert (run_dir / "eval" / "eval.json").is_file()
    assert err.count("] epsilon=") == 2  # one progress line per finished trial
    assert "recommended epsilon" in stdout
    page = (out / "sweep.html").read_text()
    assert "tiny &lt;b&gt;.yaml" in page and "tiny <b>" not in page
    assert "data:image/png;base64," in page and "Rule:" in page
    assert "0.8 x the expert" in page


def test_a_failing_trial_is_reported_and_the_other_completes(
    run_cli: Run, config: Path, tmp_path: Path
) -> None:
    out = tmp_path / "sweep"
    code, stdout, err = run_cli(
        # a feature name passes the config's checks and fails only once the trial reads the
        # data (an out-of-bounds lr, as this test once used, is refused before Ray starts)
        "sweep", str(config), "--grid", "diversity_features=[y],[no_such_feature]",
        "--eval-episodes", "0", "--out", str(out),
    )
    assert code == 0, err
    trials = {
        t["grid"]["diversity_features"]: t
        for t in json.loads((out / "sweep.json").read_text())["trials"]
    }
    assert trials["[y]"]["status"] == "completed"
    assert trials["[no_such_feature]"]["status"] == "failed"
    assert "is not a feature" in trials["[no_such_feature]"]["error"]
    assert "Traceback" not in trials["[no_such_feature]"]["error"]
    assert "failed: " in err and "is not a feature" in err


def test_grid_mistakes_are_one_line_before_any_work(
    run_cli: Run, config: Path, tmp_path: Path
) -> None:
    code, _, err = run_cli("sweep", str(config), "--grid", "epsilon=0.5,-1", "--out",
                           str(tmp_path / "s"))
    assert code == 2 and "trial epsilon=-1_seed=0" in err and "epsilon" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_without_ray_the_command_says_how_to_install(
    run_cli: Run, config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    import npcskills.cli  # noqa: F401  (importing npcskills never needs Ray)

    code, _, err = run_cli("sweep", str(config), "--grid", "epsilon=1")
    assert code == 2 and 'pip install -e ".[sweep]"' in err
