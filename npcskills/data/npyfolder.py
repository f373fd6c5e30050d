"""The memory-mapped dataset form: a folder of uncompressed ``.npy`` arrays and ``metadata.json``.

``DIR/observations.npy``, ``DIR/actions.npy``, ... (one file per array key of the ``.npz``
form) plus ``DIR/metadata.json``. Arrays are opened with ``np.load(mmap_mode="r",
allow_pickle=False)``: nothing is read until a row is used, so a dataset larger than memory
trains through the operating system's page cache (docs/data-formats.md).

A folder is written beside its destination under a temporary name and renamed into place
when every file is flushed, so a crash never leaves a half-written dataset behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from npcskills.data.minarifolder import minari_data_dir, minari_sha256
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text, file_sha256

METADATA = "metadata.json"
KEYS = ("observations", "actions", "next_observations", "terminals", "timeouts", "episode_ids")


def is_npy_folder(path: str | Path) -> bool:
    """A path names the folder form when it has no suffix (``collect -o data/big``) or is a
    folder already."""
    path = Path(path)
    return path.is_dir() or path.suffix == ""


def read_npy_folder(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The folder's arrays, memory-mapped read-only, and its parsed metadata."""
    path = Path(path)
    if not path.is_dir():
        raise UserError(f"{path}: no such dataset folder")
    meta_path = path / METADATA
    if not meta_path.is_file():
        raise UserError(f"{path}: missing {METADATA} (the dataset's metadata)")
    try:
        metadata = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{meta_path}: not valid JSON ({exc})") from None
    if not isinstance(metadata, dict):
        raise UserError(f"{meta_path}: must hold a JSON object")
    arrays: dict[str, np.ndarray] = {}
    for key in KEYS:
        file = path / f"{key}.npy"
        if not file.is_file():
            continue  # a missing required key is reported by the dataset's checks
        try:
            arrays[key] = np.load(file, mmap_mode="r", allow_pickle=False)
        except ValueError as exc:  # object arrays need pickle, which we never allow
            raise UserError(f"{file}: cannot read without pickle ({exc})") from None
        except OSError as exc:
            raise UserError(f"{file}: not a readable .npy file ({exc})") from None
    return arrays, metadata


class NpyFolderWriter:
    """Fill a dataset folder array by array (``array`` hands out a writable memory map, so a
    dataset larger than memory can be written in chunks), then :meth:`commit`."""

    def __init__(self, path: str | Path, metadata: Mapping[str, Any]) -> None:
        self.path = Path(path)
        self.metadata = dict(metadata)
        if self.path.exists() and not self.path.is_dir():
            raise UserError(f"{self.path}: exists and is not a dataset folder")
        parent = self.path.parent if str(self.path.parent) else Path(".")
        try:
            parent.mkdir(parents=True, exist_ok=True)
            tmp = tempfile.mkdtemp(dir=parent, prefix=f".{self.path.name}.", suffix=".tmp")
            self.tmp = Path(tmp)
        except OSError as exc:
            raise UserError(f"{self.path}: cannot write here ({exc.strerror or exc})") from None
        self._maps: list[np.memmap] = []

    def array(self, key: str, shape: tuple[int, ...], dtype: Any) -> np.memmap:
        if key not in KEYS:
            raise ValueError(f"not a dataset array: {key}")
        file = self.tmp / f"{key}.npy"
        out = np.lib.format.open_memmap(file, mode="w+", dtype=dtype, shape=shape)
        self._maps.append(out)
        return out

    def commit(self) -> None:
        for m in self._maps:
            m.flush()
        self._maps.clear()
        for file in self.tmp.iterdir():
            with open(file, "rb") as f:
                os.fsync(f.fileno())
        atomic_write_text(self.tmp / METADATA, json.dumps(self.metadata, sort_keys=True))
        old = None
        if self.path.is_dir():  # replace an older dataset: move it aside, then rename
            old = self.path.with_name(f".{self.path.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(self.path, old)
        os.replace(self.tmp, self.path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        self._maps.clear()
        shutil.rmtree(self.tmp, ignore_errors=True)


def write_npy_folder(
    path: str | Path, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]
) -> None:
    """Write in-memory ``arrays`` and ``metadata`` as a dataset folder, atomically."""
    writer = NpyFolderWriter(path, metadata)
    try:
        for key, value in arrays.items():
            writer.array(key, value.shape, value.dtype)[...] = value
        writer.commit()
    except BaseException:
        writer.abort()
        raise


def folder_sha256(path: str | Path) -> str:
    """sha256 over the folder's files (name and sha256 of each, in name order)."""
    h = hashlib.sha256()
    for file in sorted(Path(path).iterdir()):
        if file.is_file() and not file.name.startswith("."):
            h.update(f"{file.name}\0{file_sha256(file)}\n".encode())
    return h.hexdigest()


def dataset_sha256(path: str | Path) -> str:
    """The content hash of a dataset in any of its forms."""
    path = Path(path)
    if path.is_dir() and minari_data_dir(path) is not None:
        return minari_sha256(path)
    return folder_sha256(path) if path.is_dir() else file_sha256(path)
