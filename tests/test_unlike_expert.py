"""The warning when a skill's policy clones play unlike the expert's (npcskills/train/summary.py,
``unlike_expert``; docs/training.md, "Skills that clone play unlike the expert's")."""

from __future__ import annotations

import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from npcskills.data.collect import dataset_to_traces
from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces
from npcskills.train.extraction import episode_mass
from npcskills.train.lifecycle import train
from npcskills.train.summary import (
    UNLIKE_EXPERT_SD,
    cloned_episode_means,
    column_passes,
    unlike_expert,
)


def test_cloned_means_weigh_each_kept_episode_by_its_mass_and_its_own_mean() -> None:
    # three episodes of 2, 3 and 1 rows; column 1 holds each episode's rows
    raw = np.array([[0, 1], [0, 3], [0, 10], [0, 10], [0, 40], [0, 7]], np.float32)
    episode = torch.tensor([0, 0, 1, 1, 1, 2])
    # skill 0: all its weight on episode 1's first row; skill 1: uniform rows
    weights = torch.log(torch.tensor([[1e-30, 1e-30, 1.0, 1e-30, 1e-30, 1e-30],
                                      [1.0] * 6]))
    out = types.SimpleNamespace(episode=episode, episode_mask=None,
                                episode_mass=episode_mass(weights, episode))
    eta = np.ones((2, 6))
    whole, totals = column_passes(eta, raw, episode.numpy(), np.array([1]))
    blocks = column_passes(eta, raw, episode.numpy(), np.array([1]), chunk=4)  # across episodes
    assert np.array_equal(totals, blocks[1]) and np.allclose(whole, blocks[0])
    assert totals[:, 0].tolist() == [4.0, 60.0, 7.0] and whole[0].tolist() == [0.0, 71 / 6]
    means = cloned_episode_means(out, totals)
    assert means[0, 0] == pytest.approx(20.0)  # episode 1's own mean, not its first row's 10
    assert means[1, 0] == pytest.approx((2 * 2 + 3 * 20 + 1 * 7) / 6)
    out.episode_mask = torch.tensor([[True, True, True], [True, False, True]])
    masked = cloned_episode_means(out, totals)
    assert masked[1, 0] == pytest.approx((2 * 2 + 1 * 7) / 3)  # episode 1 left out


def test_the_line_names_the_farthest_feature_and_what_to_try() -> None:
    traces, spread = {"vx": 1.0, "goal_dx": 3.0}, {"vx": 0.5, "goal_dx": 4.0}
    near = {"vx": 1.0 - 0.7 * UNLIKE_EXPERT_SD * 0.5, "goal_dx": 3.5}
    far = {"vx": 0.1, "goal_dx": 5.0}  # vx 1.8 sd away, goal_dx 0.5
    lines = unlike_expert([near, far], traces, spread, epsilon=1.0)
    assert len(lines) == 1 and lines[0].startswith("skill 1 clones play unlike the expert's")
    assert "vx averages 0.1 against the traces' 1, 1.80 standard deviations" in lines[0]
    assert "at epsilon 1, " in lines[0] and "richer features.expert" in lines[0]
    assert "\n" not in lines[0]
    assert unlike_expert([far], traces, {"vx": 10.0, "goal_dx": 10.0}, 1.0) == []


@pytest.fixture(scope="module")
def faster_than_anyone(tmp_path_factory: pytest.TempPathFactory, runner_dataset: OfflineDataset,
                       tiny_config: Callable[..., dict[str, Any]]) -> Path:
    """A case built to fail: the traces run 3 standard deviations faster than any of the
    offline data's play, so every skill clones play slower than the expert's."""
    folder = tmp_path_factory.mktemp("unlike")
    runner_dataset.save(folder / "d.npz")
    own = dataset_to_traces(runner_dataset)
    vx = own.feature_names.index("vx")
    fast = own.observations.copy()
    fast[:, vx] += 3 * float(runner_dataset.observations[:, vx].std())
    ExpertTraces.from_arrays(fast, own.feature_names, own.episode_ids).save(folder / "t.npz")
    (folder / "cfg.yaml").write_text(yaml.safe_dump(tiny_config()))
    return folder


def test_train_warns_when_every_skill_clones_slower_play(
    faster_than_anyone: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    result = train(faster_than_anyone / "cfg.yaml", out=tmp_path / "run", quiet=True)
    lines = result.summary["unlike_expert"]
    assert len(lines) == 2 and all("its episodes' vx averages" in line for line in lines)
    log = (tmp_path / "run" / "train.log").read_text()
    assert all(line in log for line in lines)
    assert lines[0] in capsys.readouterr().err
    cloned = result.summary["cloned_expert_feature_means"]
    assert all(c["vx"] < result.summary["expert_traces_means"]["vx"] for c in cloned)


def test_a_skill_that_clones_the_expert_like_play_is_not_warned_about(
    faster_than_anyone: Path, tmp_path: Path,
) -> None:
    """The same data and config with the data's own states as the traces: silent."""
    folder = tmp_path / "own"
    folder.mkdir()
    (folder / "d.npz").write_bytes((faster_than_anyone / "d.npz").read_bytes())
    dataset_to_traces(OfflineDataset.load(folder / "d.npz")).save(folder / "t.npz")
    (folder / "cfg.yaml").write_text((faster_than_anyone / "cfg.yaml").read_text())
    result = train(folder / "cfg.yaml", out=tmp_path / "run", quiet=True)
    assert result.summary["unlike_expert"] == []
    assert "clones play unlike" not in (tmp_path / "run" / "train.log").read_text()
