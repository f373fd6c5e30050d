"""Whether the data can single out the expert: the singling lift (npcskills/train/singling.py,
a figure) and the warning of validate and train when the expert features cannot tell the
expert from the rest (docs/training.md, "Preflight")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from npcskills.data.collect import collect, dataset_to_traces
from npcskills.train.lifecycle import train
from npcskills.train.singling import BLOCK_ROWS, indistinct, nearest_distances, singling
from npcskills.validate import run_validate

EPISODES, LENGTH, D = 40, 50, 4


def _offline(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """40 episodes, each around its own point; episodes 0-3 around the traces' point (0)."""
    centres = np.concatenate([np.zeros((4, D)), rng.uniform(3.0, 9.0, size=(EPISODES - 4, D))])
    obs = (np.repeat(centres, LENGTH, axis=0)
           + rng.normal(scale=0.1, size=(EPISODES * LENGTH, D))).astype(np.float32)
    return obs, np.repeat(np.arange(EPISODES), LENGTH).astype(np.int64)


def _lift(log_eta_expert: np.ndarray, obs: np.ndarray, ids: np.ndarray,
          rng: np.random.Generator) -> float:
    traces = rng.normal(scale=0.1, size=(200, D)).astype(np.float32)
    found = singling(obs, ids, np.arange(D), obs.mean(axis=0), obs.std(axis=0), traces,
                     log_eta_expert.astype(np.float32), tuple(f"f{i}" for i in range(D)))
    assert found is not None and found.episodes == 4
    assert found.row_share == pytest.approx(0.1)
    return found.lift


def test_ratios_that_favour_the_expert_like_episodes_lift_them_and_uniform_ones_do_not(
) -> None:
    rng = np.random.default_rng(0)
    obs, ids = _offline(rng)
    favour = np.where(ids < 4, np.log(20.0), 0.0)  # 20x the weight per row on episodes 0-3
    lift = _lift(favour, obs, ids, rng)
    assert lift == pytest.approx(20 * 4 / (20 * 4 + 36) / 0.1, rel=1e-6)  # 6.9
    uniform = _lift(np.zeros(len(ids)), obs, ids, rng)
    assert uniform == pytest.approx(1.0, rel=1e-6)
    # weight on the episodes furthest from the traces: below 1
    assert _lift(np.where(ids >= 36, np.log(20.0), 0.0), obs, ids, rng) < 1.0


def test_too_few_episodes_are_not_judged() -> None:
    rng = np.random.default_rng(1)
    obs, ids = _offline(rng)
    nine = ids < 9
    found = singling(obs[nine], ids[nine], np.arange(D), obs.mean(axis=0), obs.std(axis=0),
                     obs[:10], np.zeros(int(nine.sum()), np.float32), ("a", "b", "c", "d"))
    assert found is None


@pytest.fixture(scope="module")
def indistinguishable(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Traces that are the offline data's own states: no feature can tell them apart."""
    folder = tmp_path_factory.mktemp("singling")
    dataset, _ = collect("runner", "mixed", episodes=12, seed=3, progress=False)
    dataset.save(folder / "d.npz")
    dataset_to_traces(dataset).save(folder / "t.npz")
    (folder / "cfg.yaml").write_text(yaml.safe_dump({
        "character": None, "data": {"dataset": "d.npz", "traces": "t.npz"},
        "features": {"expert": ["vx", "goal_dx"], "diversity": ["y"]},
        "skills": 2, "networks": {"hidden": [32]},
        "optimiser": {"batch_size": 256},
        "ratios": {"expert_value_steps": 20},
    }))
    return folder


def _near_chance(folder: Path, steps: int) -> tuple[object, list[str]]:
    report = run_validate(folder / "cfg.yaml", overrides=(f"ratios.discriminator_steps={steps}",))
    warnings = [f.message for f in report.findings if f.level == "warning"]
    assert report.figures["expert_indistinct"] == (bool(warnings) if steps >= 200 else None)
    return report.figures["expert_vs_offline_near_chance"], warnings


def test_the_warning_needs_both_figures_at_chance() -> None:
    """The shipped demos' own figures (validate at their defaults: runner, walker,
    quadruped), whose skills move, stay silent; so does HalfCheetah's; traces that are the
    offline data's own states warn; a fit too short to have learnt is not judged."""
    for accuracy, kl in [(0.640, 0.335), (0.570, 0.146), (0.620, 0.160), (0.770, 0.28)]:
        assert indistinct(accuracy, kl, 500) is None
    assert indistinct(0.499, 0.3, 500) is None  # near chance, but the KL sees a difference
    assert indistinct(0.7, 0.001, 500) is None  # the other way round
    assert indistinct(0.499, 0.001, 20) is None  # 20 steps: not judged
    line = indistinct(0.499, 0.001, 200)
    assert line is not None and "0.499" in line and "0.001 nats" in line
    assert "richer features.expert" in line and "\n" not in line


def test_validate_warns_when_the_expert_features_cannot_tell_expert_from_offline(
    indistinguishable: Path,
) -> None:
    near, warnings = _near_chance(indistinguishable, 200)
    assert near is True
    assert any("near chance" in w and "richer features.expert" in w for w in warnings)


def test_train_warns_and_records_it_when_the_expert_is_indistinct(
    indistinguishable: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    result = train(indistinguishable / "cfg.yaml", out=tmp_path / "run", quiet=True,
                   overrides=("ratios.discriminator_steps=200", "loop.outer_iterations=1",
                              "loop.value_steps=5", "loop.skill_steps=5",
                              "loop.skill_init_steps=5", "extraction.steps=5"))
    line = result.summary["expert_indistinct"]
    assert line is not None and "cannot tell the expert's play from the rest" in line
    assert line in (tmp_path / "run" / "train.log").read_text()
    assert "lift" in result.summary["singling"] and "warning" not in result.summary["singling"]


def test_a_fit_too_short_to_have_learnt_is_not_judged(indistinguishable: Path) -> None:
    near, warnings = _near_chance(indistinguishable, 20)
    assert near is None
    assert not any("near chance" in w for w in warnings)


@pytest.mark.parametrize("features", [3, 20])
def test_nearest_distances_are_exact_on_both_paths(features: int) -> None:
    """The k-d tree (few features) and the blocked brute force (many) both give every
    query's distance to its nearest point; more queries than one block."""
    rng = np.random.default_rng(features)
    points = rng.normal(size=(300, features)).astype(np.float32)
    queries = rng.normal(scale=1.5, size=(BLOCK_ROWS + 77, features)).astype(np.float32)
    found = nearest_distances(points, queries)
    expected = np.sqrt(((queries[:, None, :].astype(np.float64) - points[None, :, :]) ** 2)
                       .sum(axis=2)).min(axis=1)
    np.testing.assert_allclose(found, expected, rtol=1e-9, atol=1e-9)
