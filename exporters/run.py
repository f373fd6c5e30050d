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

from npcskills.rundir import SavedPolicies, latest_run, load_completed

__all__ = ["Layer", "TrainedRun", "latest_run"]


@dataclass(frozen=True)
class Layer:
    """One ensemble linear layer, ``y = x @ weight + bias`` for every skill."""

    weight: NDArray[np.float32]  # (Z, in, out)
    bias: NDArray[np.float32]  # (Z, out)


@dataclass(frozen=True)
class TrainedRun:
    """What an export needs from a run directory: the saved policies (names, bounds,
    normalisation, parity sample) and what the run adds to them."""

    run_dir: Path
    run_id: str
    config_sha256: str  # sha256 of config.yaml's bytes
    saved: SavedPolicies
    env_id: str | None  # Gymnasium id, e.g. npcskills/Runner-v0 (resolved for old runs)
    layers: tuple[Layer, ...]  # ReLU between layers; the last one cut to the A mean outputs
    network: Any = field(repr=False)  # the torch TanhGaussianPolicies, the parity reference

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
        return cls(run_dir, run.run_id, run.config_sha256, saved, env_id, layers, network)
