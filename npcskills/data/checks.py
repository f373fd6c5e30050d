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


def episode_vector(where: str, field: str, value: Any, length: int) -> NDArray[np.int64]:
    """Integer episode ids, one per row, each episode's rows contiguous."""
    arr = np.asarray(value)
    if arr.shape != (length,):
        raise UserError(f"{where}: field '{field}' must have shape ({length},), got {arr.shape}")
    if arr.dtype.kind not in "iu" and not (arr.dtype.kind == "f" and np.all(arr == np.round(arr))):
        raise UserError(f"{where}: field '{field}' must hold integer episode ids")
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
    """A list of distinct, non-empty feature names."""
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise UserError(f"{where}: field '{field}' must be a list of non-empty strings")
    dupes = sorted({v for v in value if value.count(v) > 1})
    if dupes:
        raise UserError(f"{where}: field '{field}' names {dupes[0]!r} more than once")
    if expected_len is not None and len(value) != expected_len:
        raise UserError(f"{where}: field '{field}' has {len(value)} names, expected {expected_len}")
    return list(value)


def is_number(value: Any) -> bool:
    """An int or float that is not a bool (JSON and YAML ``true`` load as Python's 1)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


CONTROL_DT_MAX = 3600.0


def control_dt(where: str, value: Any, field: str = "metadata.control_dt") -> float:
    """Seconds between rows: a finite number in (0, 3600] (not a bool, not Infinity)."""
    if not is_number(value) or not 0 < value <= CONTROL_DT_MAX:
        raise UserError(
            f"{where}: field '{field}' must be seconds between rows, a number in "
            f"(0, {CONTROL_DT_MAX:g}], got {value!r}"
        )
    return float(value)


def require(where: str, mapping: dict[str, Any], keys: Sequence[str], what: str) -> None:
    missing = [k for k in keys if k not in mapping]
    if missing:
        raise UserError(f"{where}: {what} is missing '{missing[0]}'")
