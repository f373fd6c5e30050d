"""The offline dataset D_O: transitions from any behaviour, D4RL-style ``.npz``, a folder of
``.npy`` arrays that is memory-mapped (:mod:`npcskills.data.npyfolder`) or a Minari dataset
(:mod:`npcskills.data.minarifolder`).

Keys (N transitions, D observation features, A actions):

- ``observations``       (N, D) float32
- ``actions``            (N, A) float32, within ``action_low``/``action_high``
- ``next_observations``  (N, D) float32
- ``terminals``          (N,)   bool, the episode ended in a terminal state (no bootstrap)
- ``timeouts``           (N,)   bool, the episode was cut by the time limit (not terminal)
- ``episode_ids``        (N,)   int64, optional; without it episodes end at terminals/timeouts
- ``metadata``           JSON string, see :class:`DatasetMetadata`

A studio's own logs come from a game, not from one of our characters: ``env`` is then null
and the metadata's names and bounds are all that the trainer and the export rely on.
Per-episode behaviour labels (``metadata.episode_behaviours``) are kept for analysis only;
nothing that learns may read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from npcskills import characters
from npcskills.data import checks
from npcskills.data.minarifolder import minari_data_dir, read_minari
from npcskills.data.npyfolder import is_npy_folder, read_npy_folder, write_npy_folder
from npcskills.data.npz import read_npz, write_npz
from npcskills.errors import UserError

_REQUIRED_METADATA = (
    "env",
    "observation_names",
    "action_names",
    "action_low",
    "action_high",
    "control_dt",
    "behaviour",
    "seed",
)
_CONTINUITY_ATOL = 1e-5


@dataclass(frozen=True)
class DatasetMetadata:
    """What a dataset says about itself; ``extra`` keeps any further keys untouched."""

    env: str | None
    observation_names: tuple[str, ...]
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    control_dt: float
    behaviour: str
    seed: int | None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        fixed = {
            "env": self.env,
            "observation_names": list(self.observation_names),
            "action_names": list(self.action_names),
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
            "control_dt": self.control_dt,
            "behaviour": self.behaviour,
            "seed": self.seed,
        }
        return {**self.extra, **fixed}

    @classmethod
    def from_json(cls, where: str, raw: dict[str, Any]) -> DatasetMetadata:
        checks.require(where, raw, _REQUIRED_METADATA, "metadata")
        obs_names = checks.name_list(where, "metadata.observation_names", raw["observation_names"])
        act_names = checks.name_list(where, "metadata.action_names", raw["action_names"])
        bounds = {}
        for key in ("action_low", "action_high"):
            value = raw[key]
            if (
                not isinstance(value, list)
                or len(value) != len(act_names)
                or not all(checks.is_number(v) and math.isfinite(v)
                           and abs(v) <= checks.ACTION_BOUND_MAX for v in value)
            ):
                raise UserError(
                    f"{where}: field 'metadata.{key}' must be {len(act_names)} finite numbers "
                    f"of magnitude at most {checks.ACTION_BOUND_MAX:g}"
                )
            bounds[key] = tuple(float(v) for v in value)
        if any(lo >= hi for lo, hi in zip(bounds["action_low"], bounds["action_high"])):
            raise UserError(f"{where}: metadata.action_low must be below action_high everywhere")
        dt = checks.control_dt(where, raw["control_dt"])
        env = raw["env"]
        if env is not None and not isinstance(env, str):
            raise UserError(f"{where}: field 'metadata.env' must be a character name or null")
        seed = raw["seed"]
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise UserError(f"{where}: field 'metadata.seed' must be an integer or null")
        return cls(
            env=env,
            observation_names=tuple(obs_names),
            action_names=tuple(act_names),
            action_low=bounds["action_low"],
            action_high=bounds["action_high"],
            control_dt=float(dt),
            behaviour=str(raw["behaviour"]),
            seed=seed,
            extra={k: v for k, v in raw.items() if k not in _REQUIRED_METADATA},
        )


def check_against_character(where: str, meta: DatasetMetadata) -> None:
    """A dataset that names a character must carry exactly that character's features."""
    if meta.env is None:
        return
    if meta.env not in characters.names():
        raise UserError(
            f"{where}: metadata.env '{meta.env}' is not a character "
            f"({', '.join(characters.names())}); use null for a game's own logs"
        )
    cls = characters.character_class(meta.env)
    for field_name, ours, theirs in (
        ("observation_names", meta.observation_names, cls.observation_names),
        ("action_names", meta.action_names, cls.action_names),
    ):
        if tuple(ours) != tuple(theirs):
            unknown = [n for n in ours if n not in theirs]
            detail = (
                f"'{unknown[0]}' is not a {meta.env} feature"
                if unknown
                else f"expected {len(theirs)} names in the order {meta.env} uses"
            )
            raise UserError(f"{where}: metadata.{field_name} does not match {meta.env}: {detail}")


@dataclass(frozen=True)
class OfflineDataset:
    """Validated transitions; build with :meth:`from_arrays` or :meth:`load`."""

    observations: NDArray[np.float32]  # (N, D)
    actions: NDArray[np.float32]  # (N, A)
    next_observations: NDArray[np.float32]  # (N, D)
    terminals: NDArray[np.bool_]  # (N,)
    timeouts: NDArray[np.bool_]  # (N,)
    episode_ids: NDArray[np.int64]  # (N,)
    metadata: DatasetMetadata

    @property
    def size(self) -> int:
        return int(self.observations.shape[0])

    @property
    def episode_starts(self) -> NDArray[np.int64]:
        """Row index of every episode's first transition."""
        change = np.flatnonzero(np.diff(self.episode_ids) != 0) + 1
        return np.concatenate([[0], change]).astype(np.int64)

    @property
    def initial_observations(self) -> NDArray[np.float32]:
        """I_O: the first observation of every episode, (episodes, D)."""
        return self.observations[self.episode_starts]

    @property
    def num_episodes(self) -> int:
        return len(self.episode_starts)

    @classmethod
    def from_arrays(
        cls,
        arrays: dict[str, Any],
        metadata: DatasetMetadata | dict[str, Any],
        where: str = "dataset",
    ) -> OfflineDataset:
        """Validate arrays and metadata; every failure is a one-line UserError."""
        meta = (
            metadata
            if isinstance(metadata, DatasetMetadata)
            else DatasetMetadata.from_json(where, metadata)
        )
        check_against_character(where, meta)
        for key in ("observations", "actions", "next_observations", "terminals", "timeouts"):
            if key not in arrays:
                raise UserError(f"{where}: missing key '{key}'")
        obs = checks.float_matrix(
            where, "observations", arrays["observations"], meta.observation_names
        )
        n = obs.shape[0]
        if n == 0:
            raise UserError(f"{where}: field 'observations' is empty (no transitions)")
        act = checks.float_matrix(where, "actions", arrays["actions"], meta.action_names)
        nxt = checks.float_matrix(
            where, "next_observations", arrays["next_observations"], meta.observation_names
        )
        for key, value in (("actions", act), ("next_observations", nxt)):
            if value.shape[0] != n:
                raise UserError(f"{where}: field '{key}' has {value.shape[0]} rows, expected {n}")
        _check_action_bounds(where, act, meta)
        terminals = checks.flag_vector(where, "terminals", arrays["terminals"], n)
        timeouts = checks.flag_vector(where, "timeouts", arrays["timeouts"], n)
        ends = terminals | timeouts
        episode_ids = _episode_ids(where, arrays, ends, n)
        _check_continuity(where, obs, nxt, episode_ids)
        return cls(obs, act, nxt, terminals, timeouts, episode_ids, meta)

    @classmethod
    def load(cls, path: str | Path) -> OfflineDataset:
        """An ``.npz`` file (read into memory), a folder of ``.npy`` arrays (memory-mapped:
        the checks scan it block by block and the arrays stay on disk) or a Minari dataset's
        folder (read into memory; told apart from the ``.npy`` folder by its metadata)."""
        if Path(path).is_dir() and minari_data_dir(path) is not None:
            arrays, metadata = read_minari(path)
        elif Path(path).is_dir():
            arrays, metadata = read_npy_folder(path)
        else:
            arrays, metadata = read_npz(path)
        return cls.from_arrays(arrays, metadata, where=str(path))

    def save(self, path: str | Path) -> None:
        """``.npz`` (compressed), or the memory-mappable folder form when ``path`` has no
        suffix."""
        arrays = {
            "observations": self.observations,
            "actions": self.actions,
            "next_observations": self.next_observations,
            "terminals": self.terminals,
            "timeouts": self.timeouts,
            "episode_ids": self.episode_ids,
        }
        if is_npy_folder(path):
            write_npy_folder(path, arrays, self.metadata.to_json())
        else:
            write_npz(path, arrays, self.metadata.to_json())


def _check_action_bounds(where: str, act: NDArray[np.float32], meta: DatasetMetadata) -> None:
    """Every action inside [action_low, action_high] (1e-6 of slack), block by block."""
    n = len(act)
    low, high = np.array(meta.action_low), np.array(meta.action_high)
    for start, stop in checks.row_blocks(n):
        block = act[start:stop]
        outside = (block < low - 1e-6) | (block > high + 1e-6)
        if outside.any():
            row, col = (int(i) for i in np.argwhere(outside)[0])
            raise UserError(
                f"{where}: field 'actions' row {start + row} column "
                f"'{meta.action_names[col]}' = {block[row, col]:g} is outside "
                f"[{low[col]:g}, {high[col]:g}]"
            )


def _episode_ids(
    where: str, arrays: dict[str, Any], ends: NDArray[np.bool_], n: int
) -> NDArray[np.int64]:
    """The file's ``episode_ids``, checked against the episode ends, or counted from the
    ends when the file has none."""
    if "episode_ids" in arrays:
        episode_ids = checks.episode_vector(where, "episode_ids", arrays["episode_ids"], n)
        last_row = np.append(episode_ids[1:] != episode_ids[:-1], True)
        early = ends & ~last_row
        if early.any():
            row = int(np.flatnonzero(early)[0])
            raise UserError(
                f"{where}: row {row} ends an episode (terminal or timeout) but episode "
                f"{int(episode_ids[row])} continues after it"
            )
    else:
        episode_ids = np.concatenate([[0], np.cumsum(ends[:-1])]).astype(np.int64)
    return episode_ids


def _check_continuity(
    where: str, obs: NDArray[np.float32], nxt: NDArray[np.float32], episode_ids: NDArray[np.int64]
) -> None:
    """Inside an episode, each row's next_observations is the next row's observations."""
    n = len(obs)
    same_episode = episode_ids[1:] == episode_ids[:-1]  # (N - 1,)
    for start, stop in checks.row_blocks(n - 1):
        apart = ~np.all(
            np.abs(nxt[start:stop] - obs[start + 1 : stop + 1]) <= _CONTINUITY_ATOL, axis=1
        )
        jump = same_episode[start:stop] & apart
        if jump.any():
            row = start + int(np.flatnonzero(jump)[0])
            raise UserError(
                f"{where}: row {row}: next_observations differs from row {row + 1}'s "
                "observations inside one episode (mark the episode end with terminals/"
                "timeouts or episode_ids)"
            )
