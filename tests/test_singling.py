"""Whether the data can single out the expert: the singling lift (npcskills/train/singling.py)
and validate's near-chance warning (docs/training.md, "Preflight")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from npcskills.data.collect import collect, dataset_to_traces
from npcskills.train.singling import LIFT_WARNING, singling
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


def test_ratios_that_favour_the_expert_like_episodes_lift_them_and_uniform_ones_warn() -> None:
    rng = np.random.default_rng(0)
    obs, ids = _offline(rng)
    favour = np.where(ids < 4, np.log(20.0), 0.0)  # 20x the weight per row on episodes 0-3
    lift = _lift(favour, obs, ids, rng)
    assert lift == pytest.approx(20 * 4 / (20 * 4 + 36) / 0.1, rel=1e-6)  # 6.9
    assert lift >= LIFT_WARNING
    uniform = _lift(np.zeros(len(ids)), obs, ids, rng)
    assert uniform == pytest.approx(1.0, rel=1e-6) and uniform < LIFT_WARNING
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
    return report.figures["expert_vs_offline_near_chance"], warnings


def test_validate_warns_when_the_expert_features_cannot_tell_expert_from_offline(
    indistinguishable: Path,
) -> None:
    near, warnings = _near_chance(indistinguishable, 200)
    assert near is True
    assert any("near chance" in w and "richer features.expert" in w for w in warnings)


def test_a_fit_too_short_to_have_learnt_is_not_judged(indistinguishable: Path) -> None:
    near, warnings = _near_chance(indistinguishable, 20)
    assert near is None
    assert not any("near chance" in w for w in warnings)
