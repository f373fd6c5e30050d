"""Expert traces D_E: visited states only, no actions, in ``.npz`` or ``.csv``.

A trace may hold only some of a character's features (a studio may log positions only):
its column names say what it offers, and the imitation constraint can only look at those.

- ``.npz``: ``observations`` (T, F) float, ``episode_ids`` (T,) int and ``metadata``, a JSON
  string with at least ``observation_names`` (F names); ``env``, ``control_dt``,
  ``behaviour`` and ``seed`` when known.
- ``.csv``: a header row of feature names, then one row per state; an optional ``episode``
  column holds integer episode ids (without it the whole file is one episode), an optional
  ``t`` column the time in seconds, which states the traces' control rate. What
  spreadsheets write is read as meant: a UTF-8 byte-order mark, blank lines, ``Episode``
  or ``T`` in any case. A file separated by ``;`` or tabs, or without a header row, is
  refused with a line that says so.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from npcskills import characters
from npcskills.data import checks
from npcskills.data.npz import read_npz, write_npz
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text, not_a_file, open_for_reading

EPISODE_COLUMN = "episode"
TIME_COLUMN = "t"
"""Seconds since the episode began: states the traces' rate, kept as ``control_dt``."""
RESERVED = (EPISODE_COLUMN, TIME_COLUMN)
OTHER_SEPARATORS = {";": "';'", "\t": "tabs", "|": "'|'"}


@dataclass(frozen=True)
class ExpertTraces:
    """Validated expert states; build with :meth:`from_arrays` or :meth:`load`."""

    observations: NDArray[np.float32]  # (T, F)
    episode_ids: NDArray[np.int64]  # (T,)
    feature_names: tuple[str, ...]  # F names
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def num_episodes(self) -> int:
        return int(1 + np.count_nonzero(np.diff(self.episode_ids)))

    @classmethod
    def from_arrays(
        cls,
        observations: Any,
        feature_names: list[str] | tuple[str, ...],
        episode_ids: Any | None = None,
        metadata: dict[str, Any] | None = None,
        where: str = "traces",
    ) -> ExpertTraces:
        names = checks.name_list(where, "observation_names", list(feature_names))
        reserved = [n for n in names if n.lower() in RESERVED]
        if reserved:
            raise UserError(
                f"{where}: '{reserved[0]}' is reserved (episode ids and time in seconds)"
            )
        obs = checks.float_matrix(where, "observations", observations, names)
        if obs.shape[0] == 0:
            raise UserError(f"{where}: no states (the trace is empty)")
        ids = (
            np.zeros(obs.shape[0], dtype=np.int64)
            if episode_ids is None
            else checks.episode_vector(where, "episode_ids", episode_ids, obs.shape[0])
        )
        meta = dict(metadata or {})
        meta["observation_names"] = names
        if meta.get("control_dt") is not None:
            meta["control_dt"] = checks.control_dt(where, meta["control_dt"])
        traces = cls(obs, ids, tuple(names), meta)
        if meta.get("env") is not None:
            traces.check_features(_character_features(where, meta["env"]), where, meta["env"])
        return traces

    def check_features(self, available: tuple[str, ...], where: str, what: str) -> None:
        """Every feature of the trace must be one that ``what`` (a character, a dataset) has."""
        offered = set(available)
        unknown = [n for n in self.feature_names if n not in offered]
        if unknown:
            raise UserError(
                f"{where}: trace feature '{unknown[0]}' is not a feature of {what} "
                f"(it has: {', '.join(available)})"
            )

    @property
    def control_dt(self) -> float | None:
        """Seconds between states, when the file states it (npz metadata, a CSV's ``t``)."""
        dt = self.metadata.get("control_dt")
        return None if dt is None else float(dt)

    def matched_to(
        self, available: tuple[str, ...], where: str
    ) -> tuple[ExpertTraces, list[str]]:
        """These traces with their names spelt as in ``available`` (a case-only difference,
        ``VX`` for ``vx``, is the same feature) and without the columns ``available`` lacks;
        also the names of the columns left out (for one warning)."""
        lower: dict[str, list[str]] = {}
        for name in available:
            lower.setdefault(name.lower(), []).append(name)
        keep: list[int] = []
        names: list[str] = []
        unknown: list[str] = []
        offered, taken = set(available), set()  # sets: linear in the number of columns
        for i, name in enumerate(self.feature_names):
            same = [name] if name in offered else lower.get(name.lower(), [])
            if len(same) == 1 and same[0] not in taken:
                keep.append(i)
                names.append(same[0])
                taken.add(same[0])
            else:
                unknown.append(name)
        if not keep:
            raise UserError(
                f"{where}: no trace feature is a feature of the dataset (the traces carry "
                f"{', '.join(self.feature_names)}; the dataset has {', '.join(available)})"
            )
        if keep == list(range(len(self.feature_names))) and tuple(names) == self.feature_names:
            return self, unknown
        meta = dict(self.metadata, observation_names=names)
        matched = ExpertTraces(self.observations[:, keep], self.episode_ids, tuple(names), meta)
        return matched, unknown

    def columns(self, names: list[str] | tuple[str, ...]) -> NDArray[np.float32]:
        """The trace's values of ``names``, in that order, (T, len(names))."""
        index = {n: i for i, n in enumerate(self.feature_names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise UserError(f"the expert traces have no feature '{missing[0]}'")
        return self.observations[:, [index[n] for n in names]]

    # -- files ------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> ExpertTraces:
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            arrays, meta = read_npz(path)
            checks.require(str(path), meta, ["observation_names"], "metadata")
            if "observations" not in arrays:
                raise UserError(f"{path}: missing key 'observations'")
            return cls.from_arrays(
                arrays["observations"],
                meta["observation_names"],
                arrays.get("episode_ids"),
                meta,
                where=str(path),
            )
        if suffix == ".csv":
            return _read_csv(path)
        raise UserError(f"{path}: expert traces must be .npz or .csv, not '{suffix or path.name}'")

    def save(self, path: str | Path) -> None:
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            write_npz(
                path,
                {"observations": self.observations, "episode_ids": self.episode_ids},
                self.metadata,
            )
        elif suffix == ".csv":
            out = io.StringIO()
            writer = csv.writer(out, lineterminator="\n")
            writer.writerow([EPISODE_COLUMN, *self.feature_names])
            for ep, row in zip(self.episode_ids.tolist(), self.observations):
                # 9 significant digits round-trip every float32 exactly
                writer.writerow([ep, *(f"{v:.9g}" for v in row.tolist())])
            atomic_write_text(path, out.getvalue())
        else:
            raise UserError(f"{path}: expert traces are written as .npz or .csv")


def _character_features(where: str, env: str) -> tuple[str, ...]:
    if env not in characters.names():
        raise UserError(f"{where}: metadata.env '{env}' is not a character; use null")
    return characters.character_class(env).observation_names


def _read_csv(path: Path) -> ExpertTraces:
    numbered = _csv_rows(path)
    if not numbered:
        raise UserError(f"{path}: empty file (expected a header row of feature names)")
    header_line, raw_header = numbered[0]
    header = [cell.strip() for cell in raw_header]
    special = _header_columns(path, header_line, header)
    rows = numbered[1:]
    values = _csv_values(path, header, rows)
    episode_col, time_col = special[EPISODE_COLUMN], special[TIME_COLUMN]
    feature_cols = [i for i in range(len(header)) if i not in (episode_col, time_col)]
    ids = None if episode_col is None else values[:, episode_col]
    meta: dict[str, Any] = {"env": None, "source": "csv"}
    traces = ExpertTraces.from_arrays(
        values[:, feature_cols], [header[i] for i in feature_cols], ids, meta, where=str(path)
    )
    if time_col is None:
        return traces
    dt = _time_step(path, values[:, time_col], traces.episode_ids, [line for line, _ in rows])
    return dataclasses.replace(traces, metadata={**traces.metadata, "control_dt": dt})


def _csv_rows(path: Path) -> list[tuple[int, list[str]]]:
    """The file's non-blank rows, each with its line number (from 1)."""
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a .csv file of expert traces")
    problem = not_a_file(path)
    if problem is not None:
        raise UserError(f"{path}: {problem}")
    try:
        with open_for_reading(path) as f:
            text = f.read().decode("utf-8-sig")  # -sig: drops a byte-order mark
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read as UTF-8 text ({exc})") from None
    return [
        (line, row)
        for line, row in enumerate(csv.reader(io.StringIO(text)), start=1)
        if any(cell.strip() for cell in row)  # blank lines carry nothing
    ]


def _header_columns(path: Path, header_line: int, header: list[str]) -> dict[str, int | None]:
    """The column of each RESERVED name (any case; None when absent), after refusing a
    header that is not one: another separator, or a row of numbers."""
    if len(header) == 1:
        for sep, said in OTHER_SEPARATORS.items():
            if sep in header[0]:
                raise UserError(
                    f"{path}: line {header_line}: the columns are separated by {said}; "
                    "expert traces are comma-separated (save the file as CSV with commas)"
                )
    if all(_is_float(cell) for cell in header):
        raise UserError(
            f"{path}: line {header_line} holds numbers, not a header row: the first line "
            "must name the columns (e.g. episode,x,y)"
        )
    lowered = [h.lower() for h in header]
    special = {
        name: lowered.index(name) if lowered.count(name) == 1 else None for name in RESERVED
    }
    for name in RESERVED:
        if lowered.count(name) > 1:
            raise UserError(f"{path}: line {header_line} names the column '{name}' twice")
    return special


def _csv_values(
    path: Path, header: list[str], rows: list[tuple[int, list[str]]]
) -> NDArray[np.float64]:
    """(rows, columns) of finite numbers; the first bad cell is named by line and column."""
    values = np.empty((len(rows), len(header)), dtype=np.float64)
    for i, (line, row) in enumerate(rows):
        if len(row) != len(header):
            raise UserError(
                f"{path}: line {line} has {len(row)} cells, the header has {len(header)}"
            )
        try:
            values[i] = [float(cell) for cell in row]
        except ValueError:
            bad = next(c for c in row if not _is_float(c))
            raise UserError(f"{path}: line {line}: {bad!r} is not a number") from None
    bad_rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if len(bad_rows):
        line = rows[int(bad_rows[0])][0]
        col = int(np.flatnonzero(~np.isfinite(values[bad_rows[0]]))[0])
        raise UserError(f"{path}: line {line} column '{header[col]}' is {values[bad_rows[0], col]}")
    return values


def _time_step(
    path: Path, t: NDArray[np.float64], episode_ids: NDArray[np.int64], lines: list[int]
) -> float | None:
    """The median step of the ``t`` column within episodes (None: no episode has two rows);
    ``t`` must increase within every episode."""
    same = episode_ids[1:] == episode_ids[:-1]
    steps = np.diff(t)[same]
    back = np.flatnonzero(same & (np.diff(t) <= 0))
    if len(back):
        i = int(back[0]) + 1
        raise UserError(
            f"{path}: line {lines[i]}: column '{TIME_COLUMN}' must increase within each "
            f"episode (seconds), got {t[i]:g} after {t[i - 1]:g}"
        )
    return float(np.median(steps)) if len(steps) else None


def _is_float(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True
