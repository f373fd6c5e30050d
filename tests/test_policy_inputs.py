"""``policy_features`` and ``history``: what a policy reads, stacked the ML-Agents way.

The stacking order and the episode-start rule are checked against stacks written out by
hand; a tiny runner run that reads four of the six features, reordered, over three frames
is trained, exported and run through the runtime's controller, the evaluation's torch
policy and the rollout loop."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import onnx
import pytest
import torch
import yaml
from npcskills.exporters.onnx import export
from test_training import tiny, write_config

from npcskills import rundir
from npcskills.errors import UserError
from npcskills.runtime import SkillPolicy, SkillSet
from npcskills.stacking import (
    ObservationHistory,
    episode_steps,
    frame_rows,
    stack_offline,
    stacked_names,
)

Run = Callable[..., tuple[int, str, str]]
FEATURES = ["goal_dx", "goal_dy", "vx", "vy"]  # x and y left out; not the dataset's order
RUNNER = ("x", "y", "vx", "vy", "goal_dx", "goal_dy")
COLUMNS = [RUNNER.index(n) for n in FEATURES]
HISTORY = 3


@pytest.fixture(scope="module")
def stacked_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("stacked")
    config = write_config(root / "c.yaml", root / "cache", policy_features=FEATURES,
                          history=HISTORY)
    return train(config, out=root / "run", quiet=True).run_dir


@pytest.fixture(scope="module")
def stacked_export(stacked_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stacked_onnx")
    export(stacked_run, out, bundle=True)  # refuses (ParityError) unless parity holds
    return out


# -- the convention, by hand ----------------------------------------------------------------
def test_offline_stacks_are_oldest_first_and_zero_before_the_episode_start() -> None:
    obs = np.stack([np.arange(1, 6), 10 * np.arange(1, 6)], axis=1).astype(np.float32)
    # rows 0-2 are one episode, rows 3-4 the next: obs[i] = (i + 1, 10 (i + 1))
    steps = episode_steps(np.array([7, 7, 7, 9, 9]))
    assert steps.tolist() == [0, 1, 2, 0, 1]
    assert frame_rows(np.arange(5), steps, 3).tolist() == [
        [-1, -1, 0], [-1, 0, 1], [0, 1, 2], [-1, -1, 3], [-1, 3, 4]
    ]
    got = stack_offline(obs, np.array([1, 0]), np.array([1, 2, 3, 4]), steps, 3)
    want = [
        [0, 0, 10, 1, 20, 2],  # | t-2 (before the start) | t-1 = row 0 | t = row 1 |
        [10, 1, 20, 2, 30, 3],
        [0, 0, 0, 0, 40, 4],  # a new episode: nothing of the last one leaks in
        [0, 0, 40, 4, 50, 5],
    ]
    assert got.tolist() == want
    assert stacked_names(["a", "b"], 3) == ["a@t-2", "b@t-2", "a@t-1", "b@t-1", "a", "b"]


def test_online_history_matches_the_offline_stack_and_resets_to_zeros() -> None:
    history = ObservationHistory(npcs=2, history=3, frame_dim=1)
    assert history.push(np.array([[1.0], [5.0]], np.float32), None).tolist() == [
        [0, 0, 1], [0, 0, 5]
    ]
    assert history.push(np.array([[2.0]], np.float32), [0]).tolist() == [[0, 1, 2]]
    assert history.push(np.array([[3.0], [6.0]], np.float32), None).tolist() == [
        [1, 2, 3], [0, 5, 6]
    ]
    history.reset([1])
    assert history.push(np.array([[4.0], [7.0]], np.float32), [0, 1]).tolist() == [
        [2, 3, 4], [0, 0, 7]
    ]


# -- training -------------------------------------------------------------------------------
def _trainer(cache: Path, **changes: Any) -> Any:
    from npcskills.config.loading import config_from_dict
    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer

    config = config_from_dict(tiny(cache, **changes))
    data = prepare(config, [])
    return SkillTrainer(config, data), data


def test_training_gathers_the_stacked_rows_the_asset_will_see(tmp_path: Path) -> None:
    """Per minibatch, by index: each row's last 3 frames of the 4 features, and a frame
    before the episode's start is a zero observation normalised as the graph normalises it."""
    trainer, data = _trainer(tmp_path, policy_features=FEATURES, history=HISTORY)
    ds = data.dataset
    rows = torch.tensor([[0, 1, 2, int(ds.episode_starts[1]), ds.size - 1]])  # [1, 5]
    got = trainer.data.policy.of(rows)  # [1, 5, 12]
    raw = stack_offline(ds.observations, np.array(COLUMNS), rows[0].numpy(),
                        episode_steps(ds.episode_ids), HISTORY)
    mean = np.tile(data.obs_mean[COLUMNS], HISTORY)
    std = np.tile(data.obs_std[COLUMNS], HISTORY)
    assert got.shape == (1, 5, 12)
    assert trainer.state.networks.policies.body.net[0].weight.shape[1] == 12
    np.testing.assert_allclose(got[0].numpy(), (raw - mean) / std, rtol=0, atol=1e-6)
    assert np.all(raw[0, :8] == 0) and np.all(raw[3, :8] == 0)  # the first rows' zeros
    one, _ = _trainer(tmp_path, policy_features=FEATURES, history=1)  # the one-frame path
    np.testing.assert_array_equal(one.data.policy.of(rows)[0].numpy(), got[0, :, 8:].numpy())


def test_the_parity_pass_is_made_once_however_often_the_policies_are_saved(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Policy selection saves the policies before the run does: the parity sample (a pass
    over every row) is built once, and both saves hold the same sample."""
    from npcskills.train.summary import saved_policies

    trainer, data = _trainer(tmp_path, policy_features=FEATURES, history=HISTORY,
                             outer_iterations=0, policy_steps=0)
    calls: list[int] = []
    real = rundir.parity_sample

    def counted(*args: Any) -> Any:
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(rundir, "parity_sample", counted)
    out = trainer.outcome()
    first, second = saved_policies(trainer.config, data, out), saved_policies(
        trainer.config, data, out)
    assert len(calls) == 1
    np.testing.assert_array_equal(first.parity_observations, second.parity_observations)
    expected = real(data.dataset.observations, data.dataset.episode_ids,
                    data.policy_columns, HISTORY)
    for got, want in zip((first.parity_observations, first.data_low, first.data_high),
                         expected):
        np.testing.assert_array_equal(got, want)


def test_resume_mid_policy_phase_reproduces_the_weights(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    straight, _ = _trainer(tmp_path, policy_features=FEATURES, history=HISTORY)
    straight.run()
    first, _ = _trainer(tmp_path, policy_features=FEATURES, history=HISTORY)
    first.run(should_stop=lambda: first.progress().phase == "policy"
              and first.progress().step == 12)
    assert first.progress().phase == "policy" and first.progress().step == 12
    resumed, _ = _trainer(tmp_path, policy_features=FEATURES, history=HISTORY)
    resumed.load_state_dict(first.state_dict())
    resumed.run()
    after = resumed.outcome().policies.state_dict()
    for key, value in straight.outcome().policies.state_dict().items():
        assert torch.equal(value, after[key]), key


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"policy_features": []}, "'features.policy' must not be empty"),
        ({"policy_features": ["vx", "y", "vx"]}, "'features.policy' names 'vx' more than once"),
        ({"policy_features": ["vx", "speed"]}, "'features.policy': 'speed' is not a feature"),
        ({"history": 0}, "'features.history' must be in [1, 16]"),
        ({"history": 17}, "'features.history' must be in [1, 16]"),
        ({"history": "3"}, "'features.history' must be int"),
    ],
)
def test_bad_policy_inputs_are_one_line_exit_2(
    run_cli: Run, tmp_path: Path, change: dict[str, Any], expected: str
) -> None:
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(tiny(tmp_path / "cache", **change)))
    code, _, err = run_cli("train", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "r"),
                           "--quiet")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and expected in lines[0], err


# -- the asset ------------------------------------------------------------------------------
def test_the_asset_reads_the_policy_features_in_order(stacked_export: Path) -> None:
    policy = SkillPolicy.load(stacked_export / "skill_0.onnx")
    assert policy.frame_names == tuple(FEATURES) and policy.history == HISTORY
    assert policy.observation_names == tuple(stacked_names(FEATURES, HISTORY))
    assert policy.observation_names[-4:] == tuple(FEATURES)  # the current frame last
    assert policy.obs_dim == 12 and policy.metadata["obs.history"] == "3"
    assert policy.session.get_inputs()[0].shape[1] == 12
    std = json.loads(policy.metadata["obs.std"])
    assert std[:4] == std[4:8] == std[8:]  # every frame normalised alike
    manifest = json.loads((stacked_export / "manifest.json").read_text())
    assert all(f["parity"][kind]["max_abs_diff"] <= 1e-5 and f["parity"][kind]["pass"]
               for f in manifest["files"] for kind in ("dataset", "in_range"))


def test_export_parity_with_history_3(stacked_run: Path, stacked_export: Path) -> None:
    """The saved parity sample is of stacked inputs, episode starts among them; the asset
    and the evaluation's torch policy agree on it."""
    from npcskills.evaluate.evaluation import load_for_eval, skill_policy

    saved = rundir.load_completed(stacked_run).policies
    sample = saved.parity_observations  # (R, 12)
    assert sample.shape[1] == 12 and (sample[:, :8] == 0).all(axis=1).any()
    torch_skill = skill_policy(load_for_eval(stacked_run), 1)
    got = SkillPolicy.load(stacked_export / "skill_1.onnx")(sample)
    assert np.abs(got - torch_skill.act(sample)).max() <= 1e-5


def test_the_controller_gives_the_actions_of_the_stacked_vector_by_hand(
    stacked_export: Path,
) -> None:
    skills = SkillSet.load(stacked_export)
    policy = skills[2]
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(6, 2, 6)).astype(np.float32)  # 6 steps of 2 NPCs, full obs
    control = policy.controller(npcs=2, observation_names=RUNNER)
    bundle = skills.bundle
    assert bundle is not None
    mixed = bundle.controller(npcs=2, observation_names=RUNNER)
    seen: list[list[np.ndarray]] = [[], []]
    for t in range(6):
        if t == 4:  # NPC 1 starts a new episode
            control.reset([1])
            mixed.reset([1])
            seen[1] = []
        got = control(frames[t])
        for npc in range(2):
            seen[npc].append(frames[t, npc, COLUMNS])
        by_hand = np.stack([
            np.concatenate([np.zeros(4, np.float32)] * (HISTORY - len(s[-HISTORY:]))
                           + s[-HISTORY:]) for s in seen
        ])  # (2, 12): zeros, then the frames, oldest first
        np.testing.assert_array_equal(got, policy(by_hand))
        np.testing.assert_array_equal(mixed(frames[t], skills=np.array([2, 0])),
                                      bundle(by_hand, skills=np.array([2, 0])))
    with pytest.raises(UserError, match=r"NPC indices must be in 0\.\.1"):
        control(frames[0][:1], npcs=[2])
    with pytest.raises(UserError, match="2 observations for 1 NPCs"):
        control(frames[0], npcs=[0])
    with pytest.raises(UserError, match="have no vy"):
        policy.controller(observation_names=("x", "y", "vx", "goal_dx", "goal_dy"))


def test_older_assets_without_history_keys_read_as_one_frame(
    stacked_export: Path, tmp_path: Path
) -> None:
    from test_runtime import set_prop

    folder = tmp_path / "old"
    folder.mkdir()
    path = folder / "skill_0.onnx"
    path.write_bytes((stacked_export / "skill_0.onnx").read_bytes())
    model = onnx.load(path)
    for key in ("obs.history", "obs.frame_names"):
        set_prop(key, None)(model)
    onnx.save(model, path)
    old = SkillPolicy.load(path)
    assert old.history == 1 and old.frame_names == old.observation_names
    assert old.obs_dim == 12  # a 12-feature single frame, as an older reader would take it


def test_policies_record_their_inputs(stacked_run: Path, tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(stacked_run, run)
    payload = torch.load(run / rundir.POLICIES, weights_only=True)
    assert payload["policy_features"] == FEATURES and payload["history"] == HISTORY
    del payload["policy_features"], payload["history"]  # read as every feature, one frame
    torch.save(payload, run / rundir.POLICIES)
    with pytest.raises(UserError, match="has shape"):
        rundir.load_completed(run)  # 12-wide inputs are not 1 frame of 6: one line says so


# -- rollouts -------------------------------------------------------------------------------
def _perturbed_make(column: int, shift: float) -> Callable[..., gym.Env]:  # type: ignore[type-arg]
    from npcskills import envs

    make = envs.make

    def perturbed(name: str, **kwargs: Any) -> gym.Env:  # type: ignore[type-arg]
        env = make(name, **kwargs)

        def shifted(obs: np.ndarray) -> np.ndarray:
            out = np.array(obs, dtype=np.float32)
            out[column] += shift
            return out

        return gym.wrappers.TransformObservation(env, shifted, env.observation_space)

    return perturbed


@pytest.mark.parametrize("source", ["torch", "onnx"])
def test_rollouts_feed_only_the_policy_features(
    source: str, stacked_run: Path, stacked_export: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A left-out feature (x) shifted by 3 m in every observation changes no action; a read
    one (vx) shifted as much does (so the check can fail)."""
    from npcskills import envs
    from npcskills.evaluate.evaluation import load_for_eval, skill_policy
    from npcskills.rollout import run_episodes

    if source == "torch":
        policy: Any = skill_policy(load_for_eval(stacked_run), 0)
    else:
        policy = SkillSet.load(stacked_export)[0]
    plain = run_episodes("runner", policy, 2, seed=5)
    actions = {}
    for name in ("x", "vx"):
        monkeypatch.setattr(envs, "make", _perturbed_make(RUNNER.index(name), 3.0))
        actions[name] = [e.actions for e in run_episodes("runner", policy, 2, seed=5)]
        monkeypatch.undo()
    for episode, shifted in zip(plain, actions["x"]):
        np.testing.assert_array_equal(episode.actions, shifted)
    assert any(not np.array_equal(e.actions[:5], s[:5]) for e, s in zip(plain, actions["vx"]))


def test_the_rollout_loop_stacks_what_the_env_returned(stacked_run: Path) -> None:
    """What the policy is fed at each step, recorded: the episode's own observations' policy
    columns, stacked by hand (zeros first), and only the episodes still running."""
    from npcskills.evaluate.evaluation import load_for_eval, skill_policy
    from npcskills.rollout import run_episodes
    from npcskills.runtime import SkillController

    skill = skill_policy(load_for_eval(stacked_run), 0)
    fed: list[np.ndarray] = []

    class Recording:
        def controller(self, npcs: int, observation_names: Any) -> SkillController:
            def act(x: np.ndarray) -> np.ndarray:
                fed.append(x.copy())
                return skill.act(x)

            return SkillController(act, FEATURES, HISTORY, npcs, observation_names)

    (episode,) = run_episodes("runner", Recording(), 1, seed=2)
    states = episode.observations[:, COLUMNS]  # (T + 1, 4)
    padded = np.concatenate([np.zeros((HISTORY - 1, 4), np.float32), states])
    for t, x in enumerate(fed):
        np.testing.assert_array_equal(x[0], padded[t : t + HISTORY].reshape(-1))
    assert len(fed) == len(episode.actions)


@pytest.mark.parametrize(("flavor", "says"), [
    ("mlagents", "Stacked Vectors = obs.history"), ("godot", "get_obs()"),
])
def test_engine_flavors_state_who_stacks(
    stacked_run: Path, tmp_path: Path, flavor: str, says: str
) -> None:
    export(stacked_run, tmp_path, flavor=flavor)
    model = onnx.load(tmp_path / "skill_0.onnx")
    props = {p.key: p.value for p in model.metadata_props}
    width = model.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    assert (props["obs.history"], width) == ("3", 12)
    assert "last 3 frames of 4 features, oldest first" in model.doc_string
    assert says in model.doc_string
