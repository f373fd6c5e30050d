"""A Minari dataset as ``data.dataset``: written by minari's own DataCollector (a tiny env,
a few short episodes, in tmp_path), read back by OfflineDataset.load through the checks
every dataset form gets, and its bad forms refused in one line.

These tests need the [minari] extra, which the README's test install and .ci/run include:
under CI (CI=true) a missing minari fails them instead of skipping.
"""

from __future__ import annotations

import json
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

try:
    import minari
except ImportError:
    if os.environ.get("CI") == "true":
        raise
    pytest.skip('minari missing: pip install -e ".[test,minari]"', allow_module_level=True)

from npcskills.data.dataset import OfflineDataset
from npcskills.data.minarifolder import SIDECAR, minari_data_dir
from npcskills.data.npyfolder import dataset_sha256
from npcskills.errors import UserError

NAMES = {"observation_names": ["x", "v"], "action_names": ["push"], "control_dt": 0.1}


class Tiny(gym.Env[np.ndarray, np.ndarray]):
    """A point on a line pushed in [-0.5, 0.5]; a terminal state above a speed of 0.12."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-0.5, 0.5, (1,), np.float32)

    def __init__(self, nan_at: tuple[int, int] | None = None) -> None:
        self.nan_at = nan_at  # (episode, step): that observation is NaN
        self.episode = -1

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        self.state = self.np_random.uniform(-0.05, 0.05, 2)
        return self.state.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        x, v = self.state
        v = v + 0.1 * float(action[0])
        self.state = np.array([x + 0.1 * v + 0.05, v])
        self.t += 1
        obs = self.state.copy()
        if self.nan_at == (self.episode, self.t):
            obs[1] = np.nan
        return obs, 0.0, bool(self.state[1] > 0.12), False, {}


def collect(root: Path, monkeypatch: pytest.MonkeyPatch, nan_at: tuple[int, int] | None = None,
            sidecar: dict[str, Any] | None = NAMES) -> tuple[Path, list[dict[str, np.ndarray]]]:
    """Four episodes (time limit 4 steps; one pushed into its terminal state, one cut short
    by a reset) through minari.DataCollector into ``root``; also what was played."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    env = minari.DataCollector(gym.wrappers.TimeLimit(Tiny(nan_at), max_episode_steps=4))
    played = []
    rng = np.random.default_rng(0)
    for episode, limit in enumerate((4, 4, 2, 4)):
        obs, _ = env.reset(seed=episode)
        rows: dict[str, list[Any]] = {"obs": [obs], "act": [], "term": [], "trunc": []}
        for _ in range(limit):
            push = 0.5 if episode == 1 else float(rng.uniform(-0.5, 0.5))
            action = np.array([push], np.float32)
            obs, _, term, trunc, _ = env.step(action)
            rows["obs"].append(obs)
            rows["act"].append(action)
            rows["term"].append(term)
            rows["trunc"].append(trunc)
            if term or trunc:
                break
        played.append({k: np.array(v) for k, v in rows.items()})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no eval env, no env spec: minari says so
        env.create_dataset("tiny/players-v0", algorithm_name="scripted")
    env.close()
    folder = root / "tiny" / "players-v0"
    if sidecar is not None:
        (folder / SIDECAR).write_text(json.dumps(sidecar))
    return folder, played


def test_a_minari_dataset_reads_back_as_collected(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    folder, played = collect(tmp_path, monkeypatch)
    data = OfflineDataset.load(folder)
    assert data.num_episodes == 4
    lengths = [len(ep["act"]) for ep in played]
    assert lengths[0] == lengths[3] == 4 and lengths[1] < 4 and lengths[2] == 2
    np.testing.assert_array_equal(data.episode_ids, np.repeat(np.arange(4), lengths))
    for i, ep in enumerate(played):
        rows = data.episode_ids == i
        np.testing.assert_allclose(data.observations[rows], ep["obs"][:-1], rtol=1e-6)
        np.testing.assert_allclose(data.next_observations[rows], ep["obs"][1:], rtol=1e-6)
        np.testing.assert_array_equal(data.actions[rows], ep["act"])
    # episode 1 is pushed past the speed (terminal); 0 and 3 hit the time limit;
    # 2 was cut by a reset, which minari marks as truncated
    assert data.terminals.tolist() == [a for ep in played for a in ep["term"]]
    assert played[1]["term"][-1] and data.terminals.sum() == 1
    assert data.timeouts[data.episode_starts[1:] - 1].tolist() == [True, False, True]
    assert data.timeouts[-1]
    meta = data.metadata
    assert meta.observation_names == ("x", "v") and meta.action_names == ("push",)
    assert meta.action_low == (-0.5,) and meta.action_high == (0.5,)
    assert meta.control_dt == 0.1 and meta.env is None and meta.behaviour == "scripted"
    assert meta.extra["minari_dataset_id"] == "tiny/players-v0"
    # its data/ folder is the same dataset
    again = OfflineDataset.load(minari_data_dir(folder))  # type: ignore[arg-type]
    np.testing.assert_array_equal(again.observations, data.observations)


def test_names_in_the_datasets_own_metadata_need_no_sidecar(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder, _ = collect(tmp_path, monkeypatch, sidecar=None)
    dataset = minari.MinariDataset(folder / "data")
    dataset.storage.update_metadata({**NAMES, "observation_names": ["pos", "vel"]})
    assert OfflineDataset.load(folder).metadata.observation_names == ("pos", "vel")


def test_missing_names_are_one_line_naming_the_sidecar(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder, _ = collect(tmp_path, monkeypatch, sidecar={"action_names": ["push"],
                                                        "control_dt": 0.1})
    with pytest.raises(UserError) as exc:
        OfflineDataset.load(folder)
    message = str(exc.value)
    assert "\n" not in message and "'observation_names'" in message
    assert str(folder / SIDECAR) in message


def test_a_nan_names_the_episode_and_step(tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # minari warns that NaN is outside the space
        folder, _ = collect(tmp_path, monkeypatch, nan_at=(3, 2))
    with pytest.raises(UserError) as exc:
        OfflineDataset.load(folder)
    assert str(exc.value) == (f"{folder / 'data'}: episode 3 step 2: field 'observations' "
                              "column 'v' is nan")


def test_the_datasets_checks_run_on_it(tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    folder, _ = collect(tmp_path, monkeypatch, sidecar={**NAMES, "action_names": ["a", "b"]})
    with pytest.raises(UserError, match="episode 0: field 'actions' has shape"):
        OfflineDataset.load(folder)
    (folder / SIDECAR).write_text(json.dumps({**NAMES, "control_dt": -1}))
    with pytest.raises(UserError, match="control_dt"):
        OfflineDataset.load(folder)
    (folder / SIDECAR).write_text(json.dumps({**NAMES, "colour": "red"}))
    with pytest.raises(UserError, match="unknown field 'colour'"):
        OfflineDataset.load(folder)


def test_a_dataset_that_would_build_its_env_is_refused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder, _ = collect(tmp_path, monkeypatch)
    meta_path = folder / "data" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    del meta["action_space"]
    meta["env_spec"] = json.dumps({"id": "Evil-v0", "entry_point": "os:system"})
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(UserError, match="field 'action_space' is missing; without it minari"):
        OfflineDataset.load(folder)


def test_without_the_extra_a_minari_folder_is_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder, _ = collect(tmp_path, monkeypatch)
    monkeypatch.setitem(sys.modules, "minari.dataset.minari_storage", None)
    with pytest.raises(UserError) as exc:
        OfflineDataset.load(folder)
    assert "[minari] extra" in str(exc.value) and "\n" not in str(exc.value)


def test_the_hash_covers_the_episodes_and_the_sidecar(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder, _ = collect(tmp_path, monkeypatch)
    first = dataset_sha256(folder)
    assert dataset_sha256(folder / "data") == first
    (folder / SIDECAR).write_text(json.dumps({**NAMES, "control_dt": 0.2}))
    assert dataset_sha256(folder) != first
