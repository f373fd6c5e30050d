"""A completed training run as an exporter sees it: weights as numpy arrays, names, bounds.

Every backend reads a run directory through :func:`load_run`, so the checks on what a run
holds (completed, ``policies.pt`` readable and consistent) live in one place.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from npcskills.errors import UserError

_LAYER_KEY = re.compile(r"^body\.net\.(\d+)\.(weight|bias)$")


@dataclass(frozen=True)
class Layer:
    """One ensemble linear layer, ``y = x @ weight + bias`` for every skill."""

    weight: NDArray[np.float32]  # (Z, in, out)
    bias: NDArray[np.float32]  # (Z, out)


@dataclass(frozen=True)
class TrainedRun:
    """What an export needs from a run directory (``policies.pt``, summary, config)."""

    run_dir: Path
    run_id: str
    skills: int
    hidden: tuple[int, ...]
    layers: tuple[Layer, ...]  # ReLU between layers; the last one cut to the A mean outputs
    state_dict: dict[str, Any]  # the torch state dict, for the parity reference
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
    dataset_path: Path | None  # the offline dataset, for the parity observations

    @property
    def obs_dim(self) -> int:
        return len(self.observation_names)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)


def latest_run(root: Path = Path("runs")) -> Path:
    """The most recent completed run under ``root`` (by summary.json mtime, then name)."""
    candidates = []
    for summary in root.glob("*/summary.json") if root.is_dir() else []:
        try:
            status = json.loads(summary.read_text(encoding="utf-8")).get("status")
        except (OSError, ValueError):
            continue
        if status == "completed" and (summary.parent / "policies.pt").is_file():
            candidates.append((summary.stat().st_mtime, summary.parent.name, summary.parent))
    if not candidates:
        raise UserError(f"no completed run under {root}/; give one with --run RUN_DIR")
    return max(candidates)[2]


def load_run(run_dir: Path) -> TrainedRun:
    """Read ``run_dir`` (UserError naming the file when something is missing or wrong)."""
    import torch

    summary_path, policies_path, config_path = (
        run_dir / "summary.json",
        run_dir / "policies.pt",
        run_dir / "config.yaml",
    )
    for path in (summary_path, policies_path, config_path):
        if not path.is_file():
            raise UserError(f"{run_dir}: not a completed run directory (no {path.name})")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise UserError(f"{summary_path}: not valid JSON ({exc})") from None
    if summary.get("status") != "completed":
        status = summary.get("status")
        raise UserError(f"{summary_path}: the run is not completed (status {status!r})")
    try:
        payload = torch.load(policies_path, weights_only=True)
    except Exception as exc:  # a truncated or foreign file: torch raises many kinds
        raise UserError(f"{policies_path}: cannot be read ({type(exc).__name__}: {exc})") from None
    missing = [
        k
        for k in ("policies", "hidden", "skills", "obs_mean", "obs_std", "action_low",
                  "action_high", "observation_names", "action_names", "control_dt", "env",
                  "algorithm", "epsilon", "kl_estimates", "data_sha256")
        if k not in payload
    ]
    if missing:
        raise UserError(f"{policies_path}: missing {', '.join(missing)}")
    state = {k: v.detach().cpu() for k, v in payload["policies"].items()}
    act_dim = len(payload["action_names"])
    layers = _layers(policies_path, state, act_dim)
    env = payload["env"]
    env_id = payload.get("env_id")
    if env is not None and env_id is None:
        from npcskills.envs import env_id as make_env_id

        env_id = make_env_id(env)
    dataset = (summary.get("data") or {}).get("dataset")
    run = TrainedRun(
        run_dir=run_dir,
        run_id=str(summary.get("run_id") or run_dir.name),
        skills=int(payload["skills"]),
        hidden=tuple(int(h) for h in payload["hidden"]),
        layers=layers,
        state_dict=state,
        obs_mean=payload["obs_mean"].numpy().astype(np.float32),
        obs_std=payload["obs_std"].numpy().astype(np.float32),
        action_low=payload["action_low"].numpy().astype(np.float32),
        action_high=payload["action_high"].numpy().astype(np.float32),
        observation_names=tuple(payload["observation_names"]),
        action_names=tuple(payload["action_names"]),
        control_dt=float(payload["control_dt"]),
        env=env,
        env_id=env_id,
        algorithm=str(payload["algorithm"]),
        epsilon=float(payload["epsilon"]),
        kl_estimates=tuple(float(v) for v in payload["kl_estimates"]),
        data_sha256=str(payload["data_sha256"]),
        config_sha256=hashlib.sha256(config_path.read_bytes()).hexdigest(),
        dataset_path=Path(dataset) if dataset else None,
    )
    _check_shapes(policies_path, run)
    return run


def _layers(where: Path, state: dict[str, Any], act_dim: int) -> tuple[Layer, ...]:
    found: dict[int, dict[str, NDArray[np.float32]]] = {}
    for key, tensor in state.items():
        match = _LAYER_KEY.match(key)
        if match is None:
            raise UserError(f"{where}: unexpected policy parameter '{key}'")
        found.setdefault(int(match.group(1)), {})[match.group(2)] = tensor.numpy().astype(
            np.float32
        )
    layers = []
    for index in sorted(found):
        weight, bias = found[index]["weight"], found[index]["bias"]  # (Z, in, out), (Z, 1, out)
        layers.append(Layer(weight, bias[:, 0, :]))
    if not layers:
        raise UserError(f"{where}: the policies hold no layers")
    last = layers[-1]
    # the last layer outputs [mean, log_std]; the deterministic action needs the mean only
    layers[-1] = Layer(
        np.ascontiguousarray(last.weight[:, :, :act_dim]),
        np.ascontiguousarray(last.bias[:, :act_dim]),
    )
    return tuple(layers)


def _check_shapes(where: Path, run: TrainedRun) -> None:
    sizes = [run.obs_dim, *run.hidden, run.act_dim]
    got = [run.layers[0].weight.shape[1], *(layer.weight.shape[2] for layer in run.layers)]
    if got != sizes or any(layer.weight.shape[0] != run.skills for layer in run.layers):
        raise UserError(f"{where}: layer sizes {got} do not match the names and hidden {sizes}")
    for name, array, size in (
        ("obs_mean", run.obs_mean, run.obs_dim),
        ("obs_std", run.obs_std, run.obs_dim),
        ("action_low", run.action_low, run.act_dim),
        ("action_high", run.action_high, run.act_dim),
    ):
        if array.shape != (size,):
            raise UserError(f"{where}: {name} has shape {array.shape}, expected ({size},)")
    if len(run.kl_estimates) != run.skills:
        raise UserError(f"{where}: {len(run.kl_estimates)} KL estimates for {run.skills} skills")
