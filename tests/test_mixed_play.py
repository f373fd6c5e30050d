"""The warning when a skill clones episodes of two kinds of play (npcskills/train/mixed_play.py;
docs/training.md, "Skills that clone two kinds of play")."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from npcskills.data.collect import dataset_to_traces
from npcskills.data.dataset import OfflineDataset
from npcskills.train.lifecycle import train
from npcskills.train.mixed_play import mixed_play, splits
from npcskills.train.two_groups import (
    MIXED_APART,
    MIXED_APART_ROWS,
    MIXED_SHARE,
    Descriptors,
    Split,
)


def described(offsets: list[np.ndarray], spreads: list[float], steps: int = 60,
              seed: int = 0) -> Descriptors:
    """Episodes of ``steps`` rows, episode e's rows offsets[e] + spreads[e] * noise, and
    their descriptors as ``two_groups.episode_descriptors`` defines them (each episode's
    mean and spread of every column, standardised between episodes and in the rows' sd)."""
    rng = np.random.default_rng(seed)
    rows = [o + s * rng.standard_normal((steps, len(o))) for o, s in zip(offsets, spreads)]
    raw = torch.tensor(np.array([np.r_[r.mean(axis=0), r.std(axis=0)] for r in rows]))
    row_sd = torch.tensor(np.concatenate(rows).std(axis=0))
    return Descriptors(by_episodes=(raw - raw.mean(dim=0)) / (raw.std(dim=0) + 1e-8),
                       by_rows=raw / torch.cat([row_sd, row_sd]),
                       offsets=torch.zeros(len(rows), 1, dtype=torch.float64))


def test_a_skill_whose_weight_spans_two_kinds_of_play_is_warned_about() -> None:
    """Ten episodes of play A (offset +1), ten of B (-1), ten of C (0, three times the
    spread) for variety; weights on A and B alike: warned; on A alone, or 90/10: not."""
    width = 4
    offsets = [np.full(width, 1.0)] * 10 + [np.full(width, -1.0)] * 10 + [np.zeros(width)] * 10
    descriptors = described(offsets, [1.0] * 20 + [3.0] * 10)
    mass = torch.zeros(3, 30, dtype=torch.float64)
    mass[0, :20] = 1 / 20  # A and B
    mass[1, :10] = 1 / 10  # A only
    mass[2, :10], mass[2, 10:20] = 0.9 / 10, 0.1 / 10  # 10% on B
    both, alone, light = splits(mass, None, descriptors)
    assert both is not None and both.mixed
    assert both.share == pytest.approx(0.5) and both.apart > 2 * MIXED_APART
    assert sorted((both.heaviest[0] < 10, both.heaviest[1] < 10)) == [False, True]
    assert alone is not None and not alone.mixed and alone.apart_rows < MIXED_APART_ROWS
    assert light is not None and not light.mixed and light.share < MIXED_SHARE
    assert light.apart > MIXED_APART  # apart enough, too little weight on the other side
    mask = torch.zeros(3, 30, dtype=torch.bool)
    mask[0, :10] = True  # a focus that keeps A alone: judged on what it keeps
    assert not splits(mass, mask, descriptors)[0].mixed  # type: ignore[union-attr]


def test_one_players_episodes_are_not_two_kinds_of_play_however_the_data_is_scaled() -> None:
    """Data of one player only, whose episodes differ by a shade (a common offset of 0.06
    row standard deviations at most): standardised between those episodes, a split of them
    lies far apart; the rows' unit keeps it silent (the floor it exists for)."""
    rng = np.random.default_rng(2)
    shade = rng.uniform(-0.06, 0.06, 20)
    found = splits(torch.full((1, 20), 1 / 20, dtype=torch.float64), None,
                   described([np.full(5, u) for u in shade], [1.0] * 20, steps=1000))[0]
    assert found is not None and found.share >= MIXED_SHARE and found.apart >= MIXED_APART
    assert found.apart_rows < MIXED_APART_ROWS and not found.mixed


def test_the_line_names_the_figures_the_episodes_and_what_to_try() -> None:
    ids = np.array([100, 101, 102, 103])
    mixed = Split(share=0.32, apart=0.9, apart_rows=0.22, heaviest=(3, 1))
    calm = Split(share=0.45, apart=0.4, apart_rows=0.05, heaviest=(0, 2))
    lines = mixed_play([calm, None, mixed], ids)
    assert len(lines) == 1 and lines[0].startswith("skill 2 clones episodes of two kinds of play")
    assert "32% of its weight lies on episodes 0.90 standard deviations between episodes " \
        "(0.22 of the rows')" in lines[0]
    assert "the heaviest episodes 103 and 101" in lines[0]
    assert "richer features.expert" in lines[0] and "\n" not in lines[0]


@pytest.fixture(scope="module")
def players(tmp_path_factory: pytest.TempPathFactory, runner_dataset: OfflineDataset,
            tiny_config: Callable[..., dict[str, Any]]) -> Path:
    """The runner's players (arcs of four kinds, random play and the expert) with their
    own states as the traces: every kind of play is expert-like, so SMODICE's weights
    spread over all of them."""
    folder = tmp_path_factory.mktemp("mixed")
    runner_dataset.save(folder / "d.npz")
    dataset_to_traces(runner_dataset).save(folder / "t.npz")
    for algorithm in ("smodice", "bc"):
        (folder / f"{algorithm}.yaml").write_text(yaml.safe_dump(tiny_config(algorithm=algorithm)))
    return folder


def test_train_warns_when_a_skill_clones_several_players(
    players: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    result = train(players / "smodice.yaml", out=tmp_path / "run", quiet=True)
    lines, found = result.summary["mixed_play"], result.summary["cloned_play_split"]
    assert lines and len(found) == 2
    for line in lines:  # "skill Z clones ...": its figures are at or above every bound
        split = found[int(line.split()[1])]
        assert split["share"] >= MIXED_SHARE and split["apart"] >= MIXED_APART
        assert split["apart_rows"] >= MIXED_APART_ROWS
    log = (tmp_path / "run" / "train.log").read_text()
    assert all(f"WARNING {line}" in log for line in lines)
    assert lines[0] in capsys.readouterr().err


def test_behaviour_cloning_of_all_the_data_is_not_judged(players: Path, tmp_path: Path) -> None:
    result = train(players / "bc.yaml", out=tmp_path / "run", quiet=True)
    assert result.summary["cloned_play_split"] is None and result.summary["mixed_play"] == []
    assert "two kinds of play" not in (tmp_path / "run" / "train.log").read_text()
