"""A completed training run as an exporter sees it: weights as numpy arrays, names, bounds.

Every backend reads a run through :meth:`TrainedRun.from_run_dir`, which goes through
:mod:`npcskills.rundir` (the only code that opens a run directory's files). The layers come
from the policy network's own description (``TanhGaussianPolicies.mean_layers``), and the
parity observations from the sample saved at training time, so an export never needs the
offline dataset.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from npcskills.rundir import latest_run, load_completed

__all__ = ["Layer", "TrainedRun", "latest_run"]


@dataclass(frozen=True)
class Layer:
    """One ensemble linear layer, ``y = x @ weight + bias`` for every skill."""

    weight: NDArray[np.float32]  # (Z, in, out)
    bias: NDArray[np.float32]  # (Z, out)


@dataclass(frozen=True)
class TrainedRun:
    """What an export needs from a run directory."""

    run_dir: Path
    run_id: str
    skills: int
    hidden: tuple[int, ...]
    layers: tuple[Layer, ...]  # ReLU between layers; the last one cut to the A mean outputs
    network: Any = field(repr=False)  # the torch TanhGaussianPolicies, the parity reference
    obs_mean: NDArray[np.float32]  # (D,)
    obs_std: NDArray[np.float32]  # (D,)
    action_low: NDArray[np.float32]  # (A,)
    action_high: NDArray[np.float32]  # (A,)
    observation_names: tuple[str, ...]
    action_names: tuple[str, ...]
    control_dt: float
    env: str | None  # character name; None for a game's own data
    env_id: str | None  # Gymnasium id, e.g. npcskills/Runner-v0
    algorithm: str
    epsilon: float
    kl_estimates: tuple[float, ...]
    data_sha256: str
    config_sha256: str  # sha256 of config.yaml's bytes
    parity_observations: NDArray[np.float32]  # (P, D) offline rows saved at training time
    data_low: NDArray[np.float32]  # (D,) the offline data's minimum per feature
    data_high: NDArray[np.float32]  # (D,) and maximum

    @property
    def obs_dim(self) -> int:
        return len(self.observation_names)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)

    @classmethod
    def from_run_dir(cls, run_dir: Path) -> TrainedRun:
        """Read ``run_dir`` (UserError naming the file when something is missing or wrong)."""
        run = load_completed(run_dir)
        saved = run.policies
        network = saved.network()
        layers = tuple(
            Layer(np.ascontiguousarray(w.numpy(), dtype=np.float32),
                  np.ascontiguousarray(b.numpy(), dtype=np.float32))
            for w, b in network.mean_layers()
        )
        env_id = saved.env_id
        if saved.env is not None and env_id is None:
            from npcskills.envs import env_id as make_env_id

            env_id = make_env_id(saved.env)
        return cls(
            run_dir=run_dir,
            run_id=run.run_id,
            skills=saved.skills,
            hidden=saved.hidden,
            layers=layers,
            network=network,
            obs_mean=saved.obs_mean,
            obs_std=saved.obs_std,
            action_low=saved.action_low,
            action_high=saved.action_high,
            observation_names=saved.observation_names,
            action_names=saved.action_names,
            control_dt=saved.control_dt,
            env=saved.env,
            env_id=env_id,
            algorithm=saved.algorithm,
            epsilon=saved.epsilon,
            kl_estimates=saved.kl_estimates,
            data_sha256=saved.data_sha256,
            config_sha256=run.config_sha256,
            parity_observations=saved.parity_observations,
            data_low=saved.data_low,
            data_high=saved.data_high,
        )
