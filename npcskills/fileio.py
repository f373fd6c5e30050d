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

No file is written through a symbolic link: an atomic write renames over the link (the
link is replaced, its target never opened), and the files opened in place (``train.log``,
``train.lock``) are opened with ``O_NOFOLLOW`` (:func:`open_appending`,
:func:`open_lock_file`), so a link planted in a run folder is refused in one line instead
of truncating or growing the file it points at. The files a folder's reader must find
inside it (a run's, an export's, a dataset folder's) are opened the same way
(:func:`open_for_reading` with ``follow=False``). Every open is non-blocking and checks
that it got a regular file, so a named pipe or a device is named as what it is instead of
hanging the command (:func:`not_a_file`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO

from npcskills.errors import UserError

try:
    import fcntl  # POSIX; Windows has neither flock nor O_NONBLOCK (docs/training.md)
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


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
    except Exception as exc:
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
    :data:`WRITE_LIMITS`, or for an error raised while one was being handled (torch.save's
    zip writer, closing after the OSError of a write, raises ``RuntimeError: unexpected
    pos``, the OSError its context); None for any other error (a bug keeps its traceback)."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        if isinstance(cause, OSError) and cause.errno in WRITE_LIMITS:
            return f"{WRITE_LIMITS[cause.errno]} ({cause.strerror or os.strerror(cause.errno)})"
        cause = cause.__cause__ or cause.__context__
    return None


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
    with open_for_reading(path) as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# -- opening files in place: no link followed, nothing but a regular file ----------------------
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_KINDS = (
    (stat.S_ISDIR, "is a folder, not a file"),
    (stat.S_ISFIFO, "is a named pipe (FIFO), not a file"),
    (stat.S_ISCHR, "is a character device, not a file"),
    (stat.S_ISBLK, "is a block device, not a file"),
    (stat.S_ISSOCK, "is a socket, not a file"),
)


def _kind(mode: int) -> str | None:
    """What a file of ``mode`` is, for a message; None for a regular file."""
    for test, words in _KINDS:
        if test(mode):
            return words
    return None if stat.S_ISREG(mode) else "is not a regular file"


def not_a_file(path: str | os.PathLike[str], missing: str = "no such file") -> str | None:
    """Why ``path`` cannot be read as a file, in words (``missing`` when nothing is there,
    "is a named pipe (FIFO), not a file", "is a symbolic link that loops"), or None for a
    regular file (a link to one included). Never opens it, so a FIFO cannot hang the caller."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        words = _open_error(Path(path), exc, follow=True)
        return missing if words == "no such file" else words
    return _kind(mode)


def _open_error(path: Path, exc: OSError, follow: bool) -> str:
    if exc.errno == errno.ELOOP:
        if not follow and os.path.islink(path):
            return ("is a symbolic link; npcskills opens the files of its folders only in "
                    "place, never through a link (remove the link)")
        return "is a symbolic link that loops (or a chain of links too long to follow)"
    if exc.errno == errno.ENOENT:
        return "no such file" if not os.path.islink(path) else "is a link to nothing (dangling)"
    if exc.errno == errno.ENOTDIR:
        return "no such file (a part of the path is not a folder)"
    if exc.errno == errno.EISDIR:
        return "is a folder, not a file"
    if exc.errno == errno.ENXIO:  # O_WRONLY | O_NONBLOCK on a FIFO without a reader
        return "is a named pipe (FIFO), not a file"
    reason = os_error_reason(exc)
    return reason or (exc.strerror or str(exc))


def _open_regular(path: Path, flags: int, follow: bool, mode: int = 0o644) -> int:
    """``os.open`` with ``O_NONBLOCK`` (a FIFO does not hang it), ``O_NOFOLLOW`` unless
    ``follow``, and the result checked to be a regular file; UserError naming the path."""
    if not follow and not _NOFOLLOW and os.path.islink(path):  # Windows: no O_NOFOLLOW
        raise UserError(f"{short_path(path)}: {_open_error(path, OSError(errno.ELOOP, ''), False)}")
    try:
        fd = os.open(path, flags | _NONBLOCK | _CLOEXEC | (0 if follow else _NOFOLLOW), mode)
    except OSError as exc:
        raise UserError(f"{short_path(path)}: {_open_error(path, exc, follow)}") from None
    kind = _kind(os.fstat(fd).st_mode)
    if kind is not None:
        os.close(fd)
        raise UserError(f"{short_path(path)}: {kind}")
    if _NONBLOCK and fcntl is not None:
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~_NONBLOCK)
    return fd


def open_for_reading(path: str | os.PathLike[str], *, follow: bool = True) -> BinaryIO:
    """``path`` opened for reading in binary: a regular file (a FIFO, a device or a folder
    is refused in one line naming it), and with ``follow=False`` not a symbolic link (the
    files a folder's reader must find inside that folder)."""
    fd = _open_regular(Path(path), os.O_RDONLY, follow)
    return os.fdopen(fd, "rb")


def open_appending(path: str | os.PathLike[str]) -> IO[str]:
    """A UTF-8 text file opened for appending (made if missing), never through a link."""
    fd = _open_regular(Path(path), os.O_WRONLY | os.O_APPEND | os.O_CREAT, follow=False)
    return os.fdopen(fd, "a", encoding="utf-8")


def open_lock_file(path: str | os.PathLike[str]) -> int:
    """The file descriptor of a lock file opened read-write (made if missing), never
    through a link: a lock planted as a link to another file would truncate it."""
    return _open_regular(Path(path), os.O_RDWR | os.O_CREAT, follow=False)


def real_folder(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` if it is a folder and not a symbolic link (a folder inside one the tool
    owns, such as a sweep's ``runs/``: a link there would send the writes elsewhere);
    UserError naming ``what`` otherwise. A missing folder is fine: it will be made."""
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise UserError(f"{short_path(path)}: {what} cannot be read ({exc.strerror})") from None
    if stat.S_ISLNK(mode):
        raise UserError(f"{short_path(path)}: {what} is a symbolic link; npcskills writes "
                        "only into the folder itself (remove the link)")
    if not stat.S_ISDIR(mode):
        raise UserError(f"{short_path(path)}: {what} {_kind(mode) or 'is not a folder'}")
    return path
