"""Datasets and expert traces: round trips, and one clear error for each kind of bad file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from npcskills.data.collect import collect, dataset_to_traces
from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces
from npcskills.errors import UserError


def _arrays(dataset: OfflineDataset) -> dict[str, Any]:
    return {
        "observations": dataset.observations.copy(),
        "actions": dataset.actions.copy(),
        "next_observations": dataset.next_observations.copy(),
        "terminals": dataset.terminals.copy(),
        "timeouts": dataset.timeouts.copy(),
        "episode_ids": dataset.episode_ids.copy(),
    }


def _save_raw(path: Path, arrays: dict[str, Any], metadata: Any) -> Path:
    meta = metadata if isinstance(metadata, str) else json.dumps(metadata)
    np.savez(path, metadata=np.array(meta), **arrays)
    return path


def test_dataset_round_trip_loads_without_pickle(
    runner_dataset: OfflineDataset, tmp_path: Path
) -> None:
    path = tmp_path / "d.npz"
    runner_dataset.save(path)
    with np.load(path, allow_pickle=False) as raw:  # plain numpy, no pickle: D4RL keys
        assert {
            "observations",
            "actions",
            "next_observations",
            "terminals",
            "timeouts",
            "metadata",
        } <= set(raw.files)
        meta = json.loads(str(raw["metadata"]))
    for key in (
        "env",
        "observation_names",
        "action_names",
        "action_low",
        "action_high",
        "control_dt",
        "behaviour",
        "seed",
    ):
        assert key in meta
    loaded = OfflineDataset.load(path)
    for key, value in _arrays(runner_dataset).items():
        np.testing.assert_array_equal(getattr(loaded, key), value)
    assert loaded.metadata == runner_dataset.metadata
    assert loaded.num_episodes == 12
    np.testing.assert_array_equal(
        loaded.initial_observations, runner_dataset.observations[loaded.episode_starts]
    )


def test_mixed_dataset_holds_a_small_unlabeled_share_of_expert_episodes(
    runner_dataset: OfflineDataset,
) -> None:
    labels = runner_dataset.metadata.extra["episode_behaviours"]
    assert len(labels) == 12
    assert 1 <= labels.count("expert") <= 2
    assert labels.count("random") >= 2
    assert len(set(labels) - {"expert", "random"}) >= 3  # several styles


def test_a_game_log_without_a_character_loads(
    runner_dataset: OfflineDataset, tmp_path: Path
) -> None:
    meta = runner_dataset.metadata.to_json() | {
        "env": None,
        "observation_names": ["a", "b", "c", "d", "e", "f"],
        "behaviour": "players",
        "seed": None,
    }
    arrays = _arrays(runner_dataset)
    del arrays["episode_ids"]  # episodes come from terminals/timeouts then
    loaded = OfflineDataset.load(_save_raw(tmp_path / "game.npz", arrays, meta))
    assert loaded.metadata.env is None and loaded.num_episodes == 12
    np.testing.assert_array_equal(loaded.episode_ids, runner_dataset.episode_ids)


def _bad(runner_dataset: OfflineDataset, tmp_path: Path, change: Any) -> str:
    arrays, meta = _arrays(runner_dataset), runner_dataset.metadata.to_json()
    result = change(arrays, meta)
    path = _save_raw(tmp_path / "bad.npz", arrays, result if isinstance(result, str) else meta)
    with pytest.raises(UserError) as err:
        OfflineDataset.load(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message
    return message


@pytest.mark.parametrize(
    "change, expected",
    [
        (lambda a, m: a["observations"].__setitem__((5, 2), np.nan), "row 5 column 'vx'"),
        (lambda a, m: a.pop("actions"), "missing key 'actions'"),
        (lambda a, m: a.__setitem__("actions", a["actions"][:-1]), "field 'actions' has"),
        (lambda a, m: a.__setitem__("observations", a["observations"][:, :4]), "4 columns"),
        (lambda a, m: a.__setitem__("terminals", np.full(len(a["terminals"]), 2)), "terminals"),
        (lambda a, m: a["actions"].__setitem__((7, 1), 3.0), "row 7 column 'force_y'"),
        (lambda a, m: m.pop("control_dt"), "metadata is missing 'control_dt'"),
        (
            lambda a, m: m.__setitem__("observation_names", ["x", "y", "vx", "vy", "gdx", "gdy"]),
            "'gdx' is not a runner feature",
        ),
        (lambda a, m: m.__setitem__("env", "dragon"), "'dragon' is not a character"),
        (lambda a, m: m.__setitem__("action_low", [1.0, 1.0]), "below action_high"),
        (lambda a, m: "{not json", "not valid JSON"),
        (lambda a, m: a["episode_ids"].__setitem__(slice(-3, None), 0), "episode 0 resumes"),
        (lambda a, m: a["terminals"].__setitem__(5, True), "row 5 ends an episode"),
        (
            lambda a, m: a["next_observations"].__setitem__((10, 0), 1e3),
            "row 10: next_observations",
        ),
        (lambda a, m: [a.__setitem__(k, v[:0]) for k, v in list(a.items())], "empty"),
    ],
)
def test_bad_dataset_gives_one_line_naming_the_field(
    runner_dataset: OfflineDataset, tmp_path: Path, change: Any, expected: str
) -> None:
    assert expected in _bad(runner_dataset, tmp_path, change)


def test_pickled_or_broken_files_are_refused(tmp_path: Path) -> None:
    pickled = tmp_path / "p.npz"
    np.savez(pickled, observations=np.array([{"a": 1}], dtype=object), metadata=np.array("{}"))
    with pytest.raises(UserError, match="without pickle"):
        OfflineDataset.load(pickled)
    broken = tmp_path / "b.npz"
    broken.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(UserError, match="not an .npz file|not a readable .npz"):
        OfflineDataset.load(broken)
    with pytest.raises(UserError, match="no such file"):
        OfflineDataset.load(tmp_path / "missing.npz")


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_traces_round_trip_exactly(
    runner_dataset: OfflineDataset, tmp_path: Path, suffix: str
) -> None:
    traces = dataset_to_traces(runner_dataset)
    # every episode's states plus its last state: one more state than transitions per episode
    assert len(traces.observations) == runner_dataset.size + runner_dataset.num_episodes
    path = tmp_path / f"t{suffix}"
    traces.save(path)
    loaded = ExpertTraces.load(path)
    np.testing.assert_array_equal(loaded.observations, traces.observations)
    np.testing.assert_array_equal(loaded.episode_ids, traces.episode_ids)
    assert loaded.feature_names == traces.feature_names
    assert loaded.num_episodes == 12


def test_traces_keep_the_last_state_of_each_episode() -> None:
    dataset, _ = collect("runner", "expert", episodes=2, seed=0, progress=False)
    traces = dataset_to_traces(dataset)
    for ep in (0, 1):
        rows = dataset.episode_ids == ep
        states = traces.observations[traces.episode_ids == ep]
        np.testing.assert_array_equal(states[:-1], dataset.observations[rows])
        np.testing.assert_array_equal(states[-1], dataset.next_observations[rows][-1])


def test_csv_with_only_some_features_and_no_episode_column(tmp_path: Path) -> None:
    path = tmp_path / "positions.csv"
    path.write_text("x,y\n1.0,2.0\n1.5,2.5\n2.0,3.0\n")
    traces = ExpertTraces.load(path)
    assert traces.feature_names == ("x", "y") and traces.num_episodes == 1
    traces.check_features(("x", "y", "vx"), str(path), "runner")
    with pytest.raises(UserError, match="'y' is not a feature of walker"):
        traces.check_features(("x", "vx"), str(path), "walker")


@pytest.mark.parametrize(
    "text, expected",
    [
        ("", "empty file"),
        ("x,y\n", "no states"),
        ("x,y\n1,2\n3\n", "line 3 has 1 cells"),
        ("x,y\n1,2\n3,abc\n", "line 3: 'abc' is not a number"),
        ("x,y\n1,2\n3,nan\n", "line 3 column 'y' is nan"),
        ("x,x\n1,2\n", "'x' more than once"),
        ("episode,x\n0,1\n1,2\n0,3\n", "episode 0 resumes"),
    ],
)
def test_bad_csv_traces(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "t.csv"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        ExpertTraces.load(path)
    assert expected in str(err.value) and str(path) in str(err.value)


def test_npz_traces_naming_a_character_must_use_its_features(tmp_path: Path) -> None:
    path = tmp_path / "t.npz"
    np.savez(
        path,
        observations=np.zeros((3, 1), np.float32),
        episode_ids=np.zeros(3, np.int64),
        metadata=np.array(json.dumps({"env": "runner", "observation_names": ["speed"]})),
    )
    with pytest.raises(UserError, match="'speed' is not a feature of runner"):
        ExpertTraces.load(path)
    with pytest.raises(UserError, match="must be .npz or .csv"):
        ExpertTraces.load(tmp_path / "t.parquet")
