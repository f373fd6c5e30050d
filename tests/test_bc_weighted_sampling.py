"""``policy_weighted_sampling``: behaviour cloning draws each skill's rows in proportion to
its weights, an estimate of the same objective as the weighted loss over uniform rows.

On the tabular problem of test_dice_exact, with the skills' ratios set by hand.
"""

from __future__ import annotations

from pathlib import Path

import torch
from test_bc_terminal_episodes import _files, _policies, _same
from test_dice_exact import _config

from npcskills.train.config import config_from_dict
from npcskills.train.data import prepare
from npcskills.train.trainer import SkillTrainer


def _trainer(root: Path, **overrides: object) -> SkillTrainer:
    dataset, traces = _files(root)
    torch.set_num_threads(1)
    config = config_from_dict(_config(
        dataset, traces, algorithm="bc", skills=2, batch_size=64,
        policy_weighted_sampling=True, **overrides))
    trainer = SkillTrainer(config, prepare(config, []))
    z, n = trainer.config.skills, trainer.n
    assert n > 64  # the drawn path, not the whole-data one
    # skill z: weight 4 on every 5th row, 1 elsewhere, 0 on a block of rows
    weights = torch.ones(z, n)
    weights[:, ::5] = 4.0
    weights[:, 10:20] = 0.0
    weights[1] = weights[1].flip(0)
    trainer.log_eta = torch.cat([weights.log(), torch.zeros(z, trainer.rows - n)], dim=1)
    return trainer


def test_rows_are_drawn_in_proportion_to_the_weights(tmp_path: Path) -> None:
    trainer = _trainer(tmp_path / "files")
    z, n = trainer.config.skills, trainer.n
    rows = torch.arange(n).expand(z, n)
    weights = trainer.policy_weights(rows)
    counts = torch.zeros(z, n)
    draws = 400
    for _ in range(draws):
        idx, scale = trainer._weighted_indices()
        counts.scatter_add_(1, idx, torch.ones_like(idx, dtype=torch.float32))
        torch.testing.assert_close(scale, weights.mean(dim=1))
    assert counts[weights == 0].sum() == 0  # a row of weight 0 is never drawn
    expected = weights / weights.sum(dim=1, keepdim=True) * draws * 64
    heavy, light = weights == 4.0, weights == 1.0
    for mask in (heavy, light):  # pooled per class of row, the counts follow the weights
        ratio = counts[mask].sum() / expected[mask].sum()
        assert abs(float(ratio) - 1.0) < 0.03, ratio


def test_the_drawn_loss_estimates_the_weighted_loss(tmp_path: Path) -> None:
    trainer = _trainer(tmp_path / "files")
    z, n = trainer.config.skills, trainer.n
    rows = torch.arange(n).expand(z, n)
    with torch.no_grad():
        log_prob = trainer.policies.log_prob(
            trainer.policy_inputs(rows), trainer.unit_actions.gather(rows))  # [Z, N]
        exact = -(trainer.policy_weights(rows) * log_prob).mean(dim=1)  # [Z]
        estimates = []
        for _ in range(300):
            idx, scale = trainer._weighted_indices()
            estimates.append(-scale * log_prob.gather(1, idx).mean(dim=1))
    mean = torch.stack(estimates).mean(dim=0)
    torch.testing.assert_close(mean, exact, rtol=0.02, atol=0.02)


def test_left_out_episodes_stay_out_when_drawn_by_weight(tmp_path: Path) -> None:
    flags = {"policy_weighted_sampling": True}
    base = _policies(tmp_path / "base", None, skip=True, **flags)
    assert _same(base, _policies(tmp_path / "falling", "falling", skip=True, **flags))
    assert not _same(base, _policies(tmp_path / "kept", "kept", skip=True, **flags))
    assert not _same(base, _policies(tmp_path / "uniform", None, skip=True))
