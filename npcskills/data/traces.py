"""Expert traces D_E: visited states only, no actions, in ``.npz`` or ``.csv``.

A trace may hold only some of a character's features (a studio may log positions only):
its column names say what it offers, and the imitation constraint can only look at those.

- ``.npz``: ``observations`` (T, F) float, ``episode_ids`` (T,) int and ``metadata``, a JSON
  string with at least ``observation_names`` (F names); ``env``, ``control_dt``,
  ``behaviour`` and ``seed`` when known.
- ``.csv``: a header row of feature names, then one row per state; an optional ``episode``
  column holds integer episode ids (without it the whole file is one episode).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from npcskills.data import checks
from npcskills.data.npz import read_npz, write_npz
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text

EPISODE_COLUMN = "episode"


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
        if EPISODE_COLUMN in names:
            raise UserError(f"{where}: '{EPISODE_COLUMN}' is reserved for episode ids")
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
        traces = cls(obs, ids, tuple(names), meta)
        if meta.get("env") is not None:
            traces.check_features(_character_features(where, meta["env"]), where, meta["env"])
        return traces

    def check_features(self, available: tuple[str, ...], where: str, what: str) -> None:
        """Every feature of the trace must be one that ``what`` (a character, a dataset) has."""
        unknown = [n for n in self.feature_names if n not in available]
        if unknown:
            raise UserError(
                f"{where}: trace feature '{unknown[0]}' is not a feature of {what} "
                f"(it has: {', '.join(available)})"
            )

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
    from npcskills.envs import CHARACTER_NAMES, character_class

    if env not in CHARACTER_NAMES:
        raise UserError(f"{where}: metadata.env '{env}' is not a character; use null")
    return character_class(env).observation_names


def _read_csv(path: Path) -> ExpertTraces:
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read as UTF-8 text ({exc})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise UserError(f"{path}: empty file (expected a header row of feature names)")
    header = [cell.strip() for cell in rows[0]]
    episode_col = header.index(EPISODE_COLUMN) if EPISODE_COLUMN in header else None
    names = [h for i, h in enumerate(header) if i != episode_col]
    values = np.empty((len(rows) - 1, len(header)), dtype=np.float64)
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise UserError(
                f"{path}: line {line} has {len(row)} cells, the header has {len(header)}"
            )
        try:
            values[line - 2] = [float(cell) for cell in row]
        except ValueError:
            bad = next(c for c in row if not _is_float(c))
            raise UserError(f"{path}: line {line}: {bad!r} is not a number") from None
    bad_rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if len(bad_rows):
        line = int(bad_rows[0]) + 2
        col = int(np.flatnonzero(~np.isfinite(values[bad_rows[0]]))[0])
        raise UserError(f"{path}: line {line} column '{header[col]}' is {values[bad_rows[0], col]}")
    feature_cols = [i for i in range(len(header)) if i != episode_col]
    ids = None if episode_col is None else values[:, episode_col]
    return ExpertTraces.from_arrays(
        values[:, feature_cols], names, ids, {"env": None, "source": "csv"}, where=str(path)
    )


def _is_float(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True
