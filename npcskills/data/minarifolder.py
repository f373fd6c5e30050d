"""Minari datasets (PyPI ``minari``, D4RL's maintained successor) read as an offline dataset.

``minari.DataCollector(env).create_dataset("name-v0")`` writes
``$MINARI_DATASETS_PATH/name-v0/data/`` (default ``~/.minari/datasets``): ``metadata.json``
(the spaces as JSON, episode and step counts, ``data_format``) and the episodes, in
``main_data.hdf5`` for the default hdf5 format. ``data.dataset`` may name the dataset's
folder (``name-v0``) or its ``data/`` folder. Each episode holds one more observation than
actions; ``next_observations`` are the observations shifted by one, so an episode of T
steps gives T rows. ``terminations`` and ``truncations`` become ``terminals`` and
``timeouts``, the episode's index its id.

Minari stores no feature names and no control rate. They come from the dataset's own
``metadata.json`` when it has them (``observation_names``, ``action_names``, ``control_dt``),
else from :data:`SIDECAR` beside ``data/`` (docs/data-formats.md, "Minari datasets");
action bounds come from the action space. The arrays then go through
:meth:`npcskills.data.dataset.OfflineDataset.from_arrays`, the checks every form gets.

Nothing here unpickles: minari reads JSON and HDF5 (h5py) only. One path of minari's would
run code named by the file: without ``observation_space`` and ``action_space`` in
``metadata.json`` it calls ``gym.make`` on the ``env_spec`` it stores (importing that env's
entry point); such a dataset is refused before minari is asked. ``minari`` is an optional
extra (``[minari]``), imported only when a Minari dataset is read.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from npcskills.data import checks
from npcskills.errors import UserError
from npcskills.fileio import file_sha256

METADATA = "metadata.json"
DATA = "data"
SIDECAR = "npcskills.json"
"""The names and rate a Minari dataset lacks: a JSON object in the dataset's folder, beside
``data/``."""
NAMED = ("observation_names", "action_names", "control_dt")
"""Required, from the dataset's metadata or the sidecar."""
OPTIONAL = ("env", "behaviour", "seed", "episode_behaviours")
EXTRA_HINT = 'pip install -e ".[minari]"'


def minari_data_dir(path: str | Path) -> Path | None:
    """The folder holding a Minari dataset's ``metadata.json`` (``path`` or ``path/data``),
    or None when ``path`` is not one. Told apart from the ``.npy`` folder form by content:
    Minari's metadata states its ``data_format``, and the folder holds no
    ``observations.npy``."""
    path = Path(path)
    for folder in (path, path / DATA):
        meta = folder / METADATA
        if meta.is_file() and not (folder / "observations.npy").exists():
            try:
                raw = json.loads(meta.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError, OSError):
                continue
            if isinstance(raw, dict) and "data_format" in raw:
                return folder
    return None


def sidecar_path(data_dir: Path) -> Path:
    return data_dir.parent / SIDECAR


def read_minari(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The dataset's arrays (the keys of the ``.npz`` form) and its npcskills metadata."""
    path = Path(path)
    data_dir = minari_data_dir(path)
    if data_dir is None:
        raise UserError(f"{path}: not a Minari dataset (no {METADATA} with a data_format)")
    raw = _json_object(data_dir / METADATA)
    for key in ("observation_space", "action_space"):
        if not isinstance(raw.get(key), str):
            raise UserError(
                f"{data_dir / METADATA}: field '{key}' is missing; without it minari would "
                "build the environment its env_spec names (not done)"
            )
    storage = _open_storage(data_dir)
    low, high = _box(data_dir, "action_space", storage.action_space)
    _box(data_dir, "observation_space", storage.observation_space)
    meta = _metadata(data_dir, raw, low, high)
    arrays = _episodes(data_dir, storage, meta["observation_names"], meta["action_names"])
    return arrays, meta


def _json_object(path: Path) -> dict[str, Any]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if not isinstance(raw, dict):
        raise UserError(f"{path}: must hold a JSON object")
    return raw


def _open_storage(data_dir: Path) -> Any:
    """minari's storage for the folder (the extra's import happens here, and only here)."""
    try:
        from minari.dataset.minari_storage import MinariStorage
    except ImportError:
        raise UserError(
            f"{data_dir}: a Minari dataset; reading it needs the [minari] extra: {EXTRA_HINT}"
        ) from None
    try:
        return MinariStorage.read(data_dir)
    except ImportError as exc:  # the format's backend (h5py for hdf5, pyarrow for arrow)
        raise UserError(f"{data_dir}: cannot read this Minari dataset's format: {exc}") from None
    except (ValueError, KeyError, TypeError, AssertionError, NotImplementedError,
            OSError) as exc:
        raise UserError(f"{data_dir / METADATA}: not a readable Minari dataset "
                        f"({type(exc).__name__}: {exc})") from None


def _box(data_dir: Path, key: str, space: Any) -> tuple[list[float], list[float]]:
    """A flat Box space's bounds (one line if the space is anything else)."""
    where = f"{data_dir / METADATA}: field '{key}'"
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise UserError(f"{where} must be a flat Box (a vector of numbers), not {space}")
    return [float(x) for x in space.low], [float(x) for x in space.high]


def _metadata(data_dir: Path, raw: dict[str, Any], low: list[float],
              high: list[float]) -> dict[str, Any]:
    """The npcskills metadata: names and rate from ``metadata.json`` or the sidecar."""
    side = sidecar_path(data_dir)
    sidecar = _json_object(side) if side.is_file() else {}
    unknown = sorted(set(sidecar) - set(NAMED) - set(OPTIONAL))
    if unknown:
        raise UserError(f"{side}: unknown field '{unknown[0]}' (allowed: "
                        f"{', '.join(NAMED + OPTIONAL)})")
    meta: dict[str, Any] = {}
    for key in NAMED + OPTIONAL:
        if key in raw:
            meta[key] = raw[key]
        elif key in sidecar:
            meta[key] = sidecar[key]
    missing = [key for key in NAMED if key not in meta]
    if missing:
        raise UserError(
            f"{data_dir.parent}: a Minari dataset with no '{missing[0]}': give "
            f"{', '.join(NAMED)} in {side} (docs/data-formats.md, 'Minari datasets')"
        )
    bounds = [(k, b) for k, b in (("action_low", low), ("action_high", high))
              if not all(np.isfinite(b))]
    if bounds:
        raise UserError(f"{data_dir / METADATA}: the action space's {bounds[0][0]} must be "
                        f"finite numbers, got {bounds[0][1]}")
    meta.setdefault("env", None)
    meta.setdefault("seed", None)
    meta.setdefault("behaviour", str(raw.get("algorithm_name") or "minari"))
    meta.update(action_low=low, action_high=high,
                minari_dataset_id=raw.get("dataset_id"), source="minari")
    return meta


def _episodes(data_dir: Path, storage: Any, obs_names: Any,
              act_names: Any) -> dict[str, np.ndarray]:
    """Every episode's rows, concatenated; an episode's shapes and values are checked here
    so a failure names the episode and its step, then the dataset's checks run on all."""
    obs_names = checks.name_list(str(data_dir.parent), "observation_names", obs_names)
    act_names = checks.name_list(str(data_dir.parent), "action_names", act_names)
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("observations", "actions", "next_observations", "terminals",
                        "timeouts", "episode_ids")}
    try:
        total = int(storage.total_episodes)
        for i, episode in enumerate(storage.get_episodes(range(total))):
            rows = _episode_rows(data_dir, i, episode, obs_names, act_names)
            for key, value in rows.items():
                parts[key].append(value)
    except (KeyError, ValueError, TypeError, OSError) as exc:
        raise UserError(f"{data_dir}: a Minari episode cannot be read "
                        f"({type(exc).__name__}: {exc})") from None
    if not parts["actions"]:
        raise UserError(f"{data_dir}: the Minari dataset holds no episodes")
    return {k: np.concatenate(v) for k, v in parts.items()}


def _episode_rows(data_dir: Path, index: int, episode: dict[str, Any], obs_names: list[str],
                  act_names: list[str]) -> dict[str, np.ndarray]:
    where = f"{data_dir}: episode {index}"
    obs = np.asarray(episode["observations"])
    act = np.asarray(episode["actions"])
    for field, arr, names in (("observations", obs, obs_names), ("actions", act, act_names)):
        if arr.ndim != 2 or arr.shape[1] != len(names) or arr.dtype.kind not in "fiu":
            raise UserError(f"{where}: field '{field}' has shape {arr.shape} and dtype "
                            f"{arr.dtype}; the names give {len(names)} numbers a step")
        bad = ~np.isfinite(arr)
        if bad.any():
            step, col = (int(x) for x in np.argwhere(bad)[0])
            raise UserError(f"{where} step {step}: field '{field}' column '{names[col]}' is "
                            f"{arr[step, col]}")
    steps = len(act)
    if steps == 0 or len(obs) != steps + 1:
        raise UserError(f"{where}: {len(obs)} observations for {steps} actions (Minari keeps "
                        "one more observation than actions, at least one step)")
    flags = {}
    for field, key in (("terminations", "terminals"), ("truncations", "timeouts")):
        flags[key] = checks.flag_vector(where, field, np.asarray(episode[field]), steps)
    return {"observations": obs[:-1], "actions": act, "next_observations": obs[1:],
            **flags, "episode_ids": np.full(steps, index, np.int64)}


def minari_sha256(path: str | Path) -> str:
    """sha256 over every file of the dataset's ``data/`` folder and the sidecar (relative
    name and sha256 of each, in name order): what a resumed run checks it still reads."""
    data_dir = minari_data_dir(path)
    if data_dir is None:
        raise UserError(f"{path}: not a Minari dataset")
    files = sorted(p for p in data_dir.rglob("*") if p.is_file())
    side = sidecar_path(data_dir)
    h = hashlib.sha256()
    for file in [*files, *([side] if side.is_file() else [])]:
        name = file.relative_to(data_dir.parent).as_posix()
        h.update(f"{name}\0{file_sha256(file)}\n".encode())
    return h.hexdigest()
