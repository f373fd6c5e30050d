"""The run directory: its files, what each holds, and the only code that reads or writes them.

Training writes a run directory; export, eval, report and demo read it, all through this
module (a test patches file opening to hold every other module to that). Layout:

- ``config.yaml``    the resolved config (loading it back gives the same config)
- ``checkpoint.pt``  the trainer's whole state at the last phase end / outer iteration
                     (``torch.load(weights_only=True)``), written atomically
- ``metrics.jsonl``  one line per outer iteration
- ``train.log``      what happened, in words
- ``policies.pt``    :class:`SavedPolicies`: weights, normalisation, names, bounds, and a small
                     sample of offline observations for the export's parity check, so an
                     export never needs the dataset
- ``ratios.npz``     the final log-ratios of every skill and of the expert, ``[Z, N]`` and
                     ``[M, N]`` over the offline rows (what the evaluation's pictures show)
- ``summary.json``   the figures of the finished run (``status: completed``); written last,
                     so its presence means the run is complete

``RUN_FORMAT`` is stored in ``policies.pt``; runs from before it existed fail to load with
one line saying so.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from npcskills.errors import UserError
from npcskills.fileio import atomic_write_bytes, atomic_write_text

if TYPE_CHECKING:
    from npcskills.train.config import TrainConfig
    from npcskills.train.networks import TanhGaussianPolicies

CONFIG = "config.yaml"
CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"
LOG = "train.log"
POLICIES = "policies.pt"
RATIOS = "ratios.npz"
SUMMARY = "summary.json"
EVAL_DIR = "eval"
RUN_FORMAT = 2
"""2: ``policies.pt`` carries ``run_format`` and the parity sample; ``ratios.npz`` exists."""
PARITY_ROWS = 2000
"""Offline observations kept for the export's parity check (all of them when fewer)."""


# -- the saved policies ---------------------------------------------------------------------
@dataclass(frozen=True)
class SavedPolicies:
    """``policies.pt``: everything an export or a rollout needs, without the trainer.

    Checked when built (:meth:`__post_init__`), so a record with inconsistent shapes cannot
    exist, and arrays are read-only; weights that do not fit ``hidden`` and the names fail in
    :meth:`network`, the one place the policies are rebuilt.
    """

    skills: int
    hidden: tuple[int, ...]
    state_dict: dict[str, Any]  # TanhGaussianPolicies' torch state dict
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
    parity_observations: NDArray[np.float32]  # (P, D) offline rows, evenly spaced
    data_low: NDArray[np.float32]  # (D,) the offline data's per-feature minimum
    data_high: NDArray[np.float32]  # (D,) and maximum (the parity check's extremes)
    where: str = field(default=POLICIES, compare=False)  # for messages

    def __post_init__(self) -> None:
        d, a = len(self.observation_names), len(self.action_names)
        for name, size in (("obs_mean", d), ("obs_std", d), ("data_low", d), ("data_high", d),
                           ("action_low", a), ("action_high", a)):
            array = getattr(self, name)
            if array.shape != (size,):
                raise UserError(f"{self.where}: {name} has shape {array.shape}, expected ({size},)")
            array.setflags(write=False)
        if self.parity_observations.ndim != 2 or self.parity_observations.shape[1] != d:
            raise UserError(
                f"{self.where}: parity_observations has shape "
                f"{self.parity_observations.shape}, expected (P, {d})"
            )
        self.parity_observations.setflags(write=False)
        if len(self.kl_estimates) != self.skills:
            raise UserError(
                f"{self.where}: {len(self.kl_estimates)} KL estimates for {self.skills} skills"
            )
        # the layer sizes are checked where the weights are loaded: network()

    @property
    def obs_dim(self) -> int:
        return len(self.observation_names)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)

    def network(self) -> TanhGaussianPolicies:
        """The torch policies, rebuilt from the saved weights (eval mode)."""
        from npcskills.train.networks import TanhGaussianPolicies

        try:
            return TanhGaussianPolicies.from_state(
                self.skills, self.obs_dim, self.act_dim, list(self.hidden), self.state_dict
            )
        except RuntimeError as exc:  # load_state_dict: missing, unexpected or misshapen
            detail = " ".join(str(exc).split())[:300]
            raise UserError(f"{self.where}: the policy weights do not fit ({detail})") from None

    def to_payload(self) -> dict[str, Any]:
        import torch

        def t(a: NDArray[np.float32]) -> torch.Tensor:
            return torch.from_numpy(np.array(a, dtype=np.float32))

        return {
            "run_format": RUN_FORMAT,
            "policies": self.state_dict,
            "hidden": list(self.hidden),
            "skills": self.skills,
            "obs_mean": t(self.obs_mean),
            "obs_std": t(self.obs_std),
            "action_low": t(self.action_low),
            "action_high": t(self.action_high),
            "observation_names": list(self.observation_names),
            "action_names": list(self.action_names),
            "control_dt": self.control_dt,
            "env": self.env,
            "env_id": self.env_id,
            "algorithm": self.algorithm,
            "epsilon": self.epsilon,
            "kl_estimates": list(self.kl_estimates),
            "data_sha256": self.data_sha256,
            "parity_observations": t(self.parity_observations),
            "data_low": t(self.data_low),
            "data_high": t(self.data_high),
        }

    @classmethod
    def from_payload(cls, where: Path, payload: Any) -> SavedPolicies:
        if not isinstance(payload, dict):
            raise UserError(f"{where}: not a policies file")
        if "run_format" not in payload:
            raise UserError(
                f"{where}: made by an earlier npcskills (before run format {RUN_FORMAT}, which "
                "saves the export's parity sample); train the run again"
            )
        if payload["run_format"] != RUN_FORMAT:
            raise UserError(
                f"{where}: run format {payload['run_format']!r}; this npcskills reads "
                f"{RUN_FORMAT}"
            )
        keys = ("policies", "hidden", "skills", "obs_mean", "obs_std", "action_low",
                "action_high", "observation_names", "action_names", "control_dt", "env",
                "env_id", "algorithm", "epsilon", "kl_estimates", "data_sha256",
                "parity_observations", "data_low", "data_high")
        missing = [k for k in keys if k not in payload]
        if missing:
            raise UserError(f"{where}: missing {', '.join(missing)}")

        def arr(key: str) -> NDArray[np.float32]:
            return np.array(payload[key].numpy(), dtype=np.float32)

        try:
            return cls(
                skills=int(payload["skills"]),
                hidden=tuple(int(h) for h in payload["hidden"]),
                state_dict={k: v.detach().cpu() for k, v in payload["policies"].items()},
                obs_mean=arr("obs_mean"),
                obs_std=arr("obs_std"),
                action_low=arr("action_low"),
                action_high=arr("action_high"),
                observation_names=tuple(str(n) for n in payload["observation_names"]),
                action_names=tuple(str(n) for n in payload["action_names"]),
                control_dt=float(payload["control_dt"]),
                env=None if payload["env"] is None else str(payload["env"]),
                env_id=None if payload["env_id"] is None else str(payload["env_id"]),
                algorithm=str(payload["algorithm"]),
                epsilon=float(payload["epsilon"]),
                kl_estimates=tuple(float(v) for v in payload["kl_estimates"]),
                data_sha256=str(payload["data_sha256"]),
                parity_observations=arr("parity_observations"),
                data_low=arr("data_low"),
                data_high=arr("data_high"),
                where=str(where),
            )
        except (AttributeError, TypeError, ValueError, KeyError) as exc:
            raise UserError(f"{where}: a field has the wrong type ({exc})") from None


def parity_sample(
    observations: NDArray[np.float32],
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """Up to :data:`PARITY_ROWS` evenly spaced rows, and the per-feature min and max; (N, D)."""
    data = np.asarray(observations, dtype=np.float32)  # no copy of a float32 (mapped) array
    rows = np.unique(np.linspace(0, len(data) - 1, min(len(data), PARITY_ROWS)).astype(int))
    return np.array(data[rows]), data.min(axis=0), data.max(axis=0)


# -- a completed run ------------------------------------------------------------------------
@dataclass(frozen=True)
class Ratios:
    """``ratios.npz``: log eta per skill ``[Z, N]`` and of the expert members ``[M, N]`` over
    the offline rows; with terminals in the data, the absorbing state's (``[Z]``, ``[M]``,
    standing for ``absorbing_count`` rows; empty and 0 without terminals)."""

    log_eta: NDArray[np.float32]
    log_eta_expert: NDArray[np.float32]
    log_eta_absorbing: NDArray[np.float32]
    log_eta_expert_absorbing: NDArray[np.float32]
    absorbing_count: int
    reward_expert: NDArray[np.float32]  # (M, N) the state discriminator's R_E of each row


@dataclass(frozen=True)
class CompletedRun:
    """A completed run directory, checked: summary, config and policies."""

    path: Path
    summary: dict[str, Any]
    config: TrainConfig
    config_text: str
    policies: SavedPolicies

    @property
    def run_id(self) -> str:
        return str(self.summary.get("run_id") or self.path.name)

    @property
    def config_sha256(self) -> str:
        return hashlib.sha256(self.config_text.encode("utf-8")).hexdigest()

    @property
    def traces_path(self) -> Path:
        return Path(str((self.summary.get("data") or {}).get("traces")))

    def ratios(self) -> Ratios:
        path = self.path / RATIOS
        try:
            with np.load(path, allow_pickle=False) as f:
                return Ratios(
                    f["log_eta"], f["log_eta_expert"], f["log_eta_absorbing"],
                    f["log_eta_expert_absorbing"], int(f["absorbing_count"]),
                    f["reward_expert"],
                )
        except (OSError, KeyError, ValueError) as exc:
            raise UserError(f"{path}: cannot be read ({exc})") from None

    def metrics(self) -> list[dict[str, float]]:
        return read_metrics(self.path)


def read_summary(run_dir: Path) -> dict[str, Any]:
    """``summary.json`` of a completed run (UserError saying what is missing or wrong)."""
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: no such run directory")
    path = run_dir / SUMMARY
    if not path.is_file():
        hint = (
            " (training did not finish: resume it with npcskills train --resume)"
            if (run_dir / CHECKPOINT).exists()
            else ""
        )
        raise UserError(f"{run_dir}: not a completed run, {SUMMARY} is missing{hint}")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(summary, dict) or summary.get("status") != "completed":
        status = summary.get("status") if isinstance(summary, dict) else None
        raise UserError(f"{path}: status is {status!r}, not 'completed'")
    return summary


def read_config_text(run_dir: Path) -> str:
    path = run_dir / CONFIG
    if not path.is_file():
        raise UserError(f"{run_dir}: not a run directory (no {CONFIG})")
    try:
        return path.read_bytes().decode("utf-8")  # bytes, so config_sha256 is the file's
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text") from None


def load_completed(run_dir: Path) -> CompletedRun:
    """A completed run (UserError naming the file when something is missing or wrong)."""
    import torch

    from npcskills.train.config import load_config

    summary = read_summary(run_dir)
    config_text = read_config_text(run_dir)
    policies_path = run_dir / POLICIES
    if not policies_path.is_file():
        raise UserError(f"{run_dir}: not a completed run directory (no {POLICIES})")
    try:
        payload = torch.load(policies_path, weights_only=True)
    except Exception as exc:  # a truncated or foreign file: torch raises many kinds
        raise UserError(f"{policies_path}: cannot be read ({type(exc).__name__}: {exc})") from None
    policies = SavedPolicies.from_payload(policies_path, payload)
    policies.network()  # the weights fit the names and hidden sizes, or one line says not
    return CompletedRun(
        path=run_dir,
        summary=summary,
        config=load_config(run_dir / CONFIG),
        config_text=config_text,
        policies=policies,
    )


def latest_run(root: Path = Path("runs")) -> Path:
    """The most recent completed run under ``root`` (by summary.json mtime, then name)."""
    candidates = []
    for summary in root.glob(f"*/{SUMMARY}") if root.is_dir() else []:
        try:
            status = json.loads(summary.read_text(encoding="utf-8")).get("status")
        except (OSError, ValueError, AttributeError):
            continue
        if status == "completed" and (summary.parent / POLICIES).is_file():
            candidates.append((summary.stat().st_mtime, summary.parent.name, summary.parent))
    if not candidates:
        raise UserError(f"no completed run under {root}/; give one with --run RUN_DIR")
    return max(candidates)[2]


def read_metrics(run_dir: Path) -> list[dict[str, float]]:
    """The rows of ``metrics.jsonl`` (none when the file is missing; damaged lines skipped)."""
    path = run_dir / METRICS
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            rows.append(row)
    return rows


# -- what training writes -------------------------------------------------------------------
def is_completed(run_dir: Path) -> bool:
    return (run_dir / SUMMARY).is_file()


def has_run(run_dir: Path) -> bool:
    return (run_dir / CONFIG).exists()


def checkpoint_path(run_dir: Path) -> Path:
    return run_dir / CHECKPOINT


def log_path(run_dir: Path) -> Path:
    return run_dir / LOG


def write_config(run_dir: Path, config: TrainConfig) -> None:
    from npcskills.train.config import dump_yaml

    atomic_write_text(run_dir / CONFIG, dump_yaml(config))


def read_config(run_dir: Path) -> TrainConfig:
    from npcskills.train.config import load_config

    read_config_text(run_dir)  # the one-line error when it is missing
    return load_config(run_dir / CONFIG)


def save_checkpoint(run_dir: Path, trainer_state: dict[str, Any], wall_seconds: float) -> None:
    import torch

    buffer = io.BytesIO()
    torch.save({"trainer": trainer_state, "wall_seconds": wall_seconds}, buffer)
    atomic_write_bytes(run_dir / CHECKPOINT, buffer.getvalue())


def load_checkpoint(run_dir: Path) -> tuple[dict[str, Any], float]:
    """(trainer state, wall seconds so far) of the last checkpoint."""
    import torch

    path = run_dir / CHECKPOINT
    try:
        state = torch.load(path, weights_only=True)
        return state["trainer"], float(state["wall_seconds"])
    except Exception as exc:  # truncated, foreign or from another version
        raise UserError(f"{path}: cannot be read ({type(exc).__name__}: {exc})") from None


def write_metrics(run_dir: Path, rows: list[dict[str, float]]) -> None:
    lines = "".join(json.dumps(m, sort_keys=True) + "\n" for m in rows)
    atomic_write_text(run_dir / METRICS, lines)


def write_policies(run_dir: Path, policies: SavedPolicies) -> None:
    import torch

    buffer = io.BytesIO()
    torch.save(policies.to_payload(), buffer)
    atomic_write_bytes(run_dir / POLICIES, buffer.getvalue())


def write_ratios(run_dir: Path, ratios: Ratios) -> None:
    buffer = io.BytesIO()
    np.savez(
        buffer,
        log_eta=ratios.log_eta,
        log_eta_expert=ratios.log_eta_expert,
        log_eta_absorbing=ratios.log_eta_absorbing,
        log_eta_expert_absorbing=ratios.log_eta_expert_absorbing,
        absorbing_count=np.int64(ratios.absorbing_count),
        reward_expert=ratios.reward_expert,
    )
    atomic_write_bytes(run_dir / RATIOS, buffer.getvalue())


def write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    atomic_write_text(run_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")
