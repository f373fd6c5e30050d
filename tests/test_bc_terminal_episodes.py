"""``policy_skip_terminal_episodes``: behaviour cloning leaves the episodes that end in a
terminal out, and only those (docs/method.md, "Policy extraction").

On the tabular problem of test_dice_exact (files, ``prepare``, ``SkillTrainer``), the
``bc`` algorithm (uniform weights), so every row would count: the actions of the rows that
must be left out are rewritten, and the policies must come out bit-identical.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from test_dice_exact import _config, _tabular_files

from npcskills.config.loading import config_from_dict
from npcskills.errors import UserError
from npcskills.train.data import prepare
from npcskills.train.diagnostics import terminal_episode_rows
from npcskills.train.trainer import SkillTrainer


def _files(root: Path, flip: str | None = None) -> tuple[Path, Path]:
    """The tabular files (terminal state 4); with ``flip``, the actions of the rows of
    every episode that ends in a terminal (``"falling"``) or of the first episode that does
    not (``"kept"``) negated."""
    root.mkdir()
    dataset, traces, _ = _tabular_files(root, terminal_state=4, episodes=40)
    arrays = dict(np.load(dataset, allow_pickle=False))
    falling = terminal_episode_rows(arrays["episode_ids"], arrays["terminals"])
    assert 0 < falling.mean() < 1  # both kinds of episode
    if flip == "falling":
        rows = falling
    elif flip == "kept":
        first = arrays["episode_ids"][~falling][0]
        rows = arrays["episode_ids"] == first
    else:
        rows = np.zeros_like(falling)
    arrays["actions"] = np.where(rows[:, None], -arrays["actions"], arrays["actions"])
    np.savez(dataset, **arrays)
    return dataset, traces


def _policies(root: Path, flip: str | None, skip: bool) -> dict[str, torch.Tensor]:
    dataset, traces = _files(root, flip)
    torch.set_num_threads(1)
    config = config_from_dict(_config(
        dataset, traces, algorithm="bc", batch_size=64, discriminator_steps=5,
        expert_value_steps=5, policy_steps=30, policy_skip_terminal_episodes=skip,
    ))
    trainer = SkillTrainer(config, prepare(config, []))
    assert trainer.run()
    return {k: v.clone() for k, v in trainer.state.networks.policies.state_dict().items()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_bc_skips_exactly_the_episodes_that_end_in_a_terminal(tmp_path: Path) -> None:
    base = _policies(tmp_path / "base", None, skip=True)
    assert _same(base, _policies(tmp_path / "falling", "falling", skip=True))
    assert not _same(base, _policies(tmp_path / "kept", "kept", skip=True))
    # off, the rows of the falling episodes are cloned like any other
    off = _policies(tmp_path / "off", None, skip=False)
    assert not _same(off, _policies(tmp_path / "off-falling", "falling", skip=False))


def test_a_dataset_whose_every_episode_terminates_is_refused(tmp_path: Path) -> None:
    dataset, traces = _files(tmp_path / "files")
    arrays = dict(np.load(dataset, allow_pickle=False))
    ends = np.append(np.diff(arrays["episode_ids"]) != 0, True)
    arrays["terminals"], arrays["timeouts"] = ends, np.zeros_like(ends)
    np.savez(dataset, **arrays)
    config = config_from_dict(_config(dataset, traces, policy_skip_terminal_episodes=True))
    with pytest.raises(UserError, match="every episode ends in a terminal"):
        SkillTrainer(config, prepare(config, []))
