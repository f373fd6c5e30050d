"""Training inputs read row by row from the dataset's arrays, never copied whole.

The trainer touches the offline data in two ways only: minibatch gathers by row index, and
full-dataset passes (ratios, KL estimates, rewards) in chunks. :class:`Rows` offers exactly
those two, over a source array that may be a memory map (docs/data-formats.md): each read
converts just the rows it returns (normalisation, a feature subset, the absorbing-state
flag), so the trainer's memory scales with the networks and the chunk size, not with N.
An in-memory ``.npz`` dataset is normalised once instead (:func:`scaled`), the same numbers
bit for bit, so a gather is only an index.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor


@dataclass(frozen=True)
class Rows:
    """Row ``i < N`` is ``((source[i] - shift) / scale)[columns]`` (plus a 0 flag column when
    ``absorbing`` is set; no shift and scale: the source's values); with ``absorbing``
    [W + 1], one more row, ``N``, is the absorbing state, and rows flagged in ``redirect`` [N]
    read as that row instead (a terminal transition's next state). Only the columns asked
    for are scaled, per read."""

    source: NDArray[np.float32]  # (N, D0), an ndarray or a read-only np.memmap
    shift: NDArray[np.float32] | None = None  # (D0,)
    scale: NDArray[np.float32] | None = None  # (D0,)
    columns: NDArray[np.int64] | None = None  # (W,) of the source's columns, None: all
    absorbing: Tensor | None = None  # [W + 1]: features 0, flag 1
    redirect: NDArray[np.bool_] | None = None  # (N,) rows that read as the absorbing row

    @property
    def n(self) -> int:
        """Rows backed by the source (the absorbing row excluded)."""
        return int(self.source.shape[0])

    def __len__(self) -> int:
        return self.n + (0 if self.absorbing is None else 1)

    @property
    def width(self) -> int:
        base = int(self.source.shape[1]) if self.columns is None else len(self.columns)
        return base + (0 if self.absorbing is None else 1)

    def select(self, columns: NDArray[np.int64]) -> Rows:
        """The same rows, only ``columns`` of the transformed features (before any flag)."""
        assert self.absorbing is None, "select columns before adding the absorbing state"
        picked = columns if self.columns is None else self.columns[columns]
        return replace(self, columns=np.asarray(picked, dtype=np.int64))

    def with_absorbing(self, redirect: NDArray[np.bool_] | None = None) -> Rows:
        """These rows with a flag column (0) and the absorbing row (features 0, flag 1)
        appended; ``redirect`` [N] marks rows that read as the absorbing row."""
        absorbing = torch.zeros(self.width + 1)
        absorbing[-1] = 1.0
        return replace(self, absorbing=absorbing, redirect=redirect)

    def _read(self, rows: NDArray[np.int64] | slice) -> Tensor:
        """[rows, width] for source rows (all < N); a slice reads a memory map fastest."""
        block = self.source[rows]
        shift, scale = self.shift, self.scale
        if self.columns is not None:
            block = block[:, self.columns]
            if shift is not None and scale is not None:
                shift, scale = shift[self.columns], scale[self.columns]
        if shift is not None and scale is not None:
            block = ((block - shift) / scale).astype(np.float32)
        out = torch.from_numpy(np.ascontiguousarray(block, dtype=np.float32))
        if self.absorbing is None:
            return out
        out = torch.cat([out, torch.zeros(len(out), 1)], dim=1)
        if self.redirect is not None:
            out[torch.from_numpy(self.redirect[rows])] = self.absorbing
        return out

    def gather(self, idx: Tensor) -> Tensor:
        """Rows ``idx`` (any shape, int64) -> [*idx.shape, width]."""
        flat = idx.reshape(-1).numpy()
        real = flat < self.n
        if real.all():
            out = self._read(flat)
        else:
            assert self.absorbing is not None, "row index past the data"
            out = self.absorbing.expand(len(flat), -1).clone()
            picked = np.flatnonzero(real)
            if len(picked):
                out[torch.from_numpy(picked)] = self._read(flat[picked])
        return out.reshape(*idx.shape, self.width)

    def tensor(self) -> Tensor:
        """Every row at once, [len, width]: for small data only (tests, benchmarks); the
        trainer itself never calls it."""
        return torch.cat(list(self.chunks(max(1, len(self)))))

    def chunks(self, size: int, rows: Tensor | None = None) -> Iterator[Tensor]:
        """Consecutive blocks of at most ``size`` rows, [<=size, width]: every row in order
        (the absorbing row last), or ``rows`` [H] in their order."""
        if rows is not None:
            for start in range(0, len(rows), size):
                yield self.gather(rows[start : start + size])
            return
        for start in range(0, self.n, size):
            yield self._read(slice(start, min(self.n, start + size)))
        if self.absorbing is not None:
            yield self.absorbing[None]


def scaled(source: NDArray[np.float32], shift: NDArray[np.float32],
           scale: NDArray[np.float32]) -> Rows:
    """``(source - shift) / scale`` in float32 as Rows (the normalisation, the action
    scaling): computed once for an array in memory, per read for a memory map."""
    if isinstance(source, np.memmap):
        return Rows(source, shift, scale)
    return Rows(((np.asarray(source) - shift) / scale).astype(np.float32))


def in_chunks(x: Tensor | Rows, size: int) -> Iterator[Tensor]:
    """Blocks of at most ``size`` rows of a tensor or of :class:`Rows`."""
    if isinstance(x, Rows):
        yield from x.chunks(size)
    else:
        for start in range(0, len(x), size):
            yield x[start : start + size]
