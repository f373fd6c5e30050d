"""Observation history: the last k frames of a policy's features, stacked the ML-Agents way.

A skill with ``history: k`` reads ``[o_{t-k+1}, ..., o_{t-1}, o_t]``, each ``o`` the frame of
its ``policy_features``, flattened oldest first into one ``k * P`` vector; before an episode's
first frame the missing frames are zeros in the character's units. This is Unity ML-Agents'
*Stacked Vectors* (``StackingSensor``: "consecutive observations are stored left-to-right
... ``| t = now - 3 | t = now - 2 | t = now - 1 | t = now |``", and ``Reset()`` zeroes the
buffer, which the agent calls when an episode ends; docs/asset-format.md, "Observation
history"), so an asset behaves the same whether the engine or npcskills stacks.

One piece of code per idea: the offline gather that training and the export's parity
sample use (:func:`frame_rows`), the per-NPC online stack the runtime, the evaluation and
the demo use (:class:`ObservationHistory`), and the names of the stacked columns
(:func:`stacked_names`). numpy only: :mod:`npcskills.runtime` imports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

HISTORY_MAX = 16
"""The largest ``history`` a config may ask for (docs/training.md)."""


def stacked_names(frame_names: Sequence[str], history: int) -> list[str]:
    """The names of the ``history * P`` input columns, oldest frame first: ``name@t-2``,
    ``name@t-1``, then the current frame's plain ``name`` (so ``history`` 1 gives the frame
    names themselves)."""
    return [
        name if lag == 0 else f"{name}@t-{lag}"
        for lag in range(history - 1, -1, -1)
        for name in frame_names
    ]


def episode_steps(episode_ids: NDArray[Any]) -> NDArray[np.int64]:
    """(N,) each row's step within its episode (0 at the first row); rows of an episode are
    contiguous and in time order (docs/data-formats.md)."""
    ids = np.asarray(episode_ids)
    n = len(ids)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])  # first row of each episode
    start_of_row = starts[np.searchsorted(starts, np.arange(n), side="right") - 1]
    steps: NDArray[np.int64] = (np.arange(n) - start_of_row).astype(np.int64)
    return steps


def frame_rows(
    rows: NDArray[np.integer[Any]], steps: NDArray[np.int64], history: int
) -> NDArray[np.int64]:
    """The offline rows whose frames make up each row's stack: ``rows.shape + (history,)``,
    oldest first, the last entry the row itself; ``-1`` where the frame lies before the
    episode's start (a zero frame). ``steps`` is :func:`episode_steps` of the data."""
    rows = np.asarray(rows, dtype=np.int64)
    lags = np.arange(history - 1, -1, -1, dtype=np.int64)  # (k,): k-1 ... 0
    source = rows[..., None] - lags  # (..., k)
    inside = steps[rows][..., None] >= lags
    out: NDArray[np.int64] = np.where(inside, source, -1)
    return out


def stack_offline(
    observations: NDArray[np.float32], columns: NDArray[np.int64], rows: NDArray[np.int64],
    steps: NDArray[np.int64], history: int,
) -> NDArray[np.float32]:
    """The raw stacked inputs ``(R, history * P)`` of offline ``rows``: each row's last
    ``history`` frames of ``columns``, zeros before its episode's start."""
    source = frame_rows(rows, steps, history)  # (R, k)
    frames = observations[np.maximum(source, 0)[..., None], columns]  # (R, k, P)
    frames = np.where(source[..., None] >= 0, frames, 0.0).astype(np.float32)
    return frames.reshape(len(rows), history * len(columns))


class ObservationHistory:
    """The last ``history`` frames of each of ``npcs`` NPCs, zero-filled at the start.

    :meth:`push` appends each NPC's current frame and returns its stack, oldest first;
    :meth:`reset` zero-fills the stacks of NPCs whose episode starts again (ML-Agents'
    ``StackingSensor.Reset``)."""

    def __init__(self, npcs: int, history: int, frame_dim: int) -> None:
        if npcs < 0 or history < 1:
            raise ValueError(f"npcs must be >= 0 and history >= 1, got {npcs}, {history}")
        self.history, self.frame_dim = history, frame_dim
        self.frames = np.zeros((npcs, history, frame_dim), dtype=np.float32)  # (N, k, P)

    @property
    def npcs(self) -> int:
        return len(self.frames)

    def reset(self, npcs: Sequence[int] | NDArray[np.integer[Any]] | None = None) -> None:
        """Zero-fill every NPC's stack (``npcs`` None) or those listed."""
        if npcs is None:
            self.frames[...] = 0.0
        else:
            self.frames[np.asarray(npcs, dtype=np.int64)] = 0.0

    def push(
        self, frames: NDArray[np.float32], npcs: Sequence[int] | NDArray[np.integer[Any]] | None
    ) -> NDArray[np.float32]:
        """Append ``frames`` ``(B, P)`` as the current frame of NPCs ``npcs`` (None: all, in
        order) and return their stacks ``(B, history * P)``."""
        rows = np.arange(self.npcs) if npcs is None else np.asarray(npcs, dtype=np.int64)
        stack = self.frames[rows]  # (B, k, P), a copy
        stack[:, :-1] = stack[:, 1:]
        stack[:, -1] = frames
        self.frames[rows] = stack
        out: NDArray[np.float32] = stack.reshape(len(rows), self.history * self.frame_dim)
        return out
