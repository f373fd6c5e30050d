"""``npcskills export --format onnx``: parity with torch, metadata, byte-identical re-export,
the engine flavors' tensor contracts, and an export that refuses (nothing written)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from npcskills.exporters import parity
from npcskills.exporters.onnx import _normalise, export
from test_training import write_config

from npcskills.data.dataset import OfflineDataset
from npcskills.networks import TanhGaussianPolicies
from npcskills.rundir import CompletedRun, load_completed
from npcskills.runtime import HISTORY_KEYS, METADATA_KEYS, SkillPolicy

Run = Callable[..., tuple[int, str, str]]
CPU = ["CPUExecutionProvider"]


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny runner run (3 skills, hidden [32]) for the whole session."""
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("export_run")
    config = write_config(root / "c.yaml", root / "cache")
    return train(config, out=root / "run", quiet=True).run_dir


@pytest.fixture(scope="session")
def native(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("native")
    export(run_dir, out, bundle=True)
    return out


def reference(run_dir: Path, obs: np.ndarray) -> np.ndarray:
    """The torch policy and the documented formula, written out independently: (Z, B, A)."""
    saved = torch.load(run_dir / "policies.pt", weights_only=True)
    net = TanhGaussianPolicies(
        saved["skills"], len(saved["observation_names"]), len(saved["action_names"]),
        saved["hidden"],
    )
    net.load_state_dict(saved["policies"])
    with torch.no_grad():
        x = (torch.from_numpy(obs) - saved["obs_mean"]) / saved["obs_std"]
        unit = net.deterministic(x)
        low, high = saved["action_low"], saved["action_high"]
        return (low + (unit + 1) / 2 * (high - low)).numpy()


def dataset_obs(run_dir: Path, n: int = 1000) -> np.ndarray:
    summary = json.loads((run_dir / "summary.json").read_text())
    return OfflineDataset.load(summary["data"]["dataset"]).observations[:n]  # (n, D)


def test_every_skill_and_the_bundle_match_torch(run_dir: Path, native: Path) -> None:
    obs = np.concatenate([dataset_obs(run_dir), np.full((4, 6), 1e4, np.float32),
                          np.zeros((1, 6), np.float32)])
    expected = reference(run_dir, obs)  # (3, N, 2)
    for z in range(3):
        got = SkillPolicy.load(native / f"skill_{z}.onnx")(obs)
        assert np.abs(got - expected[z]).max() <= 1e-5
    skills = np.arange(len(obs)) % 3
    got = SkillPolicy.load(native / "bundle.onnx")(obs, skills)
    assert np.abs(got - expected[skills, np.arange(len(obs))]).max() <= 1e-5


def test_models_pass_the_full_checker_with_a_dynamic_batch(native: Path) -> None:
    for path in sorted(native.glob("*.onnx")):
        model = onnx.load(path)
        onnx.checker.check_model(model, full_check=True)
        assert all(t.data_location == onnx.TensorProto.DEFAULT for t in model.graph.initializer)
        assert [o.version for o in model.opset_import] == [13]
        dims = model.graph.input[0].type.tensor_type.shape.dim
        assert dims[0].dim_param == "batch" and dims[1].dim_value == 6
    policy = SkillPolicy.load(native / "skill_0.onnx")
    for batch in (1, 7, 1024):
        assert policy(np.zeros((batch, 6), np.float32)).shape == (batch, 2)


def test_metadata_keys_and_values(run_dir: Path, native: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    session = ort.InferenceSession(str(native / "skill_1.onnx"), providers=CPU)
    modelmeta = session.get_modelmeta()
    meta = modelmeta.custom_metadata_map
    assert set(meta) == set(METADATA_KEYS + HISTORY_KEYS)
    assert (meta["obs.history"], json.loads(meta["obs.frame_names"])) == (
        "1", ["x", "y", "vx", "vy", "goal_dx", "goal_dy"]
    )
    assert modelmeta.producer_name == "npcskills" and modelmeta.version == 1
    assert "skill 1 of 3" in modelmeta.description
    assert onnx.load(native / "skill_1.onnx").producer_version == "0.1.0"
    assert meta["npcskills.format_version"] == "1" and meta["model.flavor"] == "native"
    assert (meta["env.name"], meta["env.id"], meta["env.version"]) == (
        "runner", "npcskills/Runner-v0", "0"
    )
    assert json.loads(meta["obs.names"]) == ["x", "y", "vx", "vy", "goal_dx", "goal_dy"]
    assert json.loads(meta["action.names"]) == ["force_x", "force_y"]
    assert (meta["obs.dim"], meta["action.dim"]) == ("6", "2")
    assert json.loads(meta["action.low"]) == [-1.0, -1.0]
    assert json.loads(meta["action.high"]) == [1.0, 1.0]
    assert meta["action.space"] == "character" and float(meta["control.dt"]) == 0.05
    assert (meta["skill.index"], meta["skill.count"], meta["skill.name"]) == ("1", "3", "skill_1")
    assert meta["train.algorithm"] == "doi" and float(meta["train.epsilon"]) == 0.5
    assert json.loads(meta["train.kl_estimate"]) == summary["kl_estimates"][1]
    assert meta["train.run_id"] == summary["run_id"]
    config_sha = hashlib.sha256((run_dir / "config.yaml").read_bytes()).hexdigest()
    assert meta["train.config_sha256"] == config_sha
    assert meta["data.sha256"] == summary["data"]["dataset_sha256"]
    bundle = SkillPolicy.load(native / "bundle.onnx").metadata
    assert bundle["skill.index"] == "all" and bundle["skill.name"] == "bundle"
    assert json.loads(bundle["train.kl_estimate"]) == summary["kl_estimates"]


def test_manifest_lists_every_file_with_its_sha256(native: Path) -> None:
    manifest = json.loads((native / "manifest.json").read_text())
    files = {e["file"]: e for e in manifest["files"]}
    assert set(files) == {"skill_0.onnx", "skill_1.onnx", "skill_2.onnx", "bundle.onnx"}
    for name, entry in files.items():
        assert entry["sha256"] == hashlib.sha256((native / name).read_bytes()).hexdigest()
        assert entry["metadata"]["npcskills.format_version"] == "1"
    assert manifest["parity"]["observations"]["dataset"] >= 1000


def test_exporting_twice_gives_byte_identical_files(run_dir: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        export(run_dir, tmp_path / name, bundle=True)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir())
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_mlagents_flavor_has_ml_agents_tensors(run_dir: Path, tmp_path: Path) -> None:
    export(run_dir, tmp_path, flavor="mlagents")
    model = onnx.load(tmp_path / "skill_0.onnx")
    assert [o.version for o in model.opset_import] == [9]
    session = ort.InferenceSession(str(tmp_path / "skill_0.onnx"), providers=CPU)
    assert [(i.name, i.shape, i.type) for i in session.get_inputs()] == [
        ("obs_0", ["batch", 6], "tensor(float)")
    ]
    assert [(o.name, o.shape) for o in session.get_outputs()] == [
        ("version_number", [1]),
        ("memory_size", [1]),
        ("continuous_actions", ["batch", 2]),
        ("continuous_action_output_shape", [1]),
        ("deterministic_continuous_actions", ["batch", 2]),
    ]
    obs = dataset_obs(run_dir)
    version, memory, actions, shape, deterministic = session.run(None, {"obs_0": obs})
    assert (version.tolist(), memory.tolist(), shape.tolist()) == ([3.0], [0.0], [2.0])
    assert np.array_equal(actions, deterministic)
    assert np.abs(deterministic - reference(run_dir, obs)[0]).max() <= 1e-5  # bounds are [-1, 1]
    assert np.abs(deterministic).max() <= 1.0


def test_godot_flavor_has_godot_rl_agents_tensors(run_dir: Path, tmp_path: Path) -> None:
    export(run_dir, tmp_path, flavor="godot")
    session = ort.InferenceSession(str(tmp_path / "skill_2.onnx"), providers=CPU)
    assert [(i.name, i.shape, i.type) for i in session.get_inputs()] == [
        ("obs", ["batch_size", 6], "tensor(float)"),
        ("state_ins", ["batch_size"], "tensor(float)"),
    ]
    # ONNXInference.cs reads OutputMetadata["output"].Dimensions[1] as the action size
    assert [(o.name, o.shape) for o in session.get_outputs()] == [
        ("output", ["batch_size", 2]),
        ("state_outs", ["batch_size"]),
    ]
    obs = dataset_obs(run_dir)
    state = np.ones(len(obs), np.float32)
    output, state_outs = session.run(None, {"obs": obs, "state_ins": state})
    assert np.abs(output - reference(run_dir, obs)[2]).max() <= 1e-5
    assert np.array_equal(state_outs, state)
    assert SkillPolicy.load(tmp_path / "skill_2.onnx")(obs).shape == (len(obs), 2)


def test_a_failed_parity_check_writes_nothing_and_exits_1(
    run_cli: Run, run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = parity.torch_reference
    monkeypatch.setattr(parity, "torch_reference", lambda run, obs: real(run, obs) + 3e-3)
    out = tmp_path / "never"
    code, _, err = run_cli("export", "--run", str(run_dir), "--format", "onnx", "--out", str(out))
    assert code == 1
    assert "parity check failed" in err and "0.003" in err and "nothing was written" in err
    assert "on dataset observations" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_exports_the_latest_run_by_default(
    run_cli: Run, run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli("export", "--format", "onnx")
    assert code == 2 and "no completed run under runs/" in err
    shutil.copytree(run_dir, tmp_path / "runs" / "older")
    shutil.copytree(run_dir, tmp_path / "runs" / "newer")
    for age, name in ((100, "older"), (10, "newer")):  # copytree keeps mtimes: set them
        summary = tmp_path / "runs" / name / "summary.json"
        os.utime(summary, (time.time() - age, time.time() - age))
    code, out, err = run_cli("export", "--format", "onnx")
    assert code == 0, err
    assert (tmp_path / "runs" / "newer" / "onnx" / "manifest.json").is_file()
    assert not (tmp_path / "runs" / "older" / "onnx").exists()
    assert "skill_2.onnx" in out and "parity" in out


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--format", "tflite"], "unknown export format 'tflite'"),
        (["--format", "onnx", "--opset", "5"], "--opset 5"),
        (["--format", "onnx", "--bundle", "--flavor", "godot"], "--bundle adds a 'skill' input"),
        (["--format", "onnx", "--bundle", "--opset", "10"], "--opset 11 or higher"),
    ],
)
def test_bad_export_options_are_one_line_errors(
    run_cli: Run, run_dir: Path, tmp_path: Path, args: list[str], expected: str
) -> None:
    code, _, err = run_cli("export", "--run", str(run_dir), "--out", str(tmp_path / "o"), *args)
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_game_data_run_has_an_empty_env(run_dir: Path) -> None:
    from npcskills.exporters.onnx import build_model

    run = load_completed(run_dir)
    run = dataclasses.replace(run, policies=dataclasses.replace(run.policies, env=None,
                                                                env_id=None))
    meta = build_model(run, 0, "native", 13).metadata
    assert (meta["env.name"], meta["env.id"], meta["env.version"]) == ("", "", "")


@pytest.mark.parametrize("opset", [9, 11, 15, 17, 21])
def test_other_opsets_build_and_check(run_dir: Path, opset: int) -> None:
    from npcskills.exporters.onnx import build_model, check_parity, parity_observations

    run = load_completed(run_dir)
    built = build_model(run, None if opset >= 11 else 0, "native", opset)
    onnx.checker.check_model(onnx.load_from_string(built.data), full_check=True)
    figures = check_parity(run, built, "native", parity_observations(run))
    assert figures["dataset"].max_abs_diff <= 1e-5 and figures["in_range"].max_abs_diff <= 1e-5


def test_bounds_other_than_unit_are_scaled_inside_the_graph(run_dir: Path) -> None:
    from npcskills.exporters.onnx import build_model, check_parity, parity_observations

    run = load_completed(run_dir)
    run = dataclasses.replace(run, policies=dataclasses.replace(
        run.policies, action_low=np.array([-2.0, 0.0], np.float32),
        action_high=np.array([3.0, 10.0], np.float32)))
    built = build_model(run, 1, "native", 13)
    weights = {t.name for t in onnx.load_from_string(built.data).graph.initializer}
    assert "action_half_range" in weights
    figures = check_parity(run, built, "native", parity_observations(run))
    # 1e-5 of the largest half range (5) and 1e-6 of the largest output (10)
    assert figures["dataset"].tolerance == pytest.approx(5e-5 + 1e-5)
    assert figures["dataset"].passed and figures["in_range"].passed
    session = ort.InferenceSession(built.data, providers=CPU)
    actions = session.run(["action"], {"obs": dataset_obs(run_dir)})[0]
    assert (actions >= [-2.0, 0.0]).all() and (actions <= [3.0, 10.0]).all()
    assert json.loads(built.metadata["action.high"]) == [3.0, 10.0]


def test_bundle_rows_of_one_skill_only(native: Path, run_dir: Path) -> None:
    obs = dataset_obs(run_dir, 50)
    bundle = SkillPolicy.load(native / "bundle.onnx")
    alone = SkillPolicy.load(native / "skill_2.onnx")(obs)
    assert np.array_equal(bundle(obs, np.full(50, 2)), alone)  # the other skills get no rows
    assert bundle(obs[:0], np.zeros(0, np.int64)).shape == (0, 2)


def test_bundle_rows_with_an_invalid_skill_get_nan(native: Path) -> None:
    session = ort.InferenceSession(str(native / "bundle.onnx"), providers=CPU)
    obs = np.zeros((4, 6), np.float32)
    actions = session.run(["action"], {"obs": obs, "skill": np.array([0, 1, 7, -1])})[0]
    assert actions.shape == (4, 2)
    assert np.isfinite(actions[:2]).all() and np.isnan(actions[2:]).all()


# -- the parity gate -------------------------------------------------------------------------
def test_the_in_range_rows_span_the_data_box_and_its_margin(run_dir: Path) -> None:
    run = load_completed(run_dir)
    sets = parity.parity_observations(run)
    assert list(sets) == list(parity.SETS)
    lo, hi = run.policies.data_low.astype(np.float64), run.policies.data_high.astype(np.float64)
    margin = parity.IN_RANGE_MARGIN * (hi - lo)
    rows = sets["in_range"].astype(np.float64)  # (N, 6)
    assert (rows >= lo - margin - 1e-6).all() and (rows <= hi + margin + 1e-6).all()
    assert (rows < lo).any(axis=0).all() and (rows > hi).any(axis=0).all()  # the margin is used
    assert np.abs(sets["far_out"]).max(axis=1)[3:].min() >= 1e3  # after zeros, mean +- 10 std


def _std_off(g: Any, run: CompletedRun, obs: str) -> str:
    """A normalisation 0.1% off: obs_std * 1.001."""
    x = g.op("Sub", [obs, g.const("obs_mean", run.policies.input_mean)], "obs_centred")
    return g.op("Div", [x, g.const("obs_std", run.policies.input_std * 1.001)], "obs_normalised")


def _no_tanh(g: Any, run: CompletedRun, contract: Any, mean: str) -> str:
    return g.op("Identity", [mean], contract.action_output)  # the tanh dropped


def _clipped_to_the_data(g: Any, run: CompletedRun, obs: str) -> str:
    """Each input column clipped to the data's range first: wrong only outside the data."""
    low = g.op("Max", [obs, g.const("data_low", run.policies.data_low)], "above_low")
    clipped = g.op("Min", [low, g.const("data_high", run.policies.data_high)], "clipped")
    return _normalise(g, run, clipped)


@pytest.mark.parametrize("bug, patched, caught_on", [
    ("_normalise", _std_off, "dataset"),
    ("_action", _no_tanh, "dataset"),
    ("_normalise", _clipped_to_the_data, "in-range"),
], ids=["normalisation 0.1% off", "tanh dropped", "inputs clipped to the data"])
def test_a_broken_graph_is_refused(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, bug: str,
    patched: Callable[..., str], caught_on: str,
) -> None:
    import npcskills.exporters.onnx as backend

    monkeypatch.setattr(backend, bug, patched)
    with pytest.raises(parity.ParityError, match=f"on {caught_on} observations") as caught:
        export(run_dir, tmp_path / "never")
    assert "nothing was written" in str(caught.value)
    assert not (tmp_path / "never").exists()


def test_a_far_out_only_difference_is_reported_and_refused_only_when_strict(
    run_cli: Run, run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = parity.torch_reference

    def off_far_out(run: CompletedRun, obs: np.ndarray) -> np.ndarray:
        far = (np.abs(obs).max(axis=1) >= 1e3)[None, :, None]  # (1, B, 1)
        return real(run, obs) + np.where(far, 3e-3, 0.0).astype(np.float32)

    monkeypatch.setattr(parity, "torch_reference", off_far_out)
    out = tmp_path / "export"
    code, printed, err = run_cli("export", "--run", str(run_dir), "--format", "onnx",
                                 "--out", str(out))
    assert code == 0, err
    assert "far out 0.003 over it on skill_0.onnx, skill_1.onnx, skill_2.onnx" in printed
    assert "--strict-parity refuses" in printed
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["parity"]["strict"] is False
    for entry in manifest["files"]:
        far_out = entry["parity"]["far_out"]
        assert far_out["pass"] is False and far_out["gates"] is False
        assert far_out["max_abs_diff"] == pytest.approx(3e-3, abs=1e-5)
        assert entry["parity"]["dataset"]["pass"] and entry["parity"]["in_range"]["pass"]
    strict = tmp_path / "strict"
    code, _, err = run_cli("export", "--run", str(run_dir), "--format", "onnx", "--out",
                           str(strict), "--strict-parity")
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "0.003 > 1.1e-05 on far-out observations" in err and "(--strict-parity)" in err
    assert not strict.exists()


def test_the_manifest_has_every_sets_figures(run_dir: Path, native: Path) -> None:
    manifest = json.loads((native / "manifest.json").read_text())
    run = load_completed(run_dir)
    sets = parity.parity_observations(run)
    assert manifest["parity"]["observations"] == {k: len(v) for k, v in sets.items()}
    assert manifest["parity"]["tolerance"] == pytest.approx(1.1e-5)  # bounds [-1, 1]
    assert manifest["parity"]["in_range_margin"] == parity.IN_RANGE_MARGIN
    for entry in manifest["files"]:
        figures = entry["parity"]
        assert set(figures) == set(parity.SETS)
        for kind, figure in figures.items():
            assert figure["tolerance"] == manifest["parity"]["tolerance"]
            assert figure["gates"] is (kind != "far_out")
            assert figure["pass"] is (figure["max_abs_diff"] <= figure["tolerance"])
        assert figures["dataset"]["pass"] and figures["in_range"]["pass"]
    # the dataset figure is what the asset gives on the saved rows, recomputed here
    rows = sets["dataset"]
    got = SkillPolicy.load(native / "skill_1.onnx")(rows)
    independent = float(np.abs(got - reference(run_dir, rows)[1]).max())
    skill_1 = next(e for e in manifest["files"] if e["file"] == "skill_1.onnx")
    assert independent == pytest.approx(skill_1["parity"]["dataset"]["max_abs_diff"], abs=1e-6)
