"""Validation shared by the data files: each failure is one line naming file, field and row."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from npcskills.errors import UserError

CHUNK_ROWS = 1 << 16
"""Rows per block when a check scans a whole array: a memory-mapped dataset is never read
into memory at once (docs/data-formats.md, "Memory-mapped folder")."""


def row_blocks(n: int, size: int = CHUNK_ROWS) -> Iterator[tuple[int, int]]:
    """[start, stop) of consecutive blocks covering ``n`` rows."""
    for start in range(0, n, size):
        yield start, min(n, start + size)


def float_matrix(where: str, field: str, value: Any, columns: Sequence[str]) -> NDArray[np.float32]:
    """``value`` as a finite float32 matrix with one column per name in ``columns``.

    A memory-mapped array must already be float32 (a conversion would read it all into
    memory); it is checked block by block and returned as it is."""
    mapped = isinstance(value, np.memmap)
    arr = value if mapped else np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise UserError(f"{where}: field '{field}' must hold numbers, not dtype {arr.dtype}")
    if arr.ndim != 2:
        raise UserError(
            f"{where}: field '{field}' must be 2-D (rows, features), got shape {arr.shape}"
        )
    if arr.shape[1] != len(columns):
        raise UserError(
            f"{where}: field '{field}' has {arr.shape[1]} columns but the metadata names "
            f"{len(columns)} features"
        )
    if mapped and arr.dtype != np.float32:
        raise UserError(
            f"{where}: field '{field}' must be float32 in a memory-mapped dataset, not {arr.dtype}"
        )
    out = arr if mapped else arr.astype(np.float32)
    first: tuple[int, int] | None = None
    bad_rows = 0
    for start, stop in row_blocks(len(out)):
        bad = ~np.isfinite(out[start:stop])
        if bad.any():
            rows = bad.any(axis=1)
            bad_rows += int(rows.sum())
            if first is None:
                row, col = (int(i) for i in np.argwhere(bad)[0])
                first = (start + row, col)
    if first is not None:
        row, col = first
        raise UserError(
            f"{where}: field '{field}' row {row} column '{columns[col]}' is {arr[row, col]} "
            f"({bad_rows} rows are not finite)"
        )
    return out


def flag_vector(where: str, field: str, value: Any, length: int) -> NDArray[np.bool_]:
    """``value`` as a boolean vector of ``length`` (accepts 0/1 numbers)."""
    arr = np.asarray(value)
    if arr.shape != (length,):
        raise UserError(f"{where}: field '{field}' must have shape ({length},), got {arr.shape}")
    if arr.dtype.kind not in "biuf" or not np.isin(arr, (0, 1)).all():
        raise UserError(f"{where}: field '{field}' must hold only 0/1 or true/false")
    return arr.astype(bool)


EPISODE_ID_MAX = 2**53
"""Episode ids are integers of magnitude at most 2^53: every one of them is exact in a
float64 (a CSV's numbers), so two episodes never merge into one id (2^63 - 1 and 1e30 did)."""


def episode_vector(where: str, field: str, value: Any, length: int) -> NDArray[np.int64]:
    """Integer episode ids, one per row, each episode's rows contiguous."""
    arr = np.asarray(value)
    if arr.shape != (length,):
        raise UserError(f"{where}: field '{field}' must have shape ({length},), got {arr.shape}")
    if arr.dtype.kind not in "iu" and not (arr.dtype.kind == "f" and np.all(arr == np.round(arr))):
        raise UserError(f"{where}: field '{field}' must hold integer episode ids")
    for start, stop in row_blocks(length):
        block = arr[start:stop]
        outside = (block > EPISODE_ID_MAX) | (block < -EPISODE_ID_MAX)
        if outside.any():
            row = start + int(np.flatnonzero(outside)[0])
            raise UserError(f"{where}: field '{field}' row {row}: episode id {arr[row]!r} is "
                            f"outside [-2^53, 2^53] (ids must be exact in float64)")
    ids = arr.astype(np.int64)
    starts = np.flatnonzero(np.diff(ids) != 0) + 1
    block_ids = ids[np.concatenate([[0], starts])] if length else ids
    if len(np.unique(block_ids)) != len(block_ids):
        seen: set[int] = set()
        for start, ep in zip(np.concatenate([[0], starts]), block_ids):
            if int(ep) in seen:
                raise UserError(
                    f"{where}: field '{field}' row {int(start)}: episode {int(ep)} resumes after "
                    "another episode (each episode's rows must be contiguous)"
                )
            seen.add(int(ep))
    return ids


def name_list(where: str, field: str, value: Any, expected_len: int | None = None) -> list[str]:
    """A list of distinct, non-empty feature names (checked in linear time: a CSV of 100,006
    columns took minutes when each name was counted in the whole list)."""
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise UserError(f"{where}: field '{field}' must be a list of non-empty strings")
    seen: set[str] = set()
    for name in value:
        if name in seen:
            raise UserError(f"{where}: field '{field}' names {name!r:.80} more than once")
        seen.add(name)
    if expected_len is not None and len(value) != expected_len:
        raise UserError(f"{where}: field '{field}' has {len(value)} names, expected {expected_len}")
    return list(value)


def is_number(value: Any) -> bool:
    """An int or float that is not a bool (JSON and YAML ``true`` load as Python's 1)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


CONTROL_DT_MIN = 1e-4
"""The shortest control step: Unity's smallest Fixed Timestep (0.0001 s); a rate above 10 kHz
is no game's, and 1e-320 s made the engine kits' tick rate an overflow."""
CONTROL_DT_MAX = 3600.0
ACTION_BOUND_MAX = 1e9
"""The largest magnitude of an action bound: float32 (the assets' type) holds the bounds, their
range and their midpoint exactly enough for the parity check; 1e39 is infinite in float32."""


def control_dt(where: str, value: Any, field: str = "metadata.control_dt") -> float:
    """Seconds between rows: a number in [1e-4, 3600] (not a bool, not Infinity)."""
    if not is_number(value) or not CONTROL_DT_MIN <= value <= CONTROL_DT_MAX:
        raise UserError(
            f"{where}: field '{field}' must be seconds between rows, a number in "
            f"[{CONTROL_DT_MIN:g}, {CONTROL_DT_MAX:g}], got {value!r}"
        )
    return float(value)


def require(where: str, mapping: dict[str, Any], keys: Sequence[str], what: str) -> None:
    missing = [k for k in keys if k not in mapping]
    if missing:
        raise UserError(f"{where}: {what} is missing '{missing[0]}'")
