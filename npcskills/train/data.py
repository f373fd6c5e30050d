"""From a config to training tensors: load or collect the data, check features, normalise.

Collected data is cached by content: the file name carries a hash of everything that
determines it (character, behaviour, episodes, seed, npcskills version and the source of the
character, its behaviours and the collector), so a second run
with the same request reads the file instead of collecting again.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.resources
import inspect
import json
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import npcskills
from npcskills import envs, rundir
from npcskills.behaviours import base as behaviour_base
from npcskills.config.bounds import check_data_paths
from npcskills.config.schema import TrainConfig
from npcskills.data import collect as collect_module
from npcskills.data.checks import row_blocks
from npcskills.data.dataset import OfflineDataset
from npcskills.data.npyfolder import dataset_sha256
from npcskills.data.traces import ExpertTraces
from npcskills.errors import UserError

SHOWN_NAMES = 20
"""Names a warning lists before "and N more" (a CSV of 100,000 columns made a line of 789 kB)."""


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
    dataset, summary = collect_module.collect(config.character, behaviour, episodes, seed,
                                              progress=progress)
    if state_only:
        collect_module.dataset_to_traces(dataset).save(path)
    else:
        dataset.save(path)
    log.append(f"data: collected {summary.line()} -> {path}")
    return path


def _code_fingerprint(character: str) -> str:
    """sha256 of the code that determines collected data, so an edit invalidates the cache."""
    modules = [
        inspect.getmodule(envs.character_class(character)),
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
    data_sha256: str  # sha256 of the dataset (file, or folder of .npy files)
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
    warnings: tuple[str, ...] = ()  # problems worth a warning line, said once

    def normalise(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        out: NDArray[np.float32] = ((obs - self.obs_mean) / self.obs_std).astype(np.float32)
        return out

    @cached_property
    def parity_inputs(
        self,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
        """The export's parity sample of policy inputs and their per-column min and max
        (:func:`npcskills.rundir.parity_sample`): a pass over every row, made once however
        often a run's policies are saved (policy selection saves them before the run does)."""
        return rundir.parity_sample(
            self.dataset.observations, self.dataset.episode_ids, self.policy_columns,
            self.history,
        )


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
    """Load (or collect) the data and check it against the config; ``log`` gets notes."""
    check_data_paths(config)
    dataset_path, traces_path = _data_paths(config, log, progress)
    dataset = OfflineDataset.load(dataset_path)
    traces = ExpertTraces.load(traces_path)
    meta = dataset.metadata
    if config.character is not None and meta.env not in (None, config.character):
        raise UserError(
            f"{dataset_path}: the dataset is from '{meta.env}', the config's character is "
            f"'{config.character}'"
        )
    names = meta.observation_names
    warnings: list[str] = []
    traces, unknown = traces.matched_to(names, str(traces_path))
    if unknown:
        warnings.append(_unknown_columns_warning(unknown, traces_path, dataset_path))
    check_rates(traces, traces_path, meta.control_dt, dataset_path)
    expert_features = _expert_features(config, traces, traces_path, log)
    if config.optimiser.batch_size >= dataset.size:
        warnings.append(_whole_data_warning(config.optimiser.batch_size, dataset.size))
    diversity_features = _diversity_features(config, names, dataset_path)
    index = {n: i for i, n in enumerate(names)}
    expert_columns = np.array([index[n] for n in expert_features], dtype=np.int64)
    diversity_columns = np.array([index[n] for n in diversity_features], dtype=np.int64)
    policy_features = _features_of("features.policy", config.features.policy, names,
                                   dataset_path)
    policy_columns = np.array([index[n] for n in policy_features], dtype=np.int64)
    mean, std = column_moments(dataset.observations)
    std = np.where(std < 1e-6, 1.0, std)  # a constant feature stays as it is
    expert_raw = traces.columns(list(expert_features)).astype(np.float64)
    expert_states = (expert_raw - mean[expert_columns]) / std[expert_columns]
    return PreparedData(
        dataset=dataset,
        traces=traces,
        dataset_path=dataset_path,
        traces_path=traces_path,
        data_sha256=dataset_sha256(dataset_path),
        obs_mean=mean.astype(np.float32),
        obs_std=std.astype(np.float32),
        expert_columns=expert_columns,
        diversity_columns=diversity_columns,
        policy_columns=policy_columns,
        expert_states=expert_states.astype(np.float32),
        expert_features=expert_features,
        diversity_features=diversity_features,
        warnings=tuple(warnings),
        policy_features=policy_features,
        history=config.features.history,
    )


def _data_paths(config: TrainConfig, log: list[str], progress: bool) -> tuple[Path, Path]:
    """The dataset's and the traces' files: the config's, or collected (and cached)."""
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
    return dataset_path, traces_path


def _unknown_columns_warning(unknown: list[str], traces_path: Path, dataset_path: Path) -> str:
    """The traces' columns the dataset lacks, at most SHOWN_NAMES of them by name."""
    shown = ", ".join(unknown[:SHOWN_NAMES]) + (
        f" and {len(unknown) - SHOWN_NAMES} more" if len(unknown) > SHOWN_NAMES else "")
    which = f"column {unknown[0]} is not a feature" if len(unknown) == 1 else (
        f"columns {shown} are not features"
    )
    return f"{traces_path}: {which} of the dataset {dataset_path.name}; left out"


def _whole_data_warning(batch_size: int, rows: int) -> str:
    return (
        f"optimiser.batch_size {batch_size} >= the dataset's {rows} "
        "transitions: every value and policy step uses the whole dataset (the "
        "discriminator draws "
        f"{batch_size} rows with replacement)"
    )


def _expert_features(
    config: TrainConfig, traces: ExpertTraces, traces_path: Path, log: list[str]
) -> tuple[str, ...]:
    """``features.expert`` (every trace feature when null), each checked against the traces;
    ``log`` names the trace features left unused."""
    expert_features = tuple(
        traces.feature_names if config.features.expert is None else config.features.expert
    )
    for name in expert_features:
        if name not in traces.feature_names:
            raise UserError(
                f"'features.expert': '{name}' is not in the expert traces {traces_path.name} "
                f"(they carry: {', '.join(traces.feature_names)})"
            )
    unused = [n for n in traces.feature_names if n not in expert_features]
    if unused:
        log.append(
            f"data: trace features not used by features.expert: {', '.join(unused)} "
            f"(features.expert: {', '.join(expert_features)})"
        )
    return expert_features


def _diversity_features(
    config: TrainConfig, names: tuple[str, ...], dataset_path: Path
) -> tuple[str, ...]:
    """``features.diversity`` (every observation feature when null), each checked."""
    diversity_features = tuple(names if config.features.diversity is None
                               else config.features.diversity)
    for name in diversity_features:
        if name not in names:
            raise UserError(
                f"'features.diversity': '{name}' is not a feature of the dataset "
                f"{dataset_path.name} (it has: {', '.join(names)})"
            )
    return diversity_features


RATE_TOLERANCE = 0.01
"""Relative difference of the traces' and the dataset's control_dt that is still one rate."""


def check_rates(
    traces: ExpertTraces, traces_path: Path, dataset_dt: float, dataset_path: Path
) -> None:
    """Traces that state their rate (npz ``control_dt``, a CSV's ``t``) must be at the
    dataset's: the expert ratios compare state occupancies sampled at one rate."""
    dt = traces.control_dt
    if dt is None or abs(dt - dataset_dt) <= RATE_TOLERANCE * dataset_dt:
        return
    raise UserError(
        f"{traces_path}: the traces are at {1 / dt:.4g} Hz ({dt:.4g} s a step), the dataset "
        f"{dataset_path.name} at {1 / dataset_dt:.4g} Hz ({dataset_dt:.4g} s); resample the "
        "traces to the dataset's rate"
    )


def column_moments(x: NDArray[np.float32]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-column mean and standard deviation in float64, over row blocks (a memory-mapped
    dataset is never read whole): two passes, the second over deviations from the mean, which
    stays as accurate as numpy's one-array ``std``."""
    n = len(x)
    total = np.zeros(x.shape[1])
    for start, stop in row_blocks(n):
        total += x[start:stop].astype(np.float64).sum(axis=0)
    mean = total / n
    squares = np.zeros(x.shape[1])
    for start, stop in row_blocks(n):
        squares += ((x[start:stop].astype(np.float64) - mean) ** 2).sum(axis=0)
    return mean, np.sqrt(squares / n)
