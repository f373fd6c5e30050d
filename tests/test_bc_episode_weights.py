"""``extraction.weights: episode``: behaviour cloning weights every row by its skill's mean
weight over the row's episode (docs/method.md, "Policy extraction").

On the tabular problem of test_dice_exact: the ratios are set by hand, the expected weights
are computed here with numpy from the dataset's episode ids, and a policy step over the
whole data (batch size above the row count: every row, no draw) must report the loss those
weights give.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from test_dice_exact import _config, _tabular_files

from npcskills.config.loading import config_from_dict
from npcskills.train.data import prepare
from npcskills.train.extraction import bc_weights
from npcskills.train.trainer import SkillTrainer

SKILLS = 2


def _trainer(root: Path, **overrides: object) -> tuple[SkillTrainer, np.ndarray]:
    root.mkdir()
    dataset, traces, _ = _tabular_files(root, episodes=12)
    torch.set_num_threads(1)
    config = config_from_dict(_config(
        dataset, traces, algorithm="doi", skills=SKILLS, discriminator_steps=2,
        expert_value_steps=2, policy_steps=1, **overrides,
    ))
    trainer = SkillTrainer(config, prepare(config, []))
    generator = torch.Generator().manual_seed(3)
    trainer.state.log_eta = 2.0 * torch.randn(trainer.state.log_eta.shape, generator=generator)
    with np.load(dataset, allow_pickle=False) as raw:
        episode_ids = raw["episode_ids"]
    return trainer, episode_ids


def _episode_means(weights: np.ndarray, episode_ids: np.ndarray) -> np.ndarray:
    out = np.empty_like(weights)
    for episode in np.unique(episode_ids):
        rows = episode_ids == episode
        out[:, rows] = weights[:, rows].mean(axis=1, keepdims=True)
    return out


def _rows(trainer: SkillTrainer) -> torch.Tensor:
    n = trainer.data.n
    return torch.arange(n).expand(SKILLS, n)


def _loss_by_hand(trainer: SkillTrainer, weights: np.ndarray) -> float:
    rows, data = _rows(trainer), trainer.data
    with torch.no_grad():
        log_prob = trainer.state.networks.policies.log_prob(
            data.policy.of(rows), data.unit_actions.gather(rows)
        )
    w = torch.from_numpy(weights).to(log_prob.dtype)
    return float(-(w * log_prob).mean(dim=1).sum()) / SKILLS


@pytest.mark.parametrize("clip", [None, 1.0])
def test_each_row_gets_its_episodes_mean_weight(tmp_path: Path, clip: float | None) -> None:
    trainer, episode_ids = _trainer(tmp_path / "on", extraction={"weights": "episode"},
                                    ratios={"log_ratio_clip": clip})
    state = trainer.state
    log_eta = state.log_eta[:, : trainer.data.n].numpy().astype(np.float64)
    used = np.exp(log_eta if clip is None else np.clip(log_eta, -clip, clip))
    expected = _episode_means(used, episode_ids)
    assert len(np.unique(episode_ids)) == 12 and not np.allclose(expected, used)
    got = bc_weights(trainer.context, state, None)(_rows(trainer)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    # the policy step clones with exactly those weights
    assert trainer.config.optimiser.batch_size >= trainer.data.n  # every row, no draw
    by_hand = _loss_by_hand(trainer, expected)  # before the step moves the policies
    np.testing.assert_allclose(trainer.phases["policy"].step(state), by_hand, rtol=1e-5)


def test_off_each_row_keeps_its_own_weight(tmp_path: Path) -> None:
    trainer, episode_ids = _trainer(tmp_path / "off")
    state = trainer.state
    used = np.exp(state.log_eta[:, : trainer.data.n].numpy().astype(np.float64))
    by_hand = _loss_by_hand(trainer, used)
    assert not np.isclose(by_hand, _loss_by_hand(trainer, _episode_means(used, episode_ids)))
    np.testing.assert_allclose(trainer.phases["policy"].step(state), by_hand, rtol=1e-5)


def test_heaviest_keeps_the_fewest_episodes_that_hold_half_the_weight() -> None:
    from npcskills.train.extraction import heaviest, likelier_half

    mass = torch.tensor([[0.4, 0.3, 0.2, 0.1], [0.1, 0.1, 0.1, 0.7]], dtype=torch.float64)
    assert heaviest(mass).tolist() == [[True, True, False, False], [False, False, False, True]]
    # of the kept ones, the better explained half of the weight (by mean log-likelihood)
    loglik = torch.tensor([[-1.0, -5.0, -2.0, -3.0], [0.0, -1.0, -2.0, -9.0]])
    every = torch.ones(2, 4, dtype=torch.bool)
    assert likelier_half(loglik, mass, every).tolist() == [  # skill 1's best three hold 0.3
        [True, False, True, False], [True, True, True, True]]
    assert likelier_half(loglik, mass, heaviest(mass)).tolist() == [
        [True, False, False, False], [False, False, False, True]]


def test_focus_clones_only_the_kept_episodes(tmp_path: Path) -> None:
    trainer, episode_ids = _trainer(tmp_path / "focus", extraction={"focus": "heaviest"})
    state = trainer.state
    weights = bc_weights(trainer.context, state, None)(_rows(trainer)).numpy()
    assert state.episode_mask is not None
    kept = state.episode_mask.numpy()[:, np.unique(episode_ids, return_inverse=True)[1]]
    assert (weights[~kept] == 0).all() and (weights[kept] > 0).all()
    mass = np.exp(state.log_eta[:, : trainer.data.n].numpy().astype(np.float64))
    held = (mass * kept).sum(axis=1) / mass.sum(axis=1)
    assert (held >= 0.5).all() and (held < 1).all()
