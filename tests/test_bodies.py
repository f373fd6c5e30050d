"""benchmarks/bodies.py on tiny sizes (``--quick``): the body suite end to end on Hopper.

The result's structure is what the lead reads; the behaviour behind it is checked here: the
Minari dataset the suite wrote reads back through npcskills' loader as exactly the episodes
a replay of the cached players gives, a cached expert acts bit-identically and a search is
fixed by its seed, and the traces hold states only, from reset seeds the data never used.

These tests need the [bodies] extra (sb3-contrib, minari with hdf5), which the README's test
install and .ci/run include: under CI (CI=true) a missing one fails them instead of skipping.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

try:
    import minari  # noqa: F401
    import sb3_contrib  # noqa: F401
except ImportError:
    if os.environ.get("CI") == "true":
        raise
    pytest.skip('sb3-contrib or minari missing: pip install -e ".[test,bodies]"',
                allow_module_level=True)

from benchmark_import import benchmarks_importable

from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces

with benchmarks_importable():
    import bodies
    import body_data as bd
    import body_experts as be
    import gymdrive


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, Any]]:
    out, cache = tmp_path_factory.mktemp("bodies"), tmp_path_factory.mktemp("cache")
    args = bodies.parse(["--quick", "--bodies", "hopper", "--seeds", "0", "--out", str(out),
                         "--cache", str(cache), "--set", "disdain_heads=2"])
    return out, cache, bodies.run(args)


def test_the_result_has_every_figure_per_body_seed_and_algorithm(
        quick: tuple[Path, Path, dict[str, Any]]) -> None:
    out, _, result = quick
    assert json.loads((out / "result.json").read_text()) == json.loads(json.dumps(result))
    hopper = result["bodies"]["hopper"]
    assert hopper["expert_features"] == ["rootx_vel"]
    assert hopper["diversity_features"] == ["rootz", "rooty", "thigh_joint", "leg_joint",
                                            "foot_joint"]
    assert set(hopper["players"]) <= {"expert", "other_seed", "early_1", "early_2", "random",
                                      "posture_rooty+1.5sd", "posture_thigh_joint-1.5sd"}
    assert {"expert", "posture_rooty+1.5sd", "posture_thigh_joint-1.5sd"} <= set(hopper["players"])
    assert set(hopper["wall_seconds"]) == {"experts_s", "data_s", "files_s", "total_s"}
    seed = hopper["seeds"]["0"]
    assert set(seed["algorithms"]) == {"doi", "smodice", "bc"}
    for algorithm, figures in seed["algorithms"].items():
        assert "export_refused" not in figures, figures.get("export_refused")
        # the training's warning lines, each as train.log has it
        log = (out / "hopper" / "seed0" / algorithm / "run" / "train.log").read_text()
        assert all("\n" not in line and line in log for line in figures["train_warnings"])
        assert len(figures["skills"]) == 2  # --quick sets skills=2
        assert set(figures["parity"]) == {*(f"skill_{z}.onnx" for z in
                                            range(len(figures["skills"]))), "bundle.onnx"}
        for sets in figures["parity"].values():  # the gated sets passed, each figure recorded
            assert sets["dataset"]["pass"] and sets["in_range"]["pass"]
            assert all(f["max_abs_diff"] is not None for f in sets.values())
        for skill in figures["skills"]:
            assert len(skill["forward_speed_per_episode"]) == 2
            assert skill["forward_speed"] == pytest.approx(
                np.mean(skill["forward_speed_per_episode"]), abs=2e-3)
        assert set(figures["wall_seconds"]) == {"train_s", "export_s", "drive_s"}
    assert set(seed["bars"]) == {"every DOI skill >= 0.7x the expert's forward speed",
                                 "DOI identifiability >= 0.8", "no DOI falls",
                                 "DOI SF spread >= 1.5x SMODICE's"}
    assert seed["pass"] == all(b["met"] for b in seed["bars"].values())
    assert result["pass"] == {"hopper": {"0": seed["pass"]}}
    # --set reached the trainer; nothing else but the files and features was set
    import yaml

    config = yaml.safe_load((out / "hopper" / "seed0" / "doi" / "run" / "config.yaml").read_text())
    assert config["loop"]["discriminator_heads"] == 2 and config["character"] is None
    assert config["data"]["dataset"].endswith("offline")


def test_the_minari_dataset_is_the_players_episodes_replayed(
        quick: tuple[Path, Path, dict[str, Any]]) -> None:
    out, cache, result = quick
    data = OfflineDataset.load(out / "hopper" / "offline")
    kinds = data.metadata.extra["episode_behaviours"]
    players = ["expert", "other_seed", "posture_rooty+1.5sd", "posture_thigh_joint-1.5sd",
               "early_1", "early_2", "random"]
    assert kinds == bd.schedule(players, 6)
    assert set(result["bodies"]["hopper"]["players"]) == set(kinds)  # each one's figures
    names = ["expert", "other_seed", "early_1", "early_2", "posture_a", "posture_b", "random"]
    full = bd.schedule(names, 100)  # the protocol's shares of 100 episodes
    assert {k: full.count(k) for k in names} == {
        "random": 30, "early_1": 10, "early_2": 10, "other_seed": 15, "posture_a": 13,
        "posture_b": 12, "expert": 10}
    assert result["bodies"]["hopper"]["files"]["read_back_max_abs_diff"] < 1e-6
    body, sizes = be.BODIES["hopper"], bodies.QUICK
    expert = be.LinearExpert.load(
        be.cache_path(cache, body, 0, be.SPEED, sizes.budget, sizes.steps))
    env = gymdrive.make_env(body.env_id, sizes.steps)
    i = kinds.index("expert")
    replay = be.rollout(env, expert, bd.DATA_SEED0 + i, sizes.steps, bd.NOISE,
                        np.random.default_rng([bd.DATA_SEED0, i]))  # by hand
    rows = data.episode_ids == data.episode_ids[data.episode_starts[i]]
    np.testing.assert_allclose(data.observations[rows], replay.states[:-1], atol=1e-6)
    np.testing.assert_allclose(data.next_observations[rows], replay.states[1:], atol=1e-6)
    np.testing.assert_allclose(data.actions[rows], replay.actions, atol=1e-6)
    assert data.timeouts[rows][-1] != data.terminals[rows][-1]
    assert data.terminals[rows][-1] == replay.terminated


def test_the_exported_skills_act_as_their_torch_policies_on_the_driven_states(
        quick: tuple[Path, Path, dict[str, Any]]) -> None:
    out, _, result = quick
    run = out / "hopper" / "seed0" / "doi"
    assert result["bodies"]["hopper"]["seeds"]["0"]["algorithms"]["doi"]["driven_through"] \
        == "npcskills.runtime (onnxruntime)"
    env = gymdrive.make_env("Hopper-v5", bodies.QUICK.steps)
    names = be.observation_names(env)
    onnx = gymdrive.drive(run / "onnx", env, names, [bd.EVAL_SEED0], bodies.QUICK.steps)
    torch = gymdrive.drive_torch(run / "run", env, names, [bd.EVAL_SEED0], bodies.QUICK.steps)
    assert len(onnx) == len(torch) == 2
    for a, b in zip(onnx, torch):
        assert a[0].actions.shape == b[0].actions.shape
        np.testing.assert_allclose(a[0].actions, b[0].actions, atol=1e-5)
        np.testing.assert_allclose(a[0].states, b[0].states, atol=1e-4)
    assert not np.allclose(onnx[0][0].actions[:5], onnx[1][0].actions[:5])  # two policies


def test_traces_are_the_experts_states_from_seeds_the_data_never_used(
        quick: tuple[Path, Path, dict[str, Any]]) -> None:
    out, cache, _ = quick
    traces = ExpertTraces.load(out / "hopper" / "expert.npz")
    with np.load(out / "hopper" / "expert.npz", allow_pickle=False) as raw:
        assert "actions" not in raw.files
    body, sizes = be.BODIES["hopper"], bodies.QUICK
    expert = be.LinearExpert.load(
        be.cache_path(cache, body, 0, be.SPEED, sizes.budget, sizes.steps))
    env = gymdrive.make_env(body.env_id, sizes.steps)
    first = be.rollout(env, expert, bd.TRACE_SEED0, sizes.steps)
    np.testing.assert_allclose(traces.observations[: len(first.states)], first.states,
                               atol=1e-6)
    ranges = [range(s, s + 10_000) for s in (bd.DATA_SEED0, bd.TRACE_SEED0, bd.EVAL_SEED0)]
    assert all(not set(a) & set(b) for a in ranges for b in ranges if a is not b)


def test_a_cached_expert_is_bit_identical_and_a_seed_fixes_the_search(tmp_path: Path) -> None:
    body = be.BODIES["swimmer"]
    first, early = be.find_expert(body, 3, 200, tmp_path / "a", checkpoints=[50], steps=20)
    again, early_again = be.find_expert(body, 3, 200, tmp_path / "a", checkpoints=[50],
                                        steps=20)  # from the cache
    fresh, _ = be.find_expert(body, 3, 200, tmp_path / "b", checkpoints=[50], steps=20)
    for a, b in ((first, again), (first, fresh), (early[0], early_again[0])):
        for field in ("weight", "bias", "obs_mean", "obs_var"):
            assert np.array_equal(getattr(a, field), getattr(b, field))
    assert np.any(first.weight != 0) and not np.array_equal(first.weight, early[0].weight)
    env = gymdrive.make_env(body.env_id, 20)
    runs = [be.rollout(env, p, 5, 20) for p in (first, again)]
    assert np.array_equal(runs[0].actions, runs[1].actions)
    other, _ = be.find_expert(body, 4, 200, tmp_path / "a", steps=20)
    assert not np.array_equal(other.weight, first.weight)
    bad = tmp_path / "bad.npz"
    np.savez(bad, weight=first.weight)
    with pytest.raises(RuntimeError, match="no 'bias'"):
        be.LinearExpert.load(bad)
    arrays = {k: getattr(first, k) for k in ("weight", "bias", "obs_var", "clip_obs",
                                              "epsilon", "low", "high")}
    np.savez(bad, obs_mean=np.zeros(3), **arrays)  # the swimmer observes 8 numbers
    with pytest.raises(RuntimeError, match="do not fit"):
        be.LinearExpert.load(bad)


def test_bad_arguments_are_refused_before_any_work(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        bodies.parse(["--quick", "--set", "no_equals_sign"])
    assert exc.value.code == 2 and "--set expects key=value" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        bodies.parse(["--bodies", "ant"])
    assert exc.value.code == 2


def test_a_refused_export_fails_its_bar_and_keeps_the_skills_figures() -> None:
    skill = {"vs_expert": 0.9, "falls": 0}
    doi = {"skills": [skill, skill], "identifiability": 1.0,
           "successor_feature_distance": {"mean_pairwise": 3.0},
           "export_refused": "parity check failed: ..."}
    smodice = {"successor_feature_distance": {"mean_pairwise": 1.0}}
    found = bodies.bars({"doi": doi, "smodice": smodice}, falls_count=True)
    assert found["DOI exported (bundle)"]["met"] is False
    assert found["every DOI skill >= 0.7x the expert's forward speed"]["met"] is True
    assert found["DOI SF spread >= 1.5x SMODICE's"]["measured"] == 3.0
    del doi["export_refused"]
    assert all(b["met"] for b in bodies.bars({"doi": doi, "smodice": smodice}, True).values())
    doi["skills"] = [skill, {"vs_expert": None, "falls": 1}]  # None: the expert stood still
    found = bodies.bars({"doi": doi}, falls_count=True)
    assert not found["every DOI skill >= 0.7x the expert's forward speed"]["met"]
    assert found["no DOI falls"] == {"measured": 1, "met": False}
