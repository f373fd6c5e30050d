"""The evaluation's estimators against figures known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from npcskills.evaluate.metrics import knn_kl, pairwise_distances, successor_features


def _gaussian_kl(mu0: np.ndarray, s0: np.ndarray, mu1: np.ndarray, s1: np.ndarray) -> float:
    """KL(N(mu0, diag s0^2) || N(mu1, diag s1^2))."""
    return float(np.sum(np.log(s1 / s0) + (s0**2 + (mu0 - mu1) ** 2) / (2 * s1**2) - 0.5))


@pytest.mark.parametrize("shift, scale", [(0.0, 1.0), (1.0, 1.0), (0.5, 2.0), (1.0, 0.7)])
def test_knn_kl_matches_two_gaussians(shift: float, scale: float) -> None:
    rng = np.random.default_rng(0)
    d = 2
    mu0, s0 = np.zeros(d), np.ones(d)
    mu1, s1 = np.full(d, shift), np.full(d, scale)
    p = rng.normal(mu0, s0, size=(4000, d))
    q = rng.normal(mu1, s1, size=(4000, d))
    exact = _gaussian_kl(mu0, s0, mu1, s1)
    # the estimator is consistent but biased low at finite n where Q is the narrower one
    assert knn_kl(p, q) == pytest.approx(exact, abs=0.1 + 0.2 * exact)


def test_knn_kl_needs_enough_samples() -> None:
    with pytest.raises(ValueError, match="more than k"):
        knn_kl(np.zeros((3, 2)), np.zeros((10, 2)), k=5)


def test_successor_features_of_a_hand_made_rollout() -> None:
    # two episodes, phi = 1-D: [1, 1, 1] and [2, 0]; gamma = 0.5
    psi = successor_features([np.array([[1.0], [1.0], [1.0]]), np.array([[2.0], [0.0]])], 0.5)
    assert psi == pytest.approx([((1 + 0.5 + 0.25) + 2.0) / 2])


def test_pairwise_distances() -> None:
    psi = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    out = pairwise_distances(psi)
    assert out["min_pairwise"] == pytest.approx(1.0)
    assert out["mean_pairwise"] == pytest.approx((5.0 + 1.0 + np.hypot(3, 3)) / 3)
    assert pairwise_distances(psi[:1]) == {"mean_pairwise": 0.0, "min_pairwise": 0.0}


def test_identifiability_and_closest_pair() -> None:
    from npcskills.evaluate.metrics import closest_pair_separation, identifiability

    rng = np.random.default_rng(0)
    apart = [rng.normal(loc=3.0 * z, scale=0.1, size=(6, 2)) for z in range(3)]
    assert identifiability(apart) == 1.0
    same = [rng.normal(size=(50, 2)) for _ in range(3)]
    assert identifiability(same) < 0.6  # chance is 1/3
    assert identifiability([np.zeros((1, 2)), np.ones((3, 2))]) is None  # LOO needs 2
    # one episode, left out, is nearer to the other skill: LOO must count it as a miss
    tricky = [np.array([[0.0], [0.0], [2.0]]), np.array([[2.2], [2.2]])]
    assert identifiability(tricky) == 4 / 5
    means = np.array([[0.0, 0.0], [0.1, 0.5], [3.0, 3.0]])
    assert closest_pair_separation(means) == {"separation": 0.5, "pair": [0, 1]}
