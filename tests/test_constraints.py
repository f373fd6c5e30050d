"""What a run reports about its KL constraints, its weights and its skill accuracy, and that
each figure is the one it claims to be (unclipped KL, weights of the same iteration, held-out
rows)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from test_training import write_config

from npcskills import rundir
from npcskills.train import dice

Run = Callable[..., tuple[int, str, str]]


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


def _metrics(run: Path) -> list[dict[str, float]]:
    return [json.loads(line) for line in (run / rundir.METRICS).read_text().splitlines()]


def test_reported_weights_belong_to_the_figures_beside_them(tmp_path: Path, cache: Path) -> None:
    from npcskills.train.lifecycle import train

    config = write_config(tmp_path / "c.yaml", cache, lr_mu=1000.0, mu_init=0.0)
    summary = train(config, out=tmp_path / "run", quiet=True).summary
    rows = _metrics(tmp_path / "run")
    # iteration 0's ratios were made with sigma(mu_init) = 0.5, before any multiplier step
    assert [rows[0][f"train/imitation_weight/{z}"] for z in range(3)] == [0.5, 0.5, 0.5]
    assert any(rows[1][f"train/imitation_weight/{z}"] != 0.5 for z in range(3))  # it moved
    # the summary's weights are those of the iteration that made each skill's final ratios
    # (the last, or the skill's last within budget when the last was above it)
    its = summary["ratio_iteration"]
    assert summary["imitation_weights"] == pytest.approx(
        [rows[it][f"train/imitation_weight/{z}"] for z, it in enumerate(its)]
    )
    assert summary["kl_estimates"] == pytest.approx(
        [rows[it][f"train/kl/{z}"] for z, it in enumerate(its)]
    )


def test_a_skill_above_its_budget_falls_back_to_its_last_iterate_within(
    tmp_path: Path, cache: Path
) -> None:
    """A huge lr_mu at a tight epsilon makes the KL swing; a skill whose last iterate is
    above 1.1 epsilon trains on its last iterate within, and train.log says so."""
    from npcskills.train.lifecycle import train

    eps = 0.05
    config = write_config(tmp_path / "c.yaml", cache, lr_mu=1e6, epsilon=eps,
                          outer_iterations=6)
    summary = train(config, out=tmp_path / "run", quiet=True).summary
    rows = _metrics(tmp_path / "run")
    last = len(rows) - 1
    fell_back = []
    for z, it in enumerate(summary["ratio_iteration"]):
        final = rows[last][f"train/kl/{z}"]
        within = [i for i, r in enumerate(rows) if r[f"train/kl/{z}"] <= 1.1 * eps]
        if final <= 1.1 * eps or not within:
            assert it == last  # within at the end, or never: nothing to fall back to
        else:
            assert it == within[-1]  # the last iterate within the budget
            assert summary["kl_estimates"][z] == pytest.approx(rows[it][f"train/kl/{z}"])
            assert summary["kl_within_eps"][z] is True
            fell_back.append(z)
    assert fell_back, [[r[f"train/kl/{z}"] for z in range(3)] for r in rows]  # it is exercised
    log = (tmp_path / "run" / rundir.LOG).read_text()
    for z in fell_back:
        it = summary["ratio_iteration"][z]
        assert f"skill {z}: KL " in log
        assert f"its policy trains on the ratios of iteration {it + 1} of 6" in log


def test_oscillating_multipliers_are_reported_and_warned(
    run_cli: Run, tmp_path: Path, cache: Path
) -> None:
    """A huge lr_mu makes mu bang between its bounds; the run must then say so."""
    config = write_config(tmp_path / "c.yaml", cache, lr_mu=1e6, epsilon=0.02)
    code, out, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / rundir.SUMMARY).read_text())
    within = [v <= 1.1 * 0.02 for v in summary["kl_estimates"]]
    assert summary["kl_within_eps"] == within
    assert summary["constraints_met"] is all(within)
    weights = [
        [row[f"train/imitation_weight/{z}"] for z in range(3)] for row in _metrics(tmp_path / "run")
    ]
    assert min(min(w) for w in weights) < 0.01 or max(max(w) for w in weights) > 0.99  # bangs
    warnings = [line for line in err.splitlines() if line.startswith("warning: constraints")]
    if summary["constraints_met"]:
        assert warnings == []
    else:
        assert len(warnings) == 1
        for z, ok in enumerate(within):
            assert (f"{z} (" in warnings[0]) is (not ok)
        log = (tmp_path / "run" / rundir.LOG).read_text()
        assert "WARNING constraints not met" in log


def test_met_constraints_say_so(tmp_path: Path, cache: Path) -> None:
    from npcskills.train.lifecycle import train

    config = write_config(tmp_path / "c.yaml", cache, epsilon=50.0)
    summary = train(config, out=tmp_path / "run", quiet=True).summary
    assert summary["constraints_met"] is True and summary["kl_within_eps"] == [True] * 3
    smodice = write_config(tmp_path / "s.yaml", cache, algorithm="smodice")
    summary = train(smodice, out=tmp_path / "smodice", quiet=True).summary
    assert summary["constraints_met"] is None and summary["kl_within_eps"] is None


def test_a_clip_bounds_the_weights_but_not_the_reported_kl(tmp_path: Path, cache: Path) -> None:
    from npcskills.train.lifecycle import train

    config = write_config(tmp_path / "c.yaml", cache, log_ratio_clip=0.3)
    summary = train(config, out=tmp_path / "run", quiet=True).summary
    ratios = rundir.load_completed(tmp_path / "run").ratios()
    log_eta, log_eta_e = torch.from_numpy(ratios.log_eta), torch.from_numpy(ratios.log_eta_expert)
    assert float(log_eta.abs().max()) > 0.3  # the saved ratios are the unclipped ones
    unclipped = dice.kl_estimate(log_eta, log_eta_e[0])
    assert summary["kl_estimates"] == pytest.approx(unclipped.tolist(), rel=1e-5)
    ess = dice.effective_sample_size(log_eta.clamp(-0.3, 0.3))
    assert summary["effective_sample_size"] == pytest.approx(ess.tolist(), rel=1e-5)


def test_skill_accuracy_is_scored_on_held_out_episodes(tmp_path: Path, cache: Path) -> None:
    from npcskills.train.shaping import HOLDOUT_SHARE, holdout_split

    ids = np.repeat(np.arange(40), 7)
    fit, held = holdout_split(ids, HOLDOUT_SHARE, seed=0)
    assert len(np.unique(ids[held.numpy()])) == 4  # 10% of 40 episodes, whole
    assert set(ids[fit.numpy()]).isdisjoint(ids[held.numpy()])
    assert len(fit) + len(held) == len(ids)
    assert not np.array_equal(holdout_split(ids, HOLDOUT_SHARE, seed=1)[1], held)
    one_episode = holdout_split(np.zeros(5, np.int64), HOLDOUT_SHARE, seed=0)
    assert len(one_episode[1]) == 0 and len(one_episode[0]) == 5


def test_a_skill_above_epsilon_is_named_in_one_warning_line(
    run_cli: Run, tmp_path: Path, cache: Path
) -> None:
    """A pinned low imitation weight leaves the constraint unenforced, so it is not met."""
    config = write_config(tmp_path / "c.yaml", cache, imitation_weight=0.01, epsilon=0.001)
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / rundir.SUMMARY).read_text())
    assert summary["constraints_met"] is False
    (line,) = [line for line in err.splitlines() if line.startswith("warning: constraints")]
    for z, ok in enumerate(summary["kl_within_eps"]):
        assert (f"{z} ({summary['kl_estimates'][z]:.3f})" in line) is (not ok)


def test_pid_multiplier_terms() -> None:
    """kp = kd = 0 is the multiplier step alone; kp adds the relative excess at once; kd adds
    only rises of it."""
    from npcskills.algorithms import ALGORITHMS
    from npcskills.config.loading import config_from_dict
    from npcskills.train.multipliers import MU_LIMIT, Multipliers

    def stepped(kp: float, kd: float, phis: list[list[float]]) -> torch.Tensor:
        config = config_from_dict({"character": "runner", "epsilon": 0.5,
                                   "loop": {"lr_mu": 10.0},
                                   "experimental": {"mu_kp": kp, "mu_kd": kd}})
        rules = Multipliers.of(config, ALGORITHMS["doi"])
        state = SimpleNamespace(mu=torch.zeros(2), mu_integral=torch.zeros(2),
                                mu_scale=torch.ones(2), last_error=None)
        for phi in phis:  # the step reads and moves only the multipliers of the state
            rules.step(state, torch.tensor(phi))  # type: ignore[arg-type]
        return state.mu

    phi = [[1.0, 0.25]]
    plain = dice.multiplier_step(
        torch.zeros(2), dice.relative_excess(torch.tensor(phi[0]), 0.5, 0.05), 10.0
    )
    assert torch.equal(stepped(0.0, 0.0, phi), plain.clamp(-MU_LIMIT, MU_LIMIT))
    error = (torch.tensor(phi[0]) - 0.5) / 0.5  # [+1, -0.5]
    assert torch.allclose(stepped(1.5, 0.0, phi), plain + 1.5 * error)
    rising, falling = [[0.6, 0.6], [1.0, 0.6]], [[1.0, 0.6], [0.6, 0.6]]
    with_d = stepped(0.0, 2.0, rising) - stepped(0.0, 0.0, rising)
    assert with_d[0] == pytest.approx(2.0 * 0.8) and with_d[1] == pytest.approx(0.0)
    assert torch.equal(stepped(0.0, 2.0, falling), stepped(0.0, 0.0, falling))  # rises only


def test_the_multiplier_step_does_not_stall_at_saturated_weights() -> None:
    """The Lagrangian's own gradient sigma'(mu) (phi - eps) all but vanishes at w 0.99 or
    0.01; the preconditioned step moves such a weight by a quarter of lr_mu per unit of
    relative excess, and one KL spike by at most lr_mu / 4."""
    saturated = torch.tensor([4.6, -4.6])  # w 0.990, 0.010
    phi = torch.tensor([0.03, 1.25])  # the first far below epsilon 1, the second above
    old = saturated + 10.0 * torch.sigmoid(saturated) * (1 - torch.sigmoid(saturated)) * (phi - 1)
    new = dice.multiplier_step(saturated, dice.relative_excess(phi, 1.0, 0.05), 10.0)
    assert (old - saturated).abs().max() < 0.1  # the gradient step barely moves them
    assert new[0] - saturated[0] == pytest.approx(-2.5 * 0.97)
    assert new[1] - saturated[1] == pytest.approx(2.5 * 0.25)
    spike = dice.multiplier_step(torch.zeros(1), dice.relative_excess(torch.tensor([9.0]), 1.0,
                                                                      0.05), 10.0)
    assert float(spike) == pytest.approx(2.5)
    tiny = dice.relative_excess(torch.tensor([0.0]), 0.01, 0.05)
    assert float(tiny) == pytest.approx(-0.01 / 0.05)  # the error scale has a floor


def test_step_sizes_shrink_on_a_swing_and_regrow() -> None:
    """A skill whose error flips sign between iterations gets half the step; one that keeps
    its sign regrows by 1.2 up to 1. Driven with a KL that jumps across epsilon at a weight
    threshold (0.1 below it, 4 above), the swing dies out instead of lasting."""
    scale = dice.step_scale(torch.tensor([1.0, 0.5]), torch.tensor([0.5, 0.5]),
                            torch.tensor([-0.2, 0.3]))
    assert scale.tolist() == pytest.approx([0.5, 0.6])
    assert torch.equal(dice.step_scale(scale, torch.ones(2), None), scale)

    def swings(adapt: bool) -> list[float]:
        mu, s, last = torch.zeros(1), torch.ones(1), None
        steps = []
        for _ in range(30):
            phi = torch.tensor([4.0]) if float(torch.sigmoid(mu)) < 0.3 else torch.tensor([0.1])
            error = dice.relative_excess(phi, 1.0, 0.05)
            if adapt:
                s = dice.step_scale(s, error, last)
            new = dice.multiplier_step(mu, error, 10.0, s)
            steps.append(float((new - mu).abs()))
            mu, last = new, error
        return steps

    assert min(swings(False)[-10:]) > 2.0  # a constant step swings to the end
    assert max(swings(True)[-10:]) < 0.05  # the adapted one dies out at the threshold
