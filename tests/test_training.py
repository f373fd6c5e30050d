"""``npcskills train`` end to end on tiny data: the run directory, reproducibility, faults."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from npcskills.config.loading import TrainConfig, config_from_dict, dump_yaml, load_config, to_dict
from npcskills.config.schema import FLAT_KEYS
from npcskills.train.summary import COVERAGE_ACCURACY

Run = Callable[..., tuple[int, str, str]]

TINY: dict[str, Any] = {
    "algorithm": "doi",
    "skills": 3,
    "epsilon": 0.5,
    "seed": 0,
    "character": "runner",
    "data": {"episodes": 12, "expert_episodes": 3, "seed": 0, "expert_seed": 1},
    "features": {"expert": ["vx", "goal_dx"], "diversity": ["y"]},
    "networks": {"hidden": [32], "policy_hidden": None},
    "ratios": {"discriminator_steps": 30, "expert_value_steps": 30},
    "loop": {"skill_init_steps": 10, "outer_iterations": 3, "value_steps": 20,
             "skill_steps": 10, "discriminator_heads": 2},
    "extraction": {"steps": 30},
    "optimiser": {"batch_size": 256},
    "experimental": {"disdain_beta": 0.1},
}
SUMMARY_KEYS = {
    "status",
    "env",
    "algorithm",
    "skills",
    "epsilon",
    "kl_estimates",
    "imitation_weights",
    "ratio_l1_pairwise",
    "effective_sample_size",
    "discriminator",
    "style",
    "wall_seconds",
}


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


def tiny(cache: Path, **changes: Any) -> dict[str, Any]:
    """TINY with ``changes``: a top-level key or section replaced, or a key of the flat form
    (``policy_steps=40``) set in its section."""
    raw = json.loads(json.dumps(TINY))
    raw["data"]["cache_dir"] = str(cache)
    for key, value in changes.items():
        if key in FLAT_KEYS:
            dotted, convert = FLAT_KEYS[key]
            section, name = dotted.split(".")
            raw.setdefault(section, {})[name] = convert(value) if convert else value
        else:
            raw[key] = value
    return raw


def write_config(path: Path, cache: Path, **changes: Any) -> Path:
    path.write_text(yaml.safe_dump(tiny(cache, **changes)))
    return path


def figures(summary: dict[str, Any]) -> dict[str, Any]:
    """Everything in summary.json that the seed determines (not time, not paths)."""
    return {k: v for k, v in summary.items() if k not in ("wall_seconds", "run_id", "data")}


def test_train_writes_a_complete_run_directory(run_cli: Run, tmp_path: Path, cache: Path) -> None:
    config = write_config(tmp_path / "c.yaml", cache)
    code, out, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 0, err
    run = tmp_path / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary) and summary["status"] == "completed"
    assert len(summary["kl_estimates"]) == 3 and len(summary["style"]) == 3
    assert set(summary["style"][0]) == {"y"}
    # the traces are covered (compare test_uncovered_traces_warn), and the discriminator
    # separates them from the offline data better than chance
    accuracy = summary["discriminator"]["expert_vs_offline_accuracy"]
    assert summary["coverage_warning"] is False and 0.55 < accuracy < COVERAGE_ACCURACY
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 3 and "train/kl/0" in json.loads(lines[0])
    # the resolved config loads back to the same config
    assert to_dict(load_config(run / "config.yaml")) == to_dict(load_config(config))
    state = torch.load(run / "checkpoint.pt", weights_only=True)  # no pickle needed
    assert state["trainer"]["phase"] == "done"
    policies = torch.load(run / "policies.pt", weights_only=True)
    assert policies["observation_names"][:2] == ["x", "y"] and policies["skills"] == 3
    assert f"run directory: {run}" in out and "skill" in out and "KL" in out
    assert "completed" in (run / "train.log").read_text()


def test_same_seed_same_figures_other_seed_other_figures(tmp_path: Path, cache: Path) -> None:
    from npcskills.train.lifecycle import train

    config = write_config(tmp_path / "c.yaml", cache)
    a = train(config, out=tmp_path / "a", quiet=True).summary
    b = train(config, out=tmp_path / "b", quiet=True).summary
    c = train(config, ("seed=1",), out=tmp_path / "c", quiet=True).summary
    assert figures(a) == figures(b)
    assert figures(a)["kl_estimates"] != figures(c)["kl_estimates"]


def test_baselines(tmp_path: Path, cache: Path) -> None:
    """bc weighs the data uniformly: its ratio-weighted means are the dataset's own means
    (computed here from the file) and its KL is KL(d_O || d_E) (docs/method.md). smodice
    reweighs the same data towards the expert, with independent members that disagree."""
    from npcskills.data.dataset import OfflineDataset
    from npcskills.train.lifecycle import train

    runs = {}
    for algorithm in ("bc", "smodice"):
        config = write_config(tmp_path / f"{algorithm}.yaml", cache, algorithm=algorithm)
        runs[algorithm] = train(config, out=tmp_path / algorithm, quiet=True).summary
    bc, smodice = runs["bc"], runs["smodice"]
    dataset = OfflineDataset.load(bc["data"]["dataset"])
    names = list(dataset.metadata.observation_names)
    plain = {f: float(dataset.observations[:, names.index(f)].mean()) for f in ("vx", "goal_dx")}
    for z in range(3):
        assert bc["expert_feature_means"][z] == pytest.approx(plain, rel=1e-4)
        assert bc["kl_estimates"][z] == pytest.approx(bc["offline_kl_to_expert"], rel=1e-4)
        moved = [abs(smodice["expert_feature_means"][z][f] - plain[f]) for f in plain]
        assert max(moved) > 0.05, f"smodice member {z} weighs the data uniformly"
    assert bc["offline_kl_to_expert"] > 0.01  # the offline data is not the expert's
    assert smodice["ratio_l1_pairwise"] > 0.1 and len(set(smodice["kl_estimates"])) == 3


def test_game_files_without_a_character(tmp_path: Path, cache: Path, runner_dataset: Any) -> None:
    from npcskills.data.collect import dataset_to_traces
    from npcskills.train.lifecycle import train

    meta = runner_dataset.metadata
    game = type(meta)(**{**meta.__dict__, "env": None, "behaviour": "players"})
    dataset = type(runner_dataset)(**{**runner_dataset.__dict__, "metadata": game})
    dataset.save(tmp_path / "game.npz")
    traces = dataset_to_traces(runner_dataset)
    positions = type(traces).from_arrays(traces.columns(["x", "y"]), ["x", "y"], traces.episode_ids)
    positions.save(tmp_path / "players.csv")  # a studio that logs positions only
    config = write_config(
        tmp_path / "c.yaml",
        cache,
        character=None,
        data={"dataset": "game.npz", "traces": "players.csv"},
        expert_features=["x"],
        diversity_features=["y"],
    )
    summary = train(config, out=tmp_path / "run", quiet=True).summary
    assert summary["env"] is None and summary["status"] == "completed"


@pytest.mark.parametrize(
    "change, expected",
    [
        ({"skils": 4}, "unknown key 'skils' (did you mean 'skills'?)"),
        ({"data": {"episods": 3}}, "unknown key 'data.episods' (did you mean 'data.episodes'?)"),
        ({"skills": "five"}, "'skills' must be int"),
        ({"skills": 0}, "'skills' must be in [1, 64]"),
        ({"epsilon": -1}, "'epsilon' must be in [0, 100]"),
        ({"algorithm": "gail"}, "'algorithm' must be one of doi, smodice, bc"),
        ({"networks": {"hidden": [64, "wide"]}}, "'networks.hidden[1]' must be int"),
        ({"character": "dragon"}, "'character' must be one of"),
        ({"data": {"dataset": "missing.npz"}}, "missing.npz: no such file"),
        (
            {"features": {"expert": ["vx", "speed"]}},
            "'features.expert': 'speed' is not in the expert traces",
        ),
        ({"features": {"diversity": ["altitude"]}},
         "'features.diversity': 'altitude' is not a feature"),
        ({"policy_steps": 5, "extraction": {"steps": 5}}, "are the same key"),
    ],
)
def test_config_mistakes_exit_2_naming_the_key(
    run_cli: Run, tmp_path: Path, cache: Path, change: dict[str, Any], expected: str
) -> None:
    raw = json.loads(json.dumps(TINY)) | {"data": TINY["data"] | {"cache_dir": str(cache)}}
    for key, value in change.items():
        raw[key] = raw[key] | value if isinstance(value, dict) and key in raw else value
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(raw))
    code, _, err = run_cli(
        "train", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "r"), "--quiet"
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and expected in lines[0], err


def test_a_flat_config_reads_in_sections_with_one_note(tmp_path: Path) -> None:
    """Configs from before the sections (and every run directory that holds one) load: each
    flat key in its place, the two switches as their choices, and one note saying so."""
    from golden.make import EVERY_KEY

    assert set(EVERY_KEY) - {"algorithm", "skills", "epsilon", "seed", "character"} == set(
        FLAT_KEYS)
    flat = {"character": "runner", "hidden": [8], "policy_steps": 7, "disdain_heads": 2,
            "policy_episode_weights": True, "policy_skip_terminal_episodes": False}
    (tmp_path / "flat.yaml").write_text(yaml.safe_dump(flat))
    notes: list[str] = []
    config = load_config(tmp_path / "flat.yaml", ["lr=0.001"], notes)
    assert config.networks.hidden == [8] and config.extraction.steps == 7
    assert config.loop.discriminator_heads == 2 and config.optimiser.lr == 0.001
    assert (config.extraction.weights, config.extraction.leave_out) == ("episode", "none")
    (note,) = notes
    assert "flat.yaml: read 6 key(s) of the flat form in their sections" in note
    assert "hidden -> networks.hidden" in note
    assert load_config(Path("demos/runner.yaml"), (), notes) and len(notes) == 1  # none there


def test_a_flat_set_keeps_the_stop_rules_the_file_turned_on(tmp_path: Path) -> None:
    """A flat config means the stop rules off (they came after it), but a flat ``--set`` on a
    sectioned file is one key, not a config: the file's rules stay as the file says."""
    raw = {"character": "runner", "loop": {"settle_iterations": 3},
           "extraction": {"patience": 5}}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(raw))
    for override in ("policy_steps=100", "extraction.steps=100"):
        config = load_config(tmp_path / "c.yaml", [override])
        assert config.extraction.steps == 100
        assert (config.loop.settle_iterations, config.extraction.patience) == (3, 5), override
    (tmp_path / "flat.yaml").write_text(yaml.safe_dump({"character": "runner",
                                                        "policy_steps": 100}))
    config = load_config(tmp_path / "flat.yaml", ["extraction.patience=4"])
    assert (config.loop.settle_iterations, config.extraction.patience) == (0, 4)


def test_keys_another_key_makes_meaningless_are_refused_or_warned(tmp_path: Path) -> None:
    from npcskills.errors import UserError

    def load(raw: dict[str, Any]) -> list[str]:
        (tmp_path / "c.yaml").write_text(yaml.safe_dump({"character": "runner", **raw}))
        warnings: list[str] = []
        load_config(tmp_path / "c.yaml", (), None, warnings)
        return warnings

    for raw, refusal in [
        ({"algorithm": "bc", "experimental": {"imitation_weight": 0.5}}, "bc fixes its own at 0"),
        ({"loop": {"discriminator_heads": 1}, "experimental": {"disdain_beta": 0.1}},
         "needs 'loop.discriminator_heads' of 2 or more"),
    ]:
        with pytest.raises(UserError, match=re.escape(refusal)):
            load(raw)
    (line,) = load({"algorithm": "smodice", "loop": {"outer_iterations": 3}})
    assert "smodice has no DOI loop: loop.outer_iterations is unused" in line
    (line,) = load({"experimental": {"imitation_weight": 0.3, "mu_kp": 1.0}})
    assert "pins the multipliers: experimental.mu_kp is unused" in line
    assert load({"algorithm": "smodice"}) == [] and load({}) == []


def test_bad_yaml_missing_file_and_bad_set(run_cli: Run, tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("skills: 5\n  epsilon: [1\n")
    for args, expected in [
        ([str(bad)], "bad.yaml: line"),
        ([str(tmp_path / "nope.yaml")], "no such config file"),
        (["demos/runner.yaml", "--set", "skills"], "--set expects key=value"),
        (["demos/runner.yaml", "--set", "optimiser.lr=fast"], "'optimiser.lr' must be float"),
    ]:
        code, _, err = run_cli("train", *args, "--quiet")
        assert code == 2 and expected in err and len(err.strip().splitlines()) == 1, err


def test_set_overrides_nested_keys_and_config_round_trips(tmp_path: Path) -> None:
    config = load_config(
        Path("demos/runner.yaml"), ["data.episodes=7", "networks.hidden=[8, 8]", "epsilon=2"]
    )
    assert config.data.episodes == 7 and config.networks.hidden == [8, 8]
    assert config.epsilon == 2.0
    again = yaml.safe_load(dump_yaml(config))
    assert config_from_dict(again) == config
    assert isinstance(TrainConfig().epsilon, float)


def test_uncovered_traces_warn(
    run_cli: Run, tmp_path: Path, cache: Path, runner_dataset: Any
) -> None:
    from npcskills.data.collect import dataset_to_traces

    traces = dataset_to_traces(runner_dataset)
    far = type(traces).from_arrays(
        traces.observations + 50.0, traces.feature_names, traces.episode_ids
    )
    far.save(tmp_path / "far.npz")
    config = write_config(
        tmp_path / "c.yaml",
        cache,
        data=TINY["data"] | {"cache_dir": str(cache), "traces": "far.npz"},
        discriminator_steps=300,
        lr=1e-3,
    )
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 0
    assert "warning: the state discriminator separates expert from offline states" in err
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["coverage_warning"] is True


def test_exploding_loss_stops_with_a_clear_message(
    run_cli: Run, tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # lr=1e12 exploded the loss, but 'lr' is now bounded by 1 (where nothing diverged on
    # this data): an exploding step stands in for it
    from npcskills.train.phase0 import DiscriminatorPhase

    monkeypatch.setattr(DiscriminatorPhase, "step", lambda self, state: 3e9)
    config = write_config(tmp_path / "c.yaml", cache)
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 1 and "training diverged" in err and "loss" in err
    assert not (tmp_path / "run" / "summary.json").exists()


def _start(args: list[str]) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "npcskills.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_iteration(checkpoint: Path, iteration: int, process: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if checkpoint.exists():
            try:
                state = torch.load(checkpoint, weights_only=True)["trainer"]
            except Exception:
                state = None
            if state is not None and state["phase"] == "loop" and state["iteration"] >= iteration:
                return
        time.sleep(0.05)
    raise AssertionError("the run did not reach the loop in time")


LONGER = {"outer_iterations": 6, "value_steps": 150, "skill_steps": 60}


def test_kill_9_then_resume_ends_like_an_uninterrupted_run(
    run_cli: Run, tmp_path: Path, cache: Path
) -> None:
    config = write_config(tmp_path / "c.yaml", cache, **LONGER)
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "straight"), "--quiet")
    assert code == 0, err
    process = _start(["train", str(config), "--out", str(tmp_path / "killed"), "--quiet"])
    _wait_for_iteration(tmp_path / "killed" / "checkpoint.pt", 2, process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (tmp_path / "killed" / "summary.json").exists()
    code, _, err = run_cli("train", "--resume", str(tmp_path / "killed"), "--quiet")
    assert code == 0, err
    straight = json.loads((tmp_path / "straight" / "summary.json").read_text())
    resumed = json.loads((tmp_path / "killed" / "summary.json").read_text())
    assert figures(resumed) == figures(straight)
    assert "resumed from" in (tmp_path / "killed" / "train.log").read_text()


def test_ctrl_c_writes_a_checkpoint_and_says_how_to_resume(
    run_cli: Run, tmp_path: Path, cache: Path
) -> None:
    config = write_config(tmp_path / "c.yaml", cache, **LONGER)
    process = _start(["train", str(config), "--out", str(tmp_path / "run"), "--quiet"])
    _wait_for_iteration(tmp_path / "run" / "checkpoint.pt", 1, process)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130
    assert f"npcskills train --resume {tmp_path / 'run'}" in err and "Traceback" not in err
    code, _, err = run_cli("train", "--resume", str(tmp_path / "run"), "--quiet")
    assert code == 0, err
    code, _, err = run_cli("train", "--resume", str(tmp_path / "run"), "--quiet")
    assert code == 2 and "already completed" in err


def test_policies_follow_their_weighted_data(tmp_path: Path) -> None:
    """Weighted behaviour cloning with weights that are not uniform: on the tabular MDP both
    actions (-0.5, +0.5) are taken equally often in every state, so only the weights decide.
    Skill 0 weighs the +0.5 samples 19 to 1, skill 1 the -0.5 ones; the Gaussian's mean in
    atanh space is then the weighted mean of atanh(a), tanh of it +-0.457 (uniform: 0)."""
    from test_dice_exact import _config, _tabular_files

    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer

    dataset, traces, tab = _tabular_files(tmp_path)
    torch.set_num_threads(1)
    raw = _config(dataset, traces, skills=2, discriminator_steps=0, expert_value_steps=0)
    config = config_from_dict(raw | {"policy_steps": 400})
    trainer = SkillTrainer(config, prepare(config, []))
    assert not trainer.run(should_stop=lambda: trainer.progress().phase == "policy")
    plus = trainer.data.unit_actions.tensor()[:, 0] > 0  # [N]
    weights = torch.stack([0.1 + 1.8 * plus.float(), 1.9 - 1.8 * plus.float()])  # mean 1
    trainer.state.log_eta = weights.log()
    assert trainer.run()
    with torch.no_grad():
        obs = trainer.data.obs.tensor()  # [N, D]
        actions = trainer.state.networks.policies.deterministic(obs)[..., 0].numpy()  # [2, N]
    expected = np.tanh((0.95 - 0.05) * np.arctanh(0.5))  # tanh of the weighted atanh mean
    np.testing.assert_allclose(actions[0], expected, atol=0.05)
    np.testing.assert_allclose(actions[1], -expected, atol=0.05)


def test_training_does_not_read_the_behaviour_labels(
    tmp_path: Path, cache: Path, runner_dataset: Any
) -> None:
    """The per-episode behaviour labels are for analysis only (npcskills/data/dataset.py): a
    copy of the dataset without them trains to the same summary, except for paths, run id,
    wall time and the dataset file's hash."""
    from npcskills.train.lifecycle import train

    meta = runner_dataset.metadata
    labels = meta.extra["episode_behaviours"]
    assert len(set(labels)) > 2  # there is something to leak
    kept = {k: v for k, v in meta.extra.items() if k != "episode_behaviours"}
    unlabelled = type(meta)(**{**meta.__dict__, "extra": kept})
    runner_dataset.save(tmp_path / "labelled.npz")
    type(runner_dataset)(**{**runner_dataset.__dict__, "metadata": unlabelled}).save(
        tmp_path / "unlabelled.npz"
    )
    summaries = []
    for name in ("labelled", "unlabelled"):
        data = TINY["data"] | {"cache_dir": str(cache), "dataset": f"{name}.npz"}
        config = write_config(tmp_path / f"{name}.yaml", cache, data=data)
        summaries.append(train(config, out=tmp_path / name, quiet=True).summary)
    a, b = summaries
    assert a["data"]["dataset_sha256"] != b["data"]["dataset_sha256"]
    other = ("dataset", "dataset_sha256")
    assert {k: v for k, v in a["data"].items() if k not in other} == {
        k: v for k, v in b["data"].items() if k not in other
    }
    assert figures(a) == figures(b)


@pytest.mark.slow
def test_runner_demo_keeps_its_kl_budget_and_diversifies_with_epsilon(tmp_path: Path) -> None:
    """The runner demo (demos/runner.yaml) at two budgets: after the loop every KL estimate is
    within 1.1 epsilon, and the looser budget buys more diverse skills (pairwise ratio L1).
    Policies are not trained (they do not enter either figure). About 10 minutes on 2 cores.

    Until the multiplier step was preconditioned (docs/method.md, "The multiplier step") this
    failed at epsilon 2 (KL 2.3-3.2 with these settings): the first step dropped the weights
    to 0.009 and sigma'(mu) then barely moved them. It passes since (measured 2026-12-15,
    15 minutes on 2 loaded cores)."""
    from npcskills.train.lifecycle import train

    summaries = {}
    for epsilon in (0.25, 2.0):
        summaries[epsilon] = train(
            Path("demos/runner.yaml"),
            (f"epsilon={epsilon}", "policy_steps=0", "mu_kp=0.5", "mu_kd=0.5",
             "outer_iterations=30"),
            out=tmp_path / f"eps{epsilon}",
            quiet=True,
        ).summary
    seen = {
        eps: (s["kl_estimates"], s["ratio_l1_pairwise"], s["effective_sample_size"])
        for eps, s in summaries.items()
    }  # every figure in the message, so that one slow run shows all of them
    for epsilon, summary in summaries.items():
        assert max(summary["kl_estimates"]) <= 1.1 * epsilon, seen
    assert summaries[2.0]["ratio_l1_pairwise"] > summaries[0.25]["ratio_l1_pairwise"], seen
