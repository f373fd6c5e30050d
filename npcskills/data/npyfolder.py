"""The memory-mapped dataset form: a folder of uncompressed ``.npy`` arrays and ``metadata.json``.

``DIR/observations.npy``, ``DIR/actions.npy``, ... (one file per array key of the ``.npz``
form) plus ``DIR/metadata.json``. Arrays are opened with ``np.load(mmap_mode="r",
allow_pickle=False)``: nothing is read until a row is used, so a dataset larger than memory
trains through the operating system's page cache (docs/data-formats.md).

A folder is written beside its destination under a temporary name and renamed into place
when every file is flushed, so a crash never leaves a half-written dataset behind. Only a
folder npcskills wrote is replaced that way (:func:`check_replaceable`): ``collect -o DIR``
into a folder of other files is refused, never emptied.

Each array's header is read and its size checked against the file's before it is mapped,
and the files are opened in place (not through a symbolic link). A file cut short while a
command reads it cannot be caught by numpy (the kernel stops the process with SIGBUS):
:func:`report_sigbus` makes that one line, naming the folder, instead of a silent death.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from npcskills.data.minarifolder import minari_data_dir, minari_sha256
from npcskills.errors import UserError
from npcskills.fileio import (
    atomic_write_text,
    file_sha256,
    open_for_reading,
    short_path,
)
from npcskills.untrusted import read_json

METADATA = "metadata.json"
KEYS = ("observations", "actions", "next_observations", "terminals", "timeouts", "episode_ids")
WRITER_KEY = "npcskills_version"
"""The metadata key ``npcskills collect`` writes: it marks a folder the tool may replace."""
NPY_HEADER_MAX = 10_000
"""The longest ``.npy`` header read (numpy's own safety limit, ``max_header_size``)."""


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
    if not os.path.lexists(meta_path):
        raise UserError(f"{path}: missing {METADATA} (the dataset's metadata)")
    metadata = read_json(meta_path, follow=False)
    if not isinstance(metadata, dict):
        raise UserError(f"{meta_path}: must hold a JSON object")
    arrays: dict[str, np.ndarray] = {}
    for key in KEYS:
        file = path / f"{key}.npy"
        if not os.path.lexists(file):
            continue  # a missing required key is reported by the dataset's checks
        arrays[key] = map_npy(file)
    report_sigbus(path)
    return arrays, metadata


def map_npy(file: Path) -> np.ndarray:
    """A ``.npy`` file memory-mapped read-only, after its header is read and the file's size
    checked against the shape it states (a truncated file is one line, not numpy's "mmap
    length is greater than file size"); object arrays (which need pickle) are refused."""
    with open_for_reading(file, follow=False) as f:
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(
                    f, max_header_size=NPY_HEADER_MAX)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(
                    f, max_header_size=NPY_HEADER_MAX)
            else:
                raise ValueError(f".npy format version {version[0]}.{version[1]} is not read")
        except ValueError as exc:
            detail = " ".join(str(exc).split())
            if "is large and may not be safe" in detail:
                detail = f"its header is longer than {NPY_HEADER_MAX} bytes"
            raise UserError(f"{file}: not a readable .npy file ({detail[:200]})") from None
        if dtype.hasobject:
            raise UserError(f"{file}: holds Python objects ({dtype}), which need pickle; "
                            "npcskills never unpickles")
        offset = f.tell()
        expected = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        size = os.fstat(f.fileno()).st_size
        if size < expected:
            raise UserError(f"{file}: truncated: {size} bytes, its header says {expected} "
                            f"(shape {shape}, {dtype})")
        if expected == offset:  # nothing to map
            return np.zeros(shape, dtype=dtype)
        return np.memmap(f, dtype=dtype, mode="r", offset=offset, shape=shape,
                         order="F" if fortran else "C")


_MAPPED: list[str] = []
_SIGBUS_HANDLER: list[Any] = []  # the installed ctypes callback, kept alive


def report_sigbus(folder: Path) -> None:
    """From now on, a SIGBUS (a memory-mapped file cut short or removed while it is read)
    ends the process with one line naming the dataset folders mapped, exit 2, instead of
    the kernel's silent kill. POSIX only; installed once per process."""
    if str(folder) not in _MAPPED:
        _MAPPED.append(str(folder))
    if _SIGBUS_HANDLER or not hasattr(signal, "SIGBUS") or sys.platform == "win32":
        return

    def on_sigbus(signum: int) -> None:  # runs in the faulting thread: write and leave
        names = ", ".join(short_path(m) for m in _MAPPED)
        os.write(2, (f"error: {names}: a memory-mapped dataset file was cut short or removed "
                     "while in use (SIGBUS); leave a dataset folder unchanged while npcskills "
                     "reads it\n").encode("utf-8", "replace"))
        os._exit(2)

    callback = ctypes.CFUNCTYPE(None, ctypes.c_int)(on_sigbus)
    libc = ctypes.CDLL(None)
    libc.signal.restype = ctypes.c_void_p
    libc.signal.argtypes = [ctypes.c_int, ctypes.c_void_p]
    libc.signal(int(signal.SIGBUS), ctypes.cast(callback, ctypes.c_void_p))
    _SIGBUS_HANDLER.append(callback)


def check_replaceable(path: str | Path) -> None:
    """Writing a dataset folder at ``path`` replaces it whole: allowed where nothing is,
    into an empty folder, or over a dataset folder npcskills wrote (the dataset's files and
    nothing else, its metadata carrying ``npcskills_version``). Anything else is refused in
    one line: ``collect -o mydir`` must never empty a folder of other files."""
    path = Path(path)
    if not os.path.lexists(path):
        return
    if path.is_symlink():
        raise UserError(f"{path}: is a symbolic link; a dataset folder is written in place, "
                        "not through a link (give the folder itself)")
    if not path.is_dir():
        raise UserError(f"{path}: exists and is not a dataset folder")
    here = Path.cwd().resolve()
    if path.resolve() == here or path.resolve() in here.parents:
        raise UserError(f"{path}: is the current folder (or holds it); a dataset folder is "
                        "replaced whole, so give a new folder's name (e.g. -o data/runner)")
    names = sorted(p.name for p in path.iterdir())
    if not names:
        return
    ours = {f"{k}.npy" for k in KEYS} | {METADATA}
    others = [n for n in names if n not in ours]
    written = False
    if not others and METADATA in names:
        try:
            written = WRITER_KEY in read_json(path / METADATA, follow=False)
        except (UserError, TypeError):
            written = False
    if not written:
        shown = f" ({others[0]!r}{' and more' if len(others) > 1 else ''})" if others else ""
        raise UserError(f"{path}: holds files that are not a dataset npcskills wrote{shown}; a "
                        "dataset folder is replaced whole, so give a new or empty folder, or "
                        "an earlier collection's")


class NpyFolderWriter:
    """Fill a dataset folder array by array (``array`` hands out a writable memory map, so a
    dataset larger than memory can be written in chunks), then :meth:`commit`."""

    def __init__(self, path: str | Path, metadata: Mapping[str, Any]) -> None:
        self.path = Path(path)
        self.metadata = dict(metadata)
        check_replaceable(self.path)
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
        check_replaceable(self.path)  # again: the folder may have changed while collecting
        old = None
        if os.path.lexists(self.path):  # replace an older dataset: move it aside, then rename
            old = Path(tempfile.mkdtemp(dir=self.tmp.parent, prefix=f".{self.path.name}.old-"))
            os.replace(self.path, old / self.path.name)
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
