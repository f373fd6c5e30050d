"""Whether the expert features single out the expert: a label-free check of the ratios.

The expert's ratios eta_E can only favour the offline episodes that look like the expert
through what the expert features show. Where those features cannot tell the expert's gait
from other players' (forward speed alone, with other gaits at that speed), the ratios spread
over every such episode, and the skills clone a blend (docs/method.md, "Policy
extraction"). With no labels, this module finds the offline episodes that look most like the
expert by *everything the traces carry* (which is more than the expert features, where a
studio records the whole state): each episode's median distance from its states to the
nearest trace state, in the offline data's standard deviations. The share of eta_E's weight
those nearest episodes get, over their share of the rows, is the **lift**: about 1 means the
ratios cannot tell them from the rest; a discriminator that singles out the expert gives them
many times their share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

NEAREST_SHARE = 0.1
"""The share of the offline episodes (nearest to the traces first) whose weight is judged."""
MAX_TRACE_STATES, MAX_OFFLINE_ROWS = 4_000, 100_000
"""Evenly spaced subsamples that the nearest-neighbour distances use. The quadruped demo's
figure (48 trace features, 5,010 trace states, 54,613 rows) took 11.1 s of every training
with a k-d tree and no trace cap; 3.0 s at these caps by brute force, the lift the same to
three places (1.106). At the caps before (20,000 and 200,000), random points in 48
dimensions took 374 s with a k-d tree."""
KD_TREE_MAX_FEATURES = 8
"""Up to this many trace features a k-d tree finds the nearest trace state fastest (the
runner's 6, at the caps: 0.09 s against 0.58 s by brute force); above it the tree visits
nearly every point, and a blocked brute force is faster (the walker's 27 and the
quadruped's 48: 2.5 and 1.2 s against 5.4 and 6.9 s, a training beside it). Both exact."""
BLOCK_ROWS = 2048
"""Offline rows per block of the brute force (a 2048 x 4000 float64 block is 66 MB)."""
NEAR_CHANCE = 0.6
"""An expert-vs-offline accuracy under this is near chance (0.5)."""
NEAR_CHANCE_STEPS = 200
"""The fewest discriminator steps whose near-chance accuracy is blamed on the features: a
shorter fit (the tests' 20 steps) may simply not have learnt yet. The default is 500."""
INDISTINCT_KL = 0.05
"""An ``offline_kl_to_expert`` (nats) under this: the offline data, weighted uniformly, are
already the expert's distribution as the expert features see it."""


@dataclass(frozen=True)
class Singling:
    """How much the expert's ratios favour the episodes that look most like the traces: a
    figure to read, not a verdict. It warned under 2 until measured on the shipped demos,
    which all train skills that move at lifts of 1.09-1.40, while HalfCheetah's skills stood
    still at 2.08 (docs/results/2026-12-21-profile-seeds-and-warnings.md)."""

    features: tuple[str, ...]  # the trace features the distances are in
    episodes: int  # the nearest episodes judged
    row_share: float  # their share of the offline rows
    weight_share: float  # their share of eta_E's weight
    lift: float  # weight_share / row_share

    def line(self) -> str:
        return (f"the expert ratios give the {self.episodes} offline episodes that look most "
                f"like the traces (by {len(self.features)} trace features) {self.weight_share:.1%}"
                f" of their weight for {self.row_share:.1%} of the rows (lift {self.lift:.2f})")


def indistinct(accuracy: float, offline_kl: float, steps: int) -> str | None:
    """The warning when the expert features cannot single out the expert at all, else None.

    Both of the state discriminator's figures must say so: its expert-vs-offline accuracy
    near chance (after a fit of :data:`NEAR_CHANCE_STEPS` or more) *and* the uniform weights'
    KL to the expert under :data:`INDISTINCT_KL`. Either alone is no verdict: the shipped
    demos hold other players at the expert's pace by design, and measured 0.57-0.67 accuracy
    with 0.15-0.34 nats while their skills moved; traces that are the offline data's own
    states measure 0.50 and 0.001."""
    if steps < NEAR_CHANCE_STEPS or not accuracy < NEAR_CHANCE or not offline_kl < INDISTINCT_KL:
        return None
    return (f"expert vs offline accuracy {accuracy:.3f} is near chance (0.5; under "
            f"{NEAR_CHANCE}) and the offline data weighted uniformly are already "
            f"{offline_kl:.3f} nats from the expert (under {INDISTINCT_KL}): the expert features "
            "cannot tell the expert's play from the rest, so the imitation constraint holds "
            "whatever the skills clone. Try richer features.expert (more of what the traces "
            "carry: joint angles and velocities, not only the speed) or more expert episodes "
            "in the offline data")


def _even(n: int, most: int) -> NDArray[np.int64]:
    return np.unique(np.linspace(0, n - 1, min(n, most)).astype(np.int64))


def nearest_distances(points: NDArray[np.floating], queries: NDArray[np.floating]
                      ) -> NDArray[np.float64]:
    """[Q]: each query's Euclidean distance to its nearest point ([P, D] and [Q, D]), exact:
    a k-d tree in few dimensions, else blocks of ``|q|^2 + |p|^2 - 2 q.p`` in float64
    (:data:`KD_TREE_MAX_FEATURES`)."""
    if points.shape[1] <= KD_TREE_MAX_FEATURES:
        distance, _ = cKDTree(points).query(queries, k=1)
        return np.asarray(distance, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    p_sq = np.einsum("ij,ij->i", p, p)
    out = np.empty(len(queries))
    for start in range(0, len(queries), BLOCK_ROWS):
        q = np.asarray(queries[start : start + BLOCK_ROWS], dtype=np.float64)
        d2 = (p_sq[None, :] - 2.0 * (q @ p.T)).min(axis=1) + np.einsum("ij,ij->i", q, q)
        out[start : start + len(q)] = np.sqrt(np.maximum(d2, 0.0))
    return out


def singling(
    observations: NDArray[np.float32], episode_ids: NDArray[np.int64], columns: NDArray[np.int64],
    mean: NDArray[np.float32], std: NDArray[np.float32], trace_states: NDArray[np.float32],
    log_eta_expert: NDArray[np.float32], features: tuple[str, ...],
) -> Singling | None:
    """The lift of the :data:`NEAREST_SHARE` episodes nearest the traces; ``columns`` are the
    dataset's columns of the trace states' ``features``, ``log_eta_expert`` [N] the expert
    ratios of every row. None when there are too few episodes to judge (under 10)."""
    ids = np.asarray(episode_ids)
    episodes, inverse = np.unique(ids, return_inverse=True)
    if len(episodes) < 10:
        return None
    scale = np.where(std[columns] > 0, std[columns], 1.0)
    traces = (trace_states[_even(len(trace_states), MAX_TRACE_STATES)] - mean[columns]) / scale
    rows = _even(len(ids), MAX_OFFLINE_ROWS)
    offline = (np.asarray(observations[rows])[:, columns] - mean[columns]) / scale
    distance = nearest_distances(traces, offline)
    per_episode = np.full(len(episodes), np.inf)
    for e in np.unique(inverse[rows]):
        per_episode[e] = float(np.median(distance[inverse[rows] == e]))
    count = max(1, int(round(NEAREST_SHARE * len(episodes))))
    nearest = np.argsort(per_episode, kind="stable")[:count]
    in_nearest = np.isin(inverse, nearest)  # (N,)
    eta = np.array(log_eta_expert, dtype=np.float64)  # (N,), then in place (80 MB at 10M)
    eta -= np.max(log_eta_expert)
    np.exp(eta, out=eta)
    row_share = float(in_nearest.mean())
    weight_share = float(eta[in_nearest].sum() / eta.sum())
    return Singling(features, count, row_share, weight_share, weight_share / row_share)
