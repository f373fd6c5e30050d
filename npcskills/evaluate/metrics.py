"""The figures of an evaluation, as plain numpy functions (docs/evaluation.md).

- :func:`knn_kl`: a k-nearest-neighbour estimate of KL(P || Q) from samples
  (Wang, Kulkarni and Verdu 2009, "Divergence estimation for multidimensional densities via
  k-nearest-neighbor distances"), used for rollout states against expert states.
- :func:`successor_features`: psi = mean over episodes of sum_t gamma^t phi(s_t).
- :func:`pairwise_distances`: mean and minimum L2 distance between the skills' psi.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

MIN_DISTANCE = 1e-2
"""Distances are clamped to this (in normalised units, so 1% of a feature's spread in the
offline data): states closer than that count as the same state. Without it, a deterministic
policy that settles (a runner waiting at its goal) repeats nearly the same state hundreds of
times, its neighbour distances go to 0 and the estimate to infinity."""


def knn_kl(p: NDArray[np.floating], q: NDArray[np.floating], k: int = 1) -> float:
    """Estimate KL(P || Q) from samples p (n, d) ~ P and q (m, d) ~ Q.

    k = 1 by default: larger k lowers the variance but biases the estimate downwards where Q
    is narrower than P (measured on two 2-D Gaussians:
    docs/results/2026-12-14-early-design-measurements.md).

    D = d/n * sum_i log(nu_k(i) / rho_k(i)) + log(m / (n - 1)), with rho_k(i) the distance from
    p_i to its k-th neighbour among the other p, nu_k(i) its k-th neighbour among q.
    """
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    n, d = p.shape
    m = q.shape[0]
    if n <= k or m < k:
        raise ValueError(f"need more than k={k} samples of each distribution (got {n}, {m})")
    rho = cKDTree(p).query(p, k=k + 1)[0][:, k]  # k+1: the nearest is the point itself
    nu = cKDTree(q).query(p, k=k)[0]
    nu = nu[:, k - 1] if nu.ndim == 2 else nu
    rho, nu = np.maximum(rho, MIN_DISTANCE), np.maximum(nu, MIN_DISTANCE)
    return float(d * np.mean(np.log(nu / rho)) + math.log(m / (n - 1)))


def successor_features(
    episodes: Sequence[NDArray[np.floating]], gamma: float
) -> NDArray[np.float64]:
    """psi = mean over episodes of sum_t gamma^t phi_t; each episode is phi (T, d) -> (d,)."""
    sums = [
        ((gamma ** np.arange(len(phi)))[:, None] * np.asarray(phi, np.float64)).sum(axis=0)
        for phi in episodes
    ]
    psi: NDArray[np.float64] = np.mean(sums, axis=0)
    return psi


def pairwise_distances(psi: NDArray[np.floating]) -> dict[str, float]:
    """Mean and minimum L2 distance over all pairs of rows of psi (Z, d)."""
    z = len(psi)
    if z < 2:
        return {"mean_pairwise": 0.0, "min_pairwise": 0.0}
    dists = [float(np.linalg.norm(psi[i] - psi[j])) for i in range(z) for j in range(i + 1, z)]
    return {"mean_pairwise": float(np.mean(dists)), "min_pairwise": float(np.min(dists))}


def identifiability(episode_features: Sequence[NDArray[np.floating]]) -> float | None:
    """Leave-one-out accuracy of a nearest-centroid classifier that tells the skill from one
    episode's feature vector. ``episode_features[z]`` is (E_z, d): one row per episode of
    skill z, already normalised. 1/|Z| is chance; None with fewer than two episodes a skill.
    """
    groups = [np.asarray(g, np.float64) for g in episode_features]
    if len(groups) < 2 or any(len(g) < 2 for g in groups):
        return None
    sums = [g.sum(axis=0) for g in groups]
    hits, total = 0, 0
    for z, g in enumerate(groups):
        for row in g:
            centroids = np.stack([
                (sums[j] - row) / (len(groups[j]) - 1) if j == z else sums[j] / len(groups[j])
                for j in range(len(groups))
            ])  # (Z, d), this episode left out of its own skill's centroid
            hits += int(np.argmin(np.linalg.norm(centroids - row, axis=1)) == z)
            total += 1
    return hits / total


def closest_pair_separation(means: NDArray[np.floating]) -> dict[str, float | list[int]]:
    """For the closest pair of skills, the largest difference in any feature between their
    rollout means (Z, d), in the units the means are given in (offline stds): how far apart
    the two most alike skills are in the feature that separates them best."""
    z = len(means)
    if z < 2:
        return {"separation": 0.0, "pair": []}
    best = min(
        ((float(np.abs(means[i] - means[j]).max()), [i, j])
         for i in range(z) for j in range(i + 1, z)),
        key=lambda t: t[0],
    )
    return {"separation": best[0], "pair": best[1]}
