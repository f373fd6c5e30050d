"""Atomic file writes: a crash or Ctrl-C never leaves a half-written file behind.

Everything npcskills writes goes to a temporary file in the destination's folder first,
is flushed to disk, and then renamed over the destination (``os.replace`` is atomic on
POSIX and Windows when both paths are on one file system). A folder that is written as a
whole (an export, an evaluation) is built beside its destination and swapped in at the end
(:func:`replaced_folder`). A write that fails because the disk is full, a file size limit
(``ulimit -f``) is hit or a name is too long is one line (:func:`os_error_reason`), and what
was there before is kept.

Paths read from files (a manifest's entries, an evaluation's pictures) go through
:func:`inside`, which keeps them inside their folder.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from npcskills.errors import UserError


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:  # type: ignore[type-arg]
    """Open a temporary file beside ``path``; on success it replaces ``path``."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise UserError(f"{short_path(path)}: cannot write here ({exc.strerror or exc})") from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        reason = os_error_reason(exc)
        if reason is None:
            raise
        kept = " (the earlier file is kept)" if os.path.exists(path) else ""
        raise UserError(f"{short_path(path)}: cannot write it: {reason}{kept}") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


WRITE_LIMITS = {
    errno.ENOSPC: "disk full or file size limit",
    errno.EFBIG: "disk full or file size limit",
    errno.EDQUOT: "disk full or file size limit (disk quota exceeded)",
    errno.ENAMETOOLONG: "file name or path too long",
}
"""The errors of the file system's limits rather than of npcskills: each becomes one line
(in :func:`atomic_open`, and for every other file access in ``npcskills.cli.main``)."""


def short_path(path: object, keep: int = 100) -> str:
    """``path`` for a message: a 4 kB path is shown by its first and last ``keep`` characters."""
    text = str(path)
    return text if len(text) <= 2 * keep + 5 else f"{text[:keep]}[...]{text[-keep:]}"


def os_error_reason(exc: BaseException) -> str | None:
    """``"disk full or file size limit (File too large)"`` for an OSError of
    :data:`WRITE_LIMITS`; None for any other error (a bug keeps its traceback)."""
    if not isinstance(exc, OSError) or exc.errno not in WRITE_LIMITS:
        return None
    return f"{WRITE_LIMITS[exc.errno]} ({exc.strerror or os.strerror(exc.errno)})"


def inside(folder: Path, name: object, where: str) -> Path:
    """``folder / name`` for a plain relative ``name`` read from a file (``where`` says which
    and what field), refused with one line when it is not a string, is absolute, climbs out
    with ``..``, or resolves outside ``folder`` through a symbolic link."""
    if not isinstance(name, str) or not name:
        raise UserError(f"{where}: {name!r:.80} is not a file name")
    relative = Path(name)
    if relative.is_absolute() or ".." in relative.parts or relative.drive:
        raise UserError(f"{where}: '{name[:200]}' leaves {folder} (only paths inside it are "
                        "read)")
    path = folder / relative
    try:
        resolved, root = path.resolve(), folder.resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise UserError(f"{where}: '{name[:200]}' cannot be resolved ({exc})") from None
    if not resolved.is_relative_to(root):
        raise UserError(f"{where}: '{name[:200]}' is a link to {resolved}, outside {folder} "
                        "(only files inside it are read)")
    return path


@contextlib.contextmanager
def replaced_folder(folder: Path, what: str) -> Iterator[Path]:
    """Build a folder that replaces ``folder`` as a whole: yields an empty temporary sibling
    to write into; on success the old ``folder`` (if any) is moved aside, the new one renamed
    in, and the old one removed; on any failure the temporary one is removed and ``folder``
    is left as it was. ``what`` names the folder in messages ("the export").

    The two renames are not one atomic step (POSIX has no portable folder exchange): a
    crash between them leaves the old folder beside it as ``.NAME.old-*``.
    """
    target = Path(folder).absolute()  # "." has no name to make a sibling of
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=parent, prefix=f".{target.name}.new-"))
        os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes 0700; give it the usual mode
    except OSError as exc:
        raise UserError(f"{short_path(folder)}: cannot write {what} here "
                        f"({exc.strerror or exc})") from None
    try:
        yield staging
        if target.exists():
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{target.name}.old-"))
            os.replace(target, old / target.name)
            try:
                os.replace(staging, target)
            except BaseException:
                os.replace(old / target.name, target)  # put the old one back
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, target)
    except UserError as exc:  # name the destination, not the temporary folder
        shutil.rmtree(staging, ignore_errors=True)
        kept = f"; the earlier {what} in {folder} is kept" if os.path.exists(folder) else ""
        raise UserError(str(exc).replace(str(staging), str(folder)) + kept) from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def ensure_writable(path: str | os.PathLike[str]) -> None:
    """Fail early, before minutes of work, if ``path`` cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a file path")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".probe")
    except OSError as exc:
        raise UserError(f"{short_path(path)}: cannot write here ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_with(path: str | os.PathLike[str], writer: Callable[[IO], None]) -> None:  # type: ignore[type-arg]
    """Let ``writer`` fill the file (e.g. ``lambda f: np.savez(f, ...)``), atomically."""
    with atomic_open(path, "wb") as f:
        writer(f)


def finite_for_json(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None: JSON has no NaN, and a figure
    that does not apply (the skill accuracy of a baseline) is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_for_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [finite_for_json(v) for v in value]
    return value


def file_sha256(path: str | os.PathLike[str]) -> str:
    """sha256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
