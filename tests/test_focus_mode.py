"""``extraction.focus: mode``: a skill clones the episodes of one mode among its heaviest,
found by splitting them by their observations' and actions' statistics (docs/method.md,
"Policy extraction").

The synthetic cases put a skill's weight on two groups of episodes that differ in their
descriptors, the lighter group's episodes each heavier than the other's, so that
``heaviest`` keeps a blend of both and the mode must keep the heavier group alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from test_bc_episode_weights import _rows, _trainer

from npcskills.networks import TanhGaussianPolicies
from npcskills.train.extraction import (
    UNLIKE_EXPERT_SD,
    bc_weights,
    heaviest,
    kept_figures,
    one_mode,
    weighed_rows,
)
from npcskills.train.two_groups import Descriptors, episode_descriptors, heavier_side

GROUP_A, GROUP_B = 8, 3  # episodes 0-7 and 8-10


def _descriptors(seed: int = 0) -> torch.Tensor:
    """[11, 4]: two tight groups of episodes 6 units apart."""
    generator = torch.Generator().manual_seed(seed)
    x = 0.3 * torch.randn(GROUP_A + GROUP_B, 4, generator=generator, dtype=torch.float64)
    x[GROUP_A:, 0] += 6.0
    return x


def _plain(x: torch.Tensor, offsets: torch.Tensor | None = None) -> Descriptors:
    """``x`` in both units, and the expert features' offsets (0: every episode the expert's)."""
    return Descriptors(x, x, torch.zeros(len(x), 1, dtype=torch.float64)
                       if offsets is None else offsets)


def _mass() -> torch.Tensor:
    """Skill 0: 0.64 on group A (0.08 an episode), 0.36 on group B (0.12 an episode); skill 1:
    all on group B."""
    blend = torch.tensor([0.08] * GROUP_A + [0.12] * GROUP_B, dtype=torch.float64)
    single = torch.tensor([0.0] * GROUP_A + [0.3, 0.3, 0.4], dtype=torch.float64)
    return torch.stack([blend, single])


def test_heavier_side_is_the_heavier_group_not_the_heaviest_point() -> None:
    x = _descriptors()
    w = _mass()[0]
    side = heavier_side(x, w)
    assert side.tolist() == [True] * GROUP_A + [False] * GROUP_B
    # the same weights the other way round: group B is heavier, though A holds the top point
    w_b = torch.tensor([0.13] + [0.01] * (GROUP_A - 1) + [0.27, 0.27, 0.26], dtype=torch.float64)
    assert heavier_side(x, w_b).tolist() == [False] * GROUP_A + [True] * GROUP_B


def test_one_mode_keeps_one_group_where_heaviest_keeps_a_blend() -> None:
    x, mass = _descriptors(), _mass()
    blend = heaviest(mass)[0]
    assert blend[:GROUP_A].any() and blend[GROUP_A:].any()  # why heaviest is not enough
    keep = one_mode(mass, _plain(x))
    assert keep[0, :GROUP_A].any() and not keep[0, GROUP_A:].any()
    assert keep[1, GROUP_A:].any() and not keep[1, :GROUP_A].any()


def test_one_mode_is_deterministic_and_keeps_at_least_one_episode() -> None:
    x, mass = _descriptors(), _mass()
    assert torch.equal(one_mode(mass, _plain(x)), one_mode(mass.clone(), _plain(x.clone())))
    lone = torch.zeros(1, GROUP_A + GROUP_B, dtype=torch.float64)
    lone[0, 4] = 1.0
    assert one_mode(lone, _plain(x)).nonzero().tolist() == [[0, 4]]


def test_one_mode_drops_light_episodes_that_the_splits_cannot_tell_apart() -> None:
    """Every episode sits at one point (no split can part them). Episodes 5-8 are among the
    heaviest holding 90% of the weight, but each holds under a tenth of the heaviest kept
    episode's weight: they go; episode 4, at 0.125 of it, stays."""
    mass = torch.tensor([[0.2] * 4 + [0.025] + [0.015] * 4 + [0.005] * 23], dtype=torch.float64)
    x = torch.zeros(mass.shape[1], 4, dtype=torch.float64)
    assert heaviest(mass, 0.9)[0, :9].all()  # the light ones are among the heaviest
    kept = one_mode(mass, _plain(x))[0]
    assert kept.nonzero()[:, 0].tolist() == [0, 1, 2, 3, 4]


def test_episode_descriptors_are_standardised_means_and_spreads(tmp_path: Path) -> None:
    trainer, episode_ids = _trainer(tmp_path / "desc")
    data = trainer.data
    found = episode_descriptors(data, chunk=7)  # a chunk that does not divide the rows
    d = found.by_episodes
    episodes = len(np.unique(episode_ids))
    assert d.shape == found.by_rows.shape == (episodes, 2 * (data.obs.width
                                                             + data.unit_actions.width))
    assert d.dtype == torch.float64 and torch.isfinite(d).all()
    whole = episode_descriptors(data, chunk=data.n)
    for mine, theirs in zip((d, found.by_rows, found.offsets),
                            (whole.by_episodes, whole.by_rows, whole.offsets)):
        assert torch.allclose(mine, theirs)  # chunking changes nothing
    # column 0 is, up to the standardisation, the episode's mean of the first observation
    rows = torch.arange(data.n)
    first = data.obs.gather(rows)[:, 0].double().numpy()
    inverse = np.unique(episode_ids, return_inverse=True)[1]
    means = np.bincount(inverse, first) / np.bincount(inverse)
    expected = (means - means.mean()) / (means.std(ddof=1) + 1e-8)
    np.testing.assert_allclose(d[:, 0].numpy(), expected, atol=1e-9)


def test_focus_mode_clones_only_the_kept_episodes(tmp_path: Path) -> None:
    trainer, episode_ids = _trainer(tmp_path / "mode", extraction={"focus": "mode"})
    state = trainer.state
    weights = bc_weights(trainer.context, state, None)(_rows(trainer)).numpy()
    assert state.episode_mask is not None
    kept = state.episode_mask.numpy()[:, np.unique(episode_ids, return_inverse=True)[1]]
    assert (weights[~kept] == 0).all() and (weights[kept] > 0).all()
    assert kept.any(axis=1).all() and not kept.all(axis=1).any()


def test_the_outcome_says_what_each_skill_cloned(tmp_path: Path) -> None:
    """summary.json ``focus``: per skill the kept episodes and the share of its weight they
    hold, against a count from the mask and the rows' own weights."""
    trainer, episode_ids = _trainer(tmp_path / "mode", extraction={"focus": "mode"})
    bc_weights(trainer.context, trainer.state, None)  # builds the mask, as the first step does
    out = trainer.outcome()
    mask = trainer.state.episode_mask
    assert out.episode_mask is not None and mask is not None
    focus = kept_figures(out.episode_mask, out.episode_mass)
    assert focus["episodes"] == [int(v) for v in mask.sum(dim=1)] and focus["of"] == 12
    n = trainer.data.n
    w = trainer.state.log_eta[:, :n].double().exp().numpy()  # no clip in this config
    rows_kept = mask.numpy()[:, np.unique(episode_ids, return_inverse=True)[1]]
    want = (w * rows_kept).sum(axis=1) / w.sum(axis=1)
    np.testing.assert_allclose(focus["weight_share"], want, rtol=1e-6)  # float32 exp
    assert all(0 < s < 1 for s in focus["weight_share"])  # one mode: some weight left out


def test_train_logs_and_records_the_focus_and_not_without_it(tmp_path: Path) -> None:
    import json

    from test_training import tiny

    from npcskills.train.lifecycle import train

    for focus in ("mode", "none"):
        raw = tiny(tmp_path / "cache", extraction={"steps": 5, "focus": focus})
        (tmp_path / f"{focus}.yaml").write_text(json.dumps(raw))
        run = tmp_path / f"run-{focus}"
        summary = train(tmp_path / f"{focus}.yaml", out=run, quiet=True).summary
        log = (run / "train.log").read_text()
        if focus == "none":
            assert "focus" not in summary and "extraction.focus" not in log
            continue
        kept = summary["focus"]
        assert kept["rule"] == "mode" and len(kept["episodes"]) == summary["skills"]
        assert json.loads((run / "summary.json").read_text())["focus"] == kept
        shares = ", ".join(f"{s:.0%}" for s in kept["weight_share"])
        assert (f"behaviour cloning (extraction.focus: mode): the skills cloned "
                f"{', '.join(map(str, kept['episodes']))} of {kept['of']} episodes, "
                f"holding {shares} of each skill's weight") in log



def test_weighed_rows_keep_every_weighted_row_with_its_weight_in_drawn_order() -> None:
    idx = torch.tensor([[5, 1, 7, 3, 9], [2, 4, 6, 8, 0]])
    w = torch.tensor([[0.0, 0.5, 0.0, 0.25, 0.0], [0.125, 0.0, 0.0, 0.0, 0.0]])
    kept_idx, kept_w = weighed_rows(idx, w)
    assert kept_idx.shape == (2, 2)  # the largest count of weighted rows, skill 0's
    assert kept_idx[0].tolist() == [1, 3] and kept_w[0].tolist() == [0.5, 0.25]
    assert kept_idx[1, 0] == 2 and kept_w[1].tolist() == [0.125, 0.0]  # padded with weight 0
    none = weighed_rows(idx, torch.zeros(2, 5))
    assert none[0].shape == (2, 1) and not none[1].any()


def test_cloning_on_the_weighed_rows_has_the_full_batch_loss_and_gradient() -> None:
    """The policy step's cut (extraction.PolicyPhase.step): the mean over all B drawn rows
    and the sum over the weighed rows / B give the same loss and gradients, to float
    rounding."""
    torch.manual_seed(0)
    z, b, obs_dim, act_dim, n = 3, 64, 6, 2, 400
    obs, actions = torch.randn(n, obs_dim), torch.rand(n, act_dim) * 2 - 1
    idx = torch.randint(0, n, (z, b))
    w = torch.rand(z, b) * (torch.rand(z, b) < 0.15)
    start = TanhGaussianPolicies(z, obs_dim, act_dim, [16, 16]).state_dict()
    losses, grads = [], []
    for cut in (False, True):
        policies = TanhGaussianPolicies(z, obs_dim, act_dim, [16, 16])
        policies.load_state_dict(start)
        i, v = weighed_rows(idx, w) if cut else (idx, w)
        log_prob = policies.log_prob(obs[i], actions[i])
        loss = -((v * log_prob).sum(dim=1) / b).sum() if cut else -(v * log_prob).mean(1).sum()
        loss.backward()
        losses.append(float(loss))
        grads.append([p.grad.clone() for p in policies.parameters() if p.grad is not None])
    assert i.shape[1] < b // 2
    assert abs(losses[0] - losses[1]) < 1e-6 * abs(losses[0])
    for g0, g1 in zip(*grads):
        torch.testing.assert_close(g0, g1, rtol=1e-5, atol=1e-7)


def test_auto_focus_is_mode_for_doi_and_none_for_the_baselines_and_flat_configs() -> None:
    from npcskills.config.loading import TrainConfig, config_from_dict

    def config(**raw: object) -> TrainConfig:
        return config_from_dict({"character": "runner", **raw})

    assert config().extraction.focus == "auto" and config().focus_rule() == "mode"
    assert [config(algorithm=a).focus_rule() for a in ("smodice", "bc")] == ["none", "none"]
    assert config(extraction={"focus": "heaviest"}).focus_rule() == "heaviest"
    # a config of the flat form meant every weighted row: it keeps meaning that
    assert config(policy_steps=10).focus_rule() == "none"


def test_one_mode_splits_again_while_what_it_kept_is_two_kinds_of_play() -> None:
    """Two far single episodes take the two fixed splits (O at +20, P at -20); what they
    leave, group A (5 episodes at 0, 0.45 of the weight) with group B (4 at +6, 0.28), is two
    kinds of play. The mode splits again and keeps the heavier group, A, or B where A's
    expert features are UNLIKE_EXPERT_SD or more from the traces' and B's nearer."""
    generator = torch.Generator().manual_seed(1)
    x = 0.05 * torch.randn(12, 4, generator=generator, dtype=torch.float64)
    x[0, 0] += 20.0  # O
    x[1, 0] -= 20.0  # P
    x[7:, 0] += 6.0  # B: episodes 7-11 (the last is outside the heaviest 90%)
    mass = torch.tensor([[0.1, 0.1] + [0.09] * 5 + [0.07] * 5], dtype=torch.float64)
    a, b = list(range(2, 7)), list(range(7, 11))
    near = torch.zeros(12, 1, dtype=torch.float64)
    assert one_mode(mass, _plain(x, near))[0].nonzero()[:, 0].tolist() == a
    unlike = near.clone()
    unlike[2:7] = 2 * UNLIKE_EXPERT_SD  # A does not do what the expert does; B does
    assert one_mode(mass, _plain(x, unlike))[0].nonzero()[:, 0].tolist() == b
    unlike[7:] = 3 * UNLIKE_EXPERT_SD  # B farther still: the heavier stays
    assert one_mode(mass, _plain(x, unlike))[0].nonzero()[:, 0].tolist() == a
    far = Descriptors(x, 0.01 * x, near)  # the groups far apart only between episodes
    kept = one_mode(mass, far)[0].nonzero()[:, 0].tolist()
    assert kept == a + b  # not two kinds of play by the rows' floor: no further split
