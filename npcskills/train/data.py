"""From a config to training tensors: load or collect the data, check features, normalise.

Collected data is cached by content: the file name carries a hash of everything that
determines it (character, behaviour, episodes, seed, npcskills version and the source of the
character, its behaviours and the collector), so a second run
with the same request reads the file instead of collecting again.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import npcskills
from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces
from npcskills.errors import UserError
from npcskills.fileio import file_sha256
from npcskills.train.config import TrainConfig


def cache_dir(config: TrainConfig) -> Path:
    if config.data.cache_dir is not None:
        return Path(config.data.cache_dir).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "npcskills"


def _cached_collection(
    config: TrainConfig,
    behaviour: str,
    episodes: int,
    seed: int,
    state_only: bool,
    log: list[str],
    progress: bool,
) -> Path:
    from npcskills.data.collect import collect, dataset_to_traces

    assert config.character is not None
    request = {
        "character": config.character,
        "behaviour": behaviour,
        "episodes": episodes,
        "seed": seed,
        "state_only": state_only,
        "npcskills": npcskills.__version__,
        "code": _code_fingerprint(config.character),
    }
    digest = hashlib.sha256(json.dumps(request, sort_keys=True).encode()).hexdigest()[:16]
    kind = "traces" if state_only else "dataset"
    path = cache_dir(config) / f"{config.character}-{behaviour}-{episodes}ep-{kind}-{digest}.npz"
    if path.is_file():
        log.append(f"data: cached {path}")
        return path
    dataset, summary = collect(config.character, behaviour, episodes, seed, progress=progress)
    if state_only:
        dataset_to_traces(dataset).save(path)
    else:
        dataset.save(path)
    log.append(f"data: collected {summary.line()} -> {path}")
    return path


def _code_fingerprint(character: str) -> str:
    """sha256 of the code that determines collected data, so an edit invalidates the cache."""
    import importlib.resources
    import inspect

    from npcskills.behaviours import base as behaviour_base
    from npcskills.data import collect as collect_module
    from npcskills.envs import character_class

    modules = [
        inspect.getmodule(character_class(character)),
        importlib.import_module(f"npcskills.behaviours.{character}"),
        behaviour_base,
        collect_module,
    ]
    h = hashlib.sha256()
    for module in modules:
        h.update(Path(inspect.getfile(module)).read_bytes())  # type: ignore[arg-type]
    for asset in sorted(importlib.resources.files("npcskills.assets").iterdir(), key=str):
        if asset.name.endswith(".xml"):
            h.update(asset.read_bytes())
    return h.hexdigest()


@dataclass(frozen=True)
class PreparedData:
    """Everything the trainer reads, as numpy arrays; shapes in comments."""

    dataset: OfflineDataset
    traces: ExpertTraces
    dataset_path: Path
    traces_path: Path
    data_sha256: str  # sha256 of the dataset file
    obs_mean: NDArray[np.float32]  # (D,)
    obs_std: NDArray[np.float32]  # (D,)
    expert_columns: NDArray[np.int64]  # (|E|,) columns of Pi_E in the observation
    diversity_columns: NDArray[np.int64]  # (|Dv|,) columns of Pi_D in the observation
    policy_columns: NDArray[np.int64]  # (P,) the columns each policy reads, in its order
    expert_states: NDArray[np.float32]  # (T, |E|) normalised with D_O's statistics
    expert_features: tuple[str, ...]
    diversity_features: tuple[str, ...]
    policy_features: tuple[str, ...]
    history: int  # frames per policy input: the input is (history * P,)

    def normalise(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        out: NDArray[np.float32] = ((obs - self.obs_mean) / self.obs_std).astype(np.float32)
        return out


def _features_of(
    key: str, wanted: list[str] | None, names: tuple[str, ...] | list[str], dataset_path: Path
) -> tuple[str, ...]:
    """Config ``key``'s feature names (every observation feature when null), each checked
    against the dataset's."""
    features = tuple(wanted or names)
    for name in features:
        if name not in names:
            raise UserError(
                f"'{key}': '{name}' is not a feature of the dataset "
                f"{dataset_path.name} (it has: {', '.join(names)})"
            )
    return features


def prepare(config: TrainConfig, log: list[str], progress: bool = False) -> PreparedData:
    data = config.data
    if data.dataset is not None:
        dataset_path = Path(data.dataset)
    else:
        dataset_path = _cached_collection(
            config, data.behaviour, data.episodes, data.seed, False, log, progress
        )
    if data.traces is not None:
        traces_path = Path(data.traces)
    else:
        traces_path = _cached_collection(
            config, "expert", data.expert_episodes, data.expert_seed, True, log, progress
        )
    dataset = OfflineDataset.load(dataset_path)
    traces = ExpertTraces.load(traces_path)
    meta = dataset.metadata
    if config.character is not None and meta.env not in (None, config.character):
        raise UserError(
            f"{dataset_path}: the dataset is from '{meta.env}', the config's character is "
            f"'{config.character}'"
        )
    names = meta.observation_names
    traces.check_features(names, str(traces_path), f"the dataset {dataset_path.name}")
    expert_features = tuple(config.expert_features or traces.feature_names)
    for name in expert_features:
        if name not in traces.feature_names:
            raise UserError(
                f"'expert_features': '{name}' is not in the expert traces {traces_path.name} "
                f"(they carry: {', '.join(traces.feature_names)})"
            )
    diversity_features = _features_of(
        "diversity_features", config.diversity_features, names, dataset_path
    )
    policy_features = _features_of("policy_features", config.policy_features, names, dataset_path)
    index = {n: i for i, n in enumerate(names)}
    expert_columns = np.array([index[n] for n in expert_features], dtype=np.int64)
    diversity_columns = np.array([index[n] for n in diversity_features], dtype=np.int64)
    policy_columns = np.array([index[n] for n in policy_features], dtype=np.int64)
    obs = dataset.observations.astype(np.float64)
    mean = obs.mean(axis=0)
    std = obs.std(axis=0)
    std = np.where(std < 1e-6, 1.0, std)  # a constant feature stays as it is
    expert_raw = traces.columns(list(expert_features)).astype(np.float64)
    expert_states = (expert_raw - mean[expert_columns]) / std[expert_columns]
    return PreparedData(
        dataset=dataset,
        traces=traces,
        dataset_path=dataset_path,
        traces_path=traces_path,
        data_sha256=file_sha256(dataset_path),
        obs_mean=mean.astype(np.float32),
        obs_std=std.astype(np.float32),
        expert_columns=expert_columns,
        diversity_columns=diversity_columns,
        policy_columns=policy_columns,
        expert_states=expert_states.astype(np.float32),
        expert_features=expert_features,
        diversity_features=diversity_features,
        policy_features=policy_features,
        history=config.history,
    )
