"""``npcskills sweep`` on Ray Tune: tiny trials, a failing trial, the files it writes.

These tests need the [sweep] extra (Ray Tune), which the README's test install and .ci/run
include: under CI (CI=true) a missing Ray fails them instead of skipping.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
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


# -- issue 27: a resume reads the project's own files only ---------------------------------------
class _Plant:
    """Unpickled, it creates the file ``path``: what a hostile sweep folder would run."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (os.system, (f"touch '{self.path}'",))


def plant_pickles(sweep_dir: Path, marker: Path) -> None:
    """Ray Tune's files as a hostile folder would hold them: tuner.pkl is a pickle, and an
    experiment state holds cloudpickled objects as hex."""
    import pickle

    ray_dir = sweep_dir / "ray"
    ray_dir.mkdir(parents=True, exist_ok=True)
    (ray_dir / "tuner.pkl").write_bytes(pickle.dumps(_Plant(marker)))
    blob = pickle.dumps(_Plant(marker)).hex()
    (ray_dir / "experiment_state-2030-01-01_00-00-00.json").write_text(
        json.dumps({"trial_data": [[blob, blob]], "runner_data": {"_session_str": "x"}}))


@pytest.fixture(scope="module")
def finished(config: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A sweep folder of one trial whose run completed (trained directly: no Ray)."""
    from npcskills.sweep.plan import make_plan
    from npcskills.sweep.trial import trial_run_dir
    from npcskills.sweep.tune import write_plan
    from npcskills.train.lifecycle import train

    folder = tmp_path_factory.mktemp("finished") / "sweep"
    folder.mkdir()
    plan = make_plan(config, ["epsilon=0.5"], 1, [], 0)
    write_plan(folder, plan)
    (trial,) = plan.trials
    train(plan.config_path, trial.overrides, out=trial_run_dir(folder, trial), quiet=True)
    return folder


def test_resume_never_unpickles_what_a_sweep_folder_holds(
    run_cli: Run, finished: Path, tmp_path: Path
) -> None:
    """Ray Tune's restore unpickled SWEEP_DIR/ray/tuner.pkl: a folder from someone else ran
    their code. The resume reads only the plan and the run directories: the marker the
    planted pickles would write never appears, with a plan (a proper resume) or without one
    (one line, exit 2)."""
    marker = tmp_path / "MARKER"
    sweep = Path(shutil.copytree(finished, tmp_path / "sweep", symlinks=True))
    plant_pickles(sweep, marker)
    code, out, err = run_cli("sweep", "--resume", str(sweep))
    assert code == 0, err
    assert "resuming" in err and "0 of 1 trials left" in err
    trial = json.loads((sweep / "sweep.json").read_text())["trials"][0]
    summary = json.loads((sweep / "runs" / trial["name"] / "summary.json").read_text())
    assert trial["status"] == "completed"
    assert trial["figures"]["ratio_l1_pairwise"] == summary["ratio_l1_pairwise"]
    bare = tmp_path / "bare"
    plant_pickles(bare, marker)
    code, _, err = run_cli("sweep", "--resume", str(bare))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "not a sweep directory (no sweep_plan.json)" in err
    assert not marker.exists()


def _edit(path: Path, change: Callable[[Any], Any]) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def _foreign_run(sweep: Path) -> None:
    (sweep / "runs" / "someone-elses").mkdir()


def _linked_run(sweep: Path) -> None:
    run = next((sweep / "runs").iterdir())
    shutil.move(str(run), str(sweep / "elsewhere"))
    os.symlink(sweep / "elsewhere", run)


def _edited_run_config(sweep: Path) -> None:
    path = next((sweep / "runs").iterdir()) / "config.yaml"
    raw = yaml.safe_load(path.read_text())
    raw["epsilon"] = 3.0
    path.write_text(yaml.safe_dump(raw))


def _results(trials: list[dict[str, Any]]) -> Callable[[Path], None]:
    def write(sweep: Path) -> None:
        (sweep / "sweep.json").write_text(json.dumps({"trials": trials}))

    return write


TAMPERED = [
    ("plan 'set' is text", lambda s: _edit(s / "sweep_plan.json", lambda p: p.__setitem__(
        "set", "epsilon=3")), "'set' must be a list of texts"),
    ("plan has a trial of its own", lambda s: _edit(s / "sweep_plan.json", lambda p: p[
        "trials"][0]["overrides"].append("data.dataset=/etc/passwd")),
     "'trials' are not the ones its grid, seeds and 'set' make"),
    ("plan without its format", lambda s: _edit(s / "sweep_plan.json", lambda p: p.pop(
        "format")), "not a sweep plan npcskills wrote"),
    ("plan seeds are text", lambda s: _edit(s / "sweep_plan.json", lambda p: p.__setitem__(
        "seeds", ["0"])), "'seeds' must be a list of 1 to 1000 seeds"),
    ("plan nested 5000 deep", lambda s: (s / "sweep_plan.json").write_text(
        "[" * 5000 + "]" * 5000), "nested deeper than 64"),
    ("runs/ holds a folder of no trial", _foreign_run, "not a trial of sweep_plan.json"),
    ("a trial's run folder is a link", _linked_run, "is a symbolic link"),
    ("a trial's config.yaml edited", _edited_run_config,
     "'epsilon' differs from the config the plan gives"),
    ("sweep.json lists other trials", _results([{"name": "x", "status": "completed"}]),
     "its trials are not the plan's"),
    ("sweep.json status unknown", _results([{"name": "epsilon=0.5_seed=0", "status": "done"}]),
     "trials[0].status must be one of"),
    ("ray/ is a link", lambda s: os.symlink(s.parent, s / "ray"), "is a symbolic link"),
]


@pytest.mark.parametrize("change,words", [c[1:] for c in TAMPERED], ids=[c[0] for c in TAMPERED])
def test_a_folder_that_disagrees_with_its_plan_is_refused_in_one_line(
    run_cli: Run, finished: Path, tmp_path: Path, change: Callable[[Path], None], words: str
) -> None:
    sweep = Path(shutil.copytree(finished, tmp_path / "sweep", symlinks=True))
    change(sweep)
    code, _, err = run_cli("sweep", "--resume", str(sweep))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert words in err, err


def test_a_config_edited_since_the_plan_is_refused(
    run_cli: Run, config: Path, tmp_path: Path
) -> None:
    from npcskills.sweep.plan import make_plan
    from npcskills.sweep.tune import write_plan

    own = tmp_path / "c.yaml"
    shutil.copy(config, own)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    write_plan(sweep, make_plan(own, ["epsilon=0.5"], 1, [], 0))
    own.write_text(own.read_text().replace("epsilon: 0.5", "epsilon: 2.0"))
    code, _, err = run_cli("sweep", "--resume", str(sweep))
    assert code == 2 and "changed since the sweep started" in err, err


def test_a_bad_data_path_in_one_trial_is_refused_before_any_work(
    run_cli: Run, config: Path, tmp_path: Path
) -> None:
    code, _, err = run_cli("sweep", str(config), "--grid",
                           f"data.traces={tmp_path / 'missing.npz'}", "--out", str(tmp_path / "s"))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "trial data.traces=" in err and "no such file" in err
    assert not (tmp_path / "s").exists()


def test_a_failed_start_is_continued_and_deleted_runs_are_run_again(
    run_cli: Run, config: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A start that fails after writing its plan left a folder that neither a rerun ("already
    holds a sweep") nor --resume ("no Ray Tune state") could use; a resume after runs/ was
    deleted reported every trial "completed". Ray's own lines and its token file stayed out
    of the terminal and the home folder: the runs here are processes of their own, with a
    home folder of their own, so that what reaches file descriptor 2 is seen."""
    import npcskills.sweep.tune
    from npcskills.errors import UserError

    sweep = tmp_path / "sweep"
    args = ["sweep", str(config), "--grid", "epsilon=0.5", "--eval-episodes", "0",
            "--out", str(sweep)]

    def full_disk(*_: Any, **__: Any) -> None:
        raise UserError("disk full (No space left on device)")

    with monkeypatch.context() as m:
        m.setattr(npcskills.sweep.tune, "prefetch_data", full_disk)
        code, _, err = run_cli(*args)
    assert code == 2 and "disk full" in err and (sweep / "sweep_plan.json").is_file()
    home = tmp_path / "home"
    home.mkdir()
    env = dict(os.environ, HOME=str(home), MPLCONFIGDIR=str(tmp_path / "mpl"),
               XDG_CACHE_HOME=str(tmp_path / "cache"))
    for name in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):
        env.pop(name, None)

    def npcskills(*argv: str) -> tuple[int, str]:
        done = subprocess.run([sys.executable, "-m", "npcskills.cli", *argv],
                              capture_output=True, text=True, env=env, timeout=600)
        return done.returncode, done.stderr

    code, err = npcskills(*args)  # the same command again: it continues the sweep
    assert code == 0, err
    ours = ("sweep directory:", "data:", "resuming ", "[1/1] ", f"{sweep} holds this sweep")
    assert all(line.startswith(ours) for line in err.strip().splitlines()), err
    assert "1 of 1 trials left" in err
    run = sweep / "runs" / "epsilon=0.5_seed=0"
    assert (run / "summary.json").is_file()
    shutil.rmtree(sweep / "runs")
    code, err = npcskills("sweep", "--resume", str(sweep))
    assert code == 0, err
    assert "1 of 1 trials left" in err and "[1/1] epsilon=0.5_seed=0: ratio L1" in err
    assert all(line.startswith(ours) for line in err.strip().splitlines()), err
    assert (run / "summary.json").is_file()  # run again, not reported from the old sweep.json
    assert list(home.iterdir()) == [], sorted(str(p) for p in home.rglob("*"))
