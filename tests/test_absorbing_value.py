"""``experimental.absorbing_value: exact``: V(s_abs) is the KL dual's exact minimiser given
the other states' values (phase0.absorbing_values).

A network's own V(s_abs) was fitted by minibatches through the absorbing row's self-loop,
whose gradient is scaled by 1 - gamma, and a few terminal rows: on the walker demo it
stayed near 0 while the falling episodes' values sat near -25, and one terminal row took a
skill's whole weight (docs/results/2026-12-21-absorbing-value.md). These checks hold for
any network, trained or not, so they run on an untrained one with random rewards (where a
fitted V(s_abs) would be far off) and fail if the network's V(s_abs) is read instead (the
default, ``fitted``).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from test_dice_exact import _config, _tabular_files

from npcskills.config.loading import config_from_dict
from npcskills.train import dice
from npcskills.train.data import prepare
from npcskills.train.phase0 import absorbing_values, all_log_ratios
from npcskills.train.trainer import SkillTrainer


def _untrained(tmp_path: Path) -> tuple[SkillTrainer, torch.Tensor]:
    """A trainer on tabular data with terminals (nothing trained: hidden layers, so the
    values are not a table) and a random reward per skill, [Z, R]."""
    dataset, traces, _ = _tabular_files(tmp_path, terminal_state=4, terminal_rate=0.3)
    config = config_from_dict(_config(dataset, traces, algorithm="doi", skills=3,
                                      hidden=[16, 16], expert_value_steps=0,
                                      discriminator_steps=0,
                                      experimental={"absorbing_value": "exact"}))
    torch.manual_seed(0)
    trainer = SkillTrainer(config, prepare(config, []))
    assert trainer.data.absorbing > 0 and len(trainer.data.terminal_index) > 10
    reward = 2.0 * torch.randn(3, trainer.data.rows, generator=torch.Generator().manual_seed(1))
    return trainer, reward


def test_the_full_pass_conserves_the_flow_into_the_absorbing_state(tmp_path: Path) -> None:
    """The absorbing state's mass is gamma / (1 - gamma) times the mass entering it through
    the terminal rows: the occupancy's flow, which the exact optimum satisfies."""
    trainer, reward = _untrained(tmp_path)
    ctx, d = trainer.context, trainer.data
    log_eta = all_log_ratios(ctx, trainer.state.networks.values, reward).double()  # [Z, R]
    absorbing = log_eta[:, d.n] + math.log(d.absorbing)
    entering = torch.logsumexp(log_eta[:, d.terminal_index], dim=1)
    gamma = ctx.config.ratios.gamma
    torch.testing.assert_close(absorbing - entering,
                               torch.full_like(absorbing, math.log(gamma / (1 - gamma))),
                               atol=1e-4, rtol=0)


def test_the_absorbing_value_minimises_the_dual(tmp_path: Path) -> None:
    """The full-batch dual, as a function of V(s_abs) alone, is lowest at absorbing_values:
    moving it either way by 0.05 raises every skill's dual."""
    trainer, reward = _untrained(tmp_path)
    ctx, d = trainer.context, trainer.data
    module = trainer.state.networks.values
    gamma = ctx.config.ratios.gamma
    with torch.no_grad():
        v = ctx.read.chunked(lambda s: module(s)[..., 0], d.value_in)
        v_next = ctx.read.chunked(lambda s: module(s)[..., 0], d.value_next_in)
        v0 = module(d.value_in.gather(d.initial_index))[..., 0]
        best = absorbing_values(ctx, module, reward)

        def dual(v_abs: torch.Tensor) -> torch.Tensor:
            value, next_value = v.clone(), v_next.clone()
            value[:, d.n] = v_abs
            next_value[:, d.into_absorbing] = v_abs[:, None]
            e = dice.advantages(reward, value, next_value, d.not_done, gamma)
            return dice.kl_dual_loss(e, v0, gamma, d.log_count)  # [Z]

        at_best = dual(best)
        for shift in (-0.05, 0.05):
            assert bool((dual(best + shift) > at_best + 1e-6).all()), shift
