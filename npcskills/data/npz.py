"""Reading and writing ``.npz`` files without pickle.

Metadata travels as a JSON string in the ``metadata`` key, so ``np.load(path,
allow_pickle=False)`` reads every file npcskills writes, and a file that would need pickle
(object arrays) is refused instead of executed.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from npcskills.errors import UserError
from npcskills.fileio import atomic_write_with, not_a_file
from npcskills.untrusted import loads_json


def read_npz(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays of an ``.npz`` file and its parsed ``metadata`` JSON."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a .npz file")
    problem = not_a_file(path)
    if problem is not None:
        raise UserError(f"{path}: {problem}")
    check_is_zip(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:
        detail = " ".join(str(exc).split())
        if "allow_pickle" in detail:  # object arrays need pickle, which we never allow
            raise UserError(f"{path}: cannot read without pickle ({detail[:200]})") from None
        if "is large and may not be safe" in detail:
            detail = "an array's header is longer than numpy reads safely (10000 bytes)"
        raise UserError(f"{path}: not a readable .npz file ({detail[:200]})") from None
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise UserError(f"{path}: not a readable .npz file ({exc})") from None
    if "metadata" not in arrays:
        raise UserError(f"{path}: missing key 'metadata' (a JSON string)")
    raw = arrays.pop("metadata")
    metadata = loads_json(str(raw[()]) if raw.ndim == 0 else str(raw),
                          f"{path}: field 'metadata'")
    if not isinstance(metadata, dict):
        raise UserError(f"{path}: field 'metadata' must be a JSON object")
    return arrays, metadata


def check_is_zip(path: Path) -> None:
    """An ``.npz`` is a zip archive; anything else np.load would take for a pickle, and its
    message ("pickled data") would mislead."""
    if not zipfile.is_zipfile(path):
        raise UserError(
            f"{path}: not an .npz file (an .npz is a zip archive of arrays; this is not a zip)"
        )


def write_npz(path: str | Path, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
    """Write ``arrays`` plus ``metadata`` (as JSON) to ``path``, atomically, compressed."""
    payload: dict[str, Any] = dict(arrays, metadata=np.array(json.dumps(metadata, sort_keys=True)))
    atomic_write_with(path, lambda f: _savez_deterministic(f, payload))


def _savez_deterministic(file: Any, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed`` with a fixed member timestamp: numpy stamps each member with
    the current time, so the same arrays written twice differ in bytes; a replayed
    recording (``npcskills record --inputs``) must give the very same file."""
    with zipfile.ZipFile(file, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as z:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with z.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
