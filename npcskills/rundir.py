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
- ``train.lock``     held (``flock``) by the one process training the run, with its pid

Every file is checked where it is read: a tampered or truncated one is one line naming it
(:class:`~npcskills.errors.UserError`), never a traceback or a loop. JSON is read through
:mod:`npcskills.untrusted` (bounded in size, depth and integers), and every file is opened
in place: a symbolic link planted in a run folder is refused, never read through or written
through (``train.lock`` and ``train.log`` are opened with ``O_NOFOLLOW``; the rest is
written by renaming over the destination).

``RUN_FORMAT`` is stored in ``policies.pt``; runs from before it existed fail to load with
one line saying so.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import IO, Any

import numpy as np
import torch
from numpy.typing import NDArray

from npcskills.config.loading import dump_yaml, load_config
from npcskills.config.schema import TrainConfig
from npcskills.data.traces import ExpertTraces
from npcskills.envs import env_id as make_env_id
from npcskills.errors import UserError
from npcskills.fileio import (
    atomic_write_text,
    atomic_write_with,
    file_sha256,
    not_a_file,
    open_appending,
    open_for_reading,
    open_lock_file,
)
from npcskills.networks import TanhGaussianPolicies
from npcskills.stacking import episode_steps, stack_offline, stacked_names
from npcskills.untrusted import loads_json, read_bytes, read_json, read_text

try:
    import fcntl  # POSIX; Windows has no flock (docs/training.md)
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

CONFIG = "config.yaml"
CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"
LOG = "train.log"
POLICIES = "policies.pt"
RATIOS = "ratios.npz"
SUMMARY = "summary.json"
LOCK = "train.lock"
EVAL_DIR = "eval"
TRACE_SUFFIXES = (".npz", ".csv")
CONFIG_MAX_BYTES = 1024 * 1024
SUMMARY_MAX_BYTES = 16 * 1024 * 1024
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
    parity_observations: NDArray[np.float32]  # (R, I) offline policy inputs, evenly spaced
    data_low: NDArray[np.float32]  # (I,) their per-column minimum
    data_high: NDArray[np.float32]  # (I,) and maximum (the parity check's in-range box)
    policy_features: tuple[str, ...] = ()  # (P,) what each policy reads per frame; () = all
    history: int = 1  # frames per input: I = history * P
    where: str = field(default=POLICIES, compare=False)  # for messages

    def __post_init__(self) -> None:
        if not self.policy_features:  # runs from before policy_features read every feature
            object.__setattr__(self, "policy_features", tuple(self.observation_names))
        names = set(self.observation_names)
        unknown = [n for n in self.policy_features if n not in names]
        if unknown or self.history < 1:
            raise UserError(f"{self.where}: policy_features {unknown} are not observation "
                            f"names, or history {self.history} < 1")
        d, a, i = len(self.observation_names), len(self.action_names), self.input_dim
        for name, size in (("obs_mean", d), ("obs_std", d), ("data_low", i), ("data_high", i),
                           ("action_low", a), ("action_high", a)):
            array = getattr(self, name)
            if array.shape != (size,):
                raise UserError(f"{self.where}: {name} has shape {array.shape}, expected ({size},)")
            array.setflags(write=False)
        if self.parity_observations.ndim != 2 or self.parity_observations.shape[1] != i:
            raise UserError(
                f"{self.where}: parity_observations has shape "
                f"{self.parity_observations.shape}, expected (R, {i})"
            )
        self.parity_observations.setflags(write=False)
        for name in ("parity_observations", "data_low", "data_high"):
            if not np.isfinite(getattr(self, name)).all():
                raise UserError(f"{self.where}: {name} holds non-finite values; not a file "
                                "npcskills wrote")
        if (self.data_low > self.data_high).any():
            raise UserError(f"{self.where}: data_low is above data_high in some column")
        if len(self.kl_estimates) != self.skills:
            raise UserError(
                f"{self.where}: {len(self.kl_estimates)} KL estimates for {self.skills} skills"
            )
        # the layer sizes are checked where the weights are loaded: network()

    @property
    def obs_dim(self) -> int:
        """D, the character's (the dataset's) observation width."""
        return len(self.observation_names)

    @property
    def policy_columns(self) -> NDArray[np.int64]:
        """(P,) the columns of the full observation that each frame of the input holds."""
        index = {n: c for c, n in enumerate(self.observation_names)}
        return np.array([index[n] for n in self.policy_features], dtype=np.int64)

    @property
    def input_dim(self) -> int:
        """I = history * P, the width of what the policies (and the exported asset) read."""
        return self.history * len(self.policy_features)

    @property
    def input_names(self) -> list[str]:
        """The I input columns' names, oldest frame first (npcskills.stacking)."""
        return stacked_names(self.policy_features, self.history)

    @property
    def input_mean(self) -> NDArray[np.float32]:
        """(I,) the normalisation of the input: each frame's columns' ``obs_mean``."""
        return np.tile(self.obs_mean[self.policy_columns], self.history)

    @property
    def input_std(self) -> NDArray[np.float32]:
        return np.tile(self.obs_std[self.policy_columns], self.history)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)

    def network(self) -> TanhGaussianPolicies:
        """The torch policies, rebuilt from the saved weights (eval mode)."""
        try:
            return TanhGaussianPolicies.from_state(
                self.skills, self.input_dim, self.act_dim, list(self.hidden), self.state_dict
            )
        except RuntimeError as exc:  # load_state_dict: missing, unexpected or misshapen
            detail = " ".join(str(exc).split())[:300]
            raise UserError(f"{self.where}: the policy weights do not fit ({detail})") from None

    def to_payload(self) -> dict[str, Any]:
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
            "policy_features": list(self.policy_features),
            "history": self.history,
        }

    @classmethod
    def from_payload(cls, where: Path, payload: Any) -> SavedPolicies:
        _check_policies_format(where, payload)
        fields = _PayloadFields(where, payload)
        weights = fields.checked("policies", _is_tensor_dict, "a dict of tensors")
        return cls(
            skills=fields.checked("skills", _is_count, "a count"),
            hidden=tuple(fields.checked("hidden", _is_layer_sizes, "a list of layer sizes")),
            state_dict={k: v.detach().cpu() for k, v in weights.items()},
            obs_mean=fields.array("obs_mean"),
            obs_std=fields.array("obs_std"),
            action_low=fields.array("action_low"),
            action_high=fields.array("action_high"),
            observation_names=tuple(fields.checked("observation_names", _is_texts,
                                                   "a list of names")),
            action_names=tuple(fields.checked("action_names", _is_texts, "a list of names")),
            control_dt=float(fields.checked("control_dt", _is_number, "a number")),
            env=fields.checked("env", _is_text_or_none, "a name or None"),
            env_id=fields.checked("env_id", _is_text_or_none, "an id or None"),
            algorithm=fields.checked("algorithm", _is_text, "a name"),
            epsilon=float(fields.checked("epsilon", _is_number, "a number")),
            kl_estimates=tuple(float(v) for v in fields.checked(
                "kl_estimates", _is_numbers, "a list of numbers")),
            data_sha256=fields.checked("data_sha256", _is_text, "a sha256"),
            parity_observations=fields.array("parity_observations"),
            data_low=fields.array("data_low"),
            data_high=fields.array("data_high"),
            # absent in runs from before policy_features and history: every feature, 1
            policy_features=tuple(fields.checked("policy_features", _is_texts, "a list of names"))
            if "policy_features" in payload else (),
            history=fields.checked("history", _is_count, "a count") if "history" in payload else 1,
            where=str(where),
        )


_POLICIES_KEYS = ("policies", "hidden", "skills", "obs_mean", "obs_std", "action_low",
                  "action_high", "observation_names", "action_names", "control_dt", "env",
                  "env_id", "algorithm", "epsilon", "kl_estimates", "data_sha256",
                  "parity_observations", "data_low", "data_high")
"""The keys every policies.pt of this run format holds (policy_features and history may be
absent: runs from before them)."""


def _check_policies_format(where: Path, payload: Any) -> None:
    """A dict of this run format with every key of :data:`_POLICIES_KEYS`."""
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
    missing = [k for k in _POLICIES_KEYS if k not in payload]
    if missing:
        raise UserError(f"{where}: missing {', '.join(missing)}")


class _PayloadFields:
    """The fields of a loaded policies.pt, each type-checked where it is read (one line
    naming the file and the key when it is not what it should be)."""

    def __init__(self, where: Path, payload: dict[str, Any]) -> None:
        self.where, self.payload = where, payload

    def checked(self, key: str, ok: Callable[[Any], bool], expected: str) -> Any:
        value = self.payload[key]
        if not ok(value):
            shown = type(value).__name__ if isinstance(value, torch.Tensor) else repr(value)
            raise UserError(f"{self.where}: '{key}' is {shown[:60]}, expected {expected}")
        return value

    def array(self, key: str) -> NDArray[np.float32]:
        tensor = self.checked(key, lambda v: isinstance(v, torch.Tensor), "a tensor")
        return np.array(tensor.numpy(), dtype=np.float32)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


def _is_text(v: Any) -> bool:
    return isinstance(v, str)


def _is_text_or_none(v: Any) -> bool:
    return v is None or _is_text(v)


def _is_texts(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and all(isinstance(n, str) for n in v)


def _is_numbers(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and all(_is_number(x) for x in v)


def _is_layer_sizes(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and all(_is_count(h) for h in v)


def _is_tensor_dict(v: Any) -> bool:
    return isinstance(v, dict) and all(
        isinstance(k, str) and isinstance(t, torch.Tensor) for k, t in v.items()
    )


def torch_load(path: Path) -> Any:
    """``torch.load(weights_only=True)`` of a run file, or one line saying why it cannot be
    read (torch's refusal of a pickled object is eight lines; this is one)."""
    try:
        with open_for_reading(path, follow=False) as f:
            return torch.load(f, weights_only=True)
    except UserError:
        raise
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" in str(exc):
            raise UserError(f"{path}: holds pickled Python objects, which npcskills does not "
                            "load (torch.load weights_only); not a file npcskills wrote") from None
        raise UserError(f"{path}: cannot be read ({_first_line(exc)})") from None
    except Exception as exc:  # a truncated or foreign file: torch raises many kinds
        raise UserError(f"{path}: cannot be read ({type(exc).__name__}: "
                        f"{_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return (text.splitlines()[0] if text else type(exc).__name__)[:200]


def parity_sample(
    observations: NDArray[np.float32], episode_ids: NDArray[np.int64],
    columns: NDArray[np.int64], history: int,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """The policy inputs ``(R, history * P)`` of up to :data:`PARITY_ROWS` evenly spaced
    offline rows (``columns`` of each row's last ``history`` frames, zeros before its
    episode's start), and the per-column min and max over every row's input."""
    steps = episode_steps(episode_ids)
    n = len(observations)
    rows = np.unique(np.linspace(0, n - 1, min(n, PARITY_ROWS)).astype(np.int64))
    sample = stack_offline(observations, columns, rows, steps, history)
    low = np.full(history * len(columns), np.inf, dtype=np.float32)
    high = np.full(history * len(columns), -np.inf, dtype=np.float32)
    for start in range(0, n, 65536):  # by chunks: never the whole data stacked at once
        chunk = stack_offline(observations, columns, np.arange(start, min(n, start + 65536)),
                              steps, history)
        low, high = np.minimum(low, chunk.min(axis=0)), np.maximum(high, chunk.max(axis=0))
    return sample, low, high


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
class Layer:
    """One ensemble linear layer of the policies' mean, ``y = x @ weight + bias`` for every
    skill (ReLU between consecutive layers)."""

    weight: NDArray[np.float32]  # (Z, in, out)
    bias: NDArray[np.float32]  # (Z, out)


@dataclass(frozen=True)
class CompletedRun:
    """A completed run directory, checked: summary, config and policies; the one view of a
    finished run that export, eval, report and demo read (everything else on demand)."""

    path: Path
    summary: dict[str, Any]
    config: TrainConfig
    config_text: str
    policies: SavedPolicies

    @property
    def run_id(self) -> str:
        return str(self.summary.get("run_id") or self.path.name)

    @property
    def skills(self) -> int:
        return self.policies.skills

    @property
    def character(self) -> str | None:
        """The built-in character the run trained on (None: a game's own files)."""
        return self.policies.env

    @property
    def simulator(self) -> str:
        """The character whose simulator runs this run's skills (eval, report, demo); a run
        from a game's own files has none (one line saying so)."""
        if self.policies.env is None:
            raise UserError(
                f"{self.path}: trained on a game's own data (no character), so there is no "
                "simulator to evaluate it in")
        return self.policies.env

    @cached_property
    def env_id(self) -> str | None:
        """The Gymnasium id (resolved from the character for runs that did not save it)."""
        saved = self.policies
        if saved.env is not None and saved.env_id is None:
            return make_env_id(saved.env)
        return saved.env_id

    @cached_property
    def network(self) -> TanhGaussianPolicies:
        """The torch policies (eval mode), rebuilt once."""
        return self.policies.network()

    @cached_property
    def layers(self) -> tuple[Layer, ...]:
        """The layers of the policies' deterministic pre-tanh mean, as float32 arrays: the
        last one cut to the A mean outputs (``TanhGaussianPolicies.mean_layers``)."""
        return tuple(Layer(np.ascontiguousarray(w.numpy(), dtype=np.float32),
                           np.ascontiguousarray(b.numpy(), dtype=np.float32))
                     for w, b in self.network.mean_layers())

    @cached_property
    def traces(self) -> ExpertTraces:
        """The expert traces the run trained on (:attr:`traces_path`, checked), read once."""
        return ExpertTraces.load(self.traces_path)

    @property
    def expert_features(self) -> tuple[str, ...]:
        return tuple(self.config.features.expert or self.traces.feature_names)

    @property
    def diversity_features(self) -> tuple[str, ...]:
        return tuple(self.config.features.diversity or self.policies.observation_names)

    @property
    def config_sha256(self) -> str:
        return hashlib.sha256(self.config_text.encode("utf-8")).hexdigest()

    @property
    def traces_path(self) -> Path:
        """The expert traces the run trained on, checked before anything parses them: the
        path summary.json records must name a ``.npz`` or ``.csv`` file whose sha256 is the
        one recorded beside it, so a tampered summary cannot make eval read another file
        (``../../etc/passwd``, a CSV of secrets)."""
        where = f"{self.path / SUMMARY}: data.traces"
        data = self.summary.get("data")
        name = data.get("traces") if isinstance(data, dict) else None
        expected = data.get("traces_sha256") if isinstance(data, dict) else None
        if not isinstance(name, str) or not name:
            raise UserError(f"{where} is missing")
        path = Path(name)
        if path.suffix.lower() not in TRACE_SUFFIXES:
            raise UserError(f"{where}: '{name[:200]}' is not a .npz or .csv file (not read)")
        if not isinstance(expected, str):
            raise UserError(f"{where}_sha256 is missing (a run from before npcskills checked "
                            "its traces); train the run again")
        problem = not_a_file(path)
        if problem == "no such file":
            raise UserError(f"{where}: {name[:200]}: no such file (moved since training?)")
        if problem is not None:
            raise UserError(f"{where}: {name[:200]}: {problem}; not read")
        found = file_sha256(path)
        if found != expected:
            raise UserError(f"{where}: {name[:200]} is not the file this run trained on "
                            f"(sha256 {found[:12]}..., the run's {expected[:12]}...); not read")
        return path

    def ratios(self) -> Ratios:
        path = self.path / RATIOS
        if not os.path.lexists(path):
            raise UserError(f"{self.path}: not a completed run directory (no {RATIOS})")
        try:
            with open_for_reading(path, follow=False) as raw, \
                    np.load(raw, allow_pickle=False) as f:
                ratios = Ratios(
                    f["log_eta"], f["log_eta_expert"], f["log_eta_absorbing"],
                    f["log_eta_expert_absorbing"], int(f["absorbing_count"]),
                    f["reward_expert"],
                )
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise UserError(f"{path}: cannot be read ({_first_line(exc)})") from None
        if ratios.log_eta.ndim != 2 or ratios.log_eta.shape[0] != self.policies.skills:
            raise UserError(f"{path}: log_eta has shape {ratios.log_eta.shape}, expected "
                            f"({self.policies.skills}, N)")
        return ratios

    def metrics(self) -> list[dict[str, float]]:
        return read_metrics(self.path, self.policies.skills)


def read_summary(run_dir: Path) -> dict[str, Any]:
    """``summary.json`` of a completed run (UserError saying what is missing or wrong)."""
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: no such run directory")
    path = run_dir / SUMMARY
    if not os.path.lexists(path):
        hint = (
            " (training did not finish: resume it with npcskills train --resume)"
            if (run_dir / CHECKPOINT).exists()
            else ""
        )
        raise UserError(f"{run_dir}: not a completed run, {SUMMARY} is missing{hint}")
    summary = read_json(path, follow=False)
    if not isinstance(summary, dict):
        raise UserError(f"{path}: expected a JSON object, got a {type(summary).__name__}")
    if summary.get("status") != "completed":
        raise UserError(f"{path}: status is {summary.get('status')!r:.80}, not 'completed'")
    return summary


def read_config_text(run_dir: Path) -> str:
    path = run_dir / CONFIG
    if not os.path.lexists(path):
        raise UserError(f"{run_dir}: not a run directory (no {CONFIG})")
    data = read_bytes(path, CONFIG_MAX_BYTES, follow=False)
    try:
        return data.decode("utf-8")  # bytes, so config_sha256 is the file's
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text") from None


def load_completed(run_dir: Path) -> CompletedRun:
    """A completed run (UserError naming the file when something is missing or wrong)."""
    summary = read_summary(run_dir)
    config_text = read_config_text(run_dir)
    policies_path = run_dir / POLICIES
    if not os.path.lexists(policies_path):
        raise UserError(f"{run_dir}: not a completed run directory (no {POLICIES})")
    policies = SavedPolicies.from_payload(policies_path, torch_load(policies_path))
    policies.network()  # the weights fit the names and hidden sizes, or one line says not
    return CompletedRun(
        path=run_dir,
        summary=summary,
        config=load_config(run_dir / CONFIG),
        config_text=config_text,
        policies=policies,
    )


def latest_run(root: Path = Path("runs")) -> Path:
    """The most recent completed run under ``root`` (by summary.json mtime, then name). A
    run whose summary cannot be read (a folder, a pipe, a link, a tampered file) is skipped
    with a warning line on stderr naming it: one odd folder must not stop every export."""
    candidates = []
    for summary in sorted(root.glob(f"*/{SUMMARY}")) if root.is_dir() else []:
        try:
            content = read_json(summary, SUMMARY_MAX_BYTES, follow=False)
            status = content.get("status") if isinstance(content, dict) else None
            stamp = os.lstat(summary).st_mtime
        except (UserError, OSError) as exc:
            print(f"warning: skipped {summary.parent} in the search for the latest run: "
                  f"{str(exc).removeprefix(str(summary) + ': ')}", file=sys.stderr)
            continue
        if status == "completed" and (summary.parent / POLICIES).is_file():
            candidates.append((stamp, summary.parent.name, summary.parent))
    if not candidates:
        raise UserError(f"no completed run under {root}/; give one with --run RUN_DIR")
    return max(candidates)[2]


def read_metrics(run_dir: Path, skills: int | None = None) -> list[dict[str, float]]:
    """The rows of ``metrics.jsonl`` (none when the file is missing). Every line must be a
    JSON object of numbers (NaN allowed) holding the keys the pictures draw for ``skills``
    skills; a line that is not is one error naming it (the file is written atomically, so a
    bad line was put there by hand)."""
    path = run_dir / METRICS
    if not os.path.lexists(path):
        return []
    text = read_text(path, follow=False)
    needed = {"iteration", "train/skill_accuracy", "train/expert_accuracy"}
    needed |= {f"train/{k}/{z}" for z in range(skills or 0) for k in ("kl", "imitation_weight")}
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        try:
            row = loads_json(line, f"{path}: line {number}")
        except UserError as exc:
            if "not valid JSON" not in str(exc):
                raise
            raise UserError(f"{path}: line {number} is not JSON: {line[:60]!r}") from None
        if not isinstance(row, dict) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in row.values()
        ):
            raise UserError(f"{path}: line {number} is not a JSON object of numbers: "
                            f"{line[:60]!r}")
        missing = sorted(needed - set(row)) if skills is not None else []
        if missing:
            raise UserError(f"{path}: line {number} lacks '{missing[0]}'")
        rows.append(row)
    return rows


# -- what training writes -------------------------------------------------------------------
def is_completed(run_dir: Path) -> bool:
    return (run_dir / SUMMARY).is_file()


def has_run(run_dir: Path) -> bool:
    """Training got as far as its first checkpoint (or finished): a run to resume or keep.
    A folder holding only ``config.yaml`` and ``train.log`` stopped before that (bad data,
    Ctrl-C during collection, a full disk) and may be started over (docs/training.md)."""
    return (run_dir / CHECKPOINT).exists() or (run_dir / SUMMARY).exists()


def has_config(run_dir: Path) -> bool:
    return (run_dir / CONFIG).exists()


def checkpoint_path(run_dir: Path) -> Path:
    return run_dir / CHECKPOINT


def log_path(run_dir: Path) -> Path:
    return run_dir / LOG


def open_log(path: Path) -> IO[str]:
    """``train.log`` opened for appending, never through a link planted in its place."""
    return open_appending(path)


def write_config(run_dir: Path, config: TrainConfig) -> None:
    atomic_write_text(run_dir / CONFIG, dump_yaml(config))


def read_config(run_dir: Path) -> TrainConfig:
    read_config_text(run_dir)  # the one-line error when it is missing
    return load_config(run_dir / CONFIG)


@dataclass(frozen=True)
class Checkpoint:
    """``checkpoint.pt``: the trainer's state, the wall time so far, and what the run started
    from (its resolved config and its input files' sha256), so that a resume can refuse an
    edited ``config.yaml`` or changed data. ``started`` is empty in checkpoints from before
    it was stored."""

    trainer: dict[str, Any]
    wall_seconds: float
    started: dict[str, Any]


def save_checkpoint(run_dir: Path, checkpoint: Checkpoint) -> None:
    """Streamed into the temporary file: a buffer and its ``getvalue()`` held the checkpoint
    twice in memory (two copies of the [Z, R] ratios, 400 MB at 10M rows)."""
    payload = {"trainer": checkpoint.trainer, "wall_seconds": checkpoint.wall_seconds,
               "started": checkpoint.started}
    atomic_write_with(run_dir / CHECKPOINT, lambda f: torch.save(payload, f))


def load_checkpoint(run_dir: Path) -> Checkpoint:
    """The last checkpoint, its fields' types checked (the trainer checks its own state)."""
    path = run_dir / CHECKPOINT
    if not os.path.lexists(path):
        raise UserError(f"{path}: missing")
    state = torch_load(path)
    if not isinstance(state, dict) or not isinstance(state.get("trainer"), dict):
        raise UserError(f"{path}: not a checkpoint (no trainer state)")
    wall = state.get("wall_seconds")
    if isinstance(wall, bool) or not isinstance(wall, (int, float)) or not math.isfinite(wall):
        raise UserError(f"{path}: wall_seconds is {wall!r:.40}, expected a number")
    started = state.get("started", {})
    if not isinstance(started, dict):
        raise UserError(f"{path}: 'started' is a {type(started).__name__}, expected a dict")
    return Checkpoint(state["trainer"], float(wall), started)


class RunLock:
    """``train.lock``: one training process per run directory.

    The lock is ``flock`` on the file (released by the kernel when its holder dies, however
    it dies), and the file holds the holder's pid for the message. A lock file left by a
    dead process (kill -9, a crash) is therefore stale by construction: the next
    :meth:`acquire` takes it over and says whose it was.
    """

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / LOCK
        self._fd: int | None = None
        self.stale_pid: int | None = None  # the dead holder whose lock was taken over

    def acquire(self) -> RunLock:
        if fcntl is None:  # Windows: no flock, no lock (docs/training.md)
            return self
        while True:
            fd = open_lock_file(self.path)  # never through a link: it truncates the file
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_pid(fd)
                os.close(fd)
                raise UserError(
                    f"{self.path.parent}: process {holder or '?'} is training this run (it "
                    f"holds {LOCK}); wait for it, or stop it first"
                ) from None
            # the file may have been removed and made again while we waited: lock that one
            if os.path.exists(self.path) and os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                break
            os.close(fd)
        self.stale_pid = _read_pid(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self._fd)  # closing drops the flock
        self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


def write_metrics(run_dir: Path, rows: list[dict[str, float]]) -> None:
    lines = "".join(json.dumps(m, sort_keys=True) + "\n" for m in rows)
    atomic_write_text(run_dir / METRICS, lines)


def write_policies(run_dir: Path, policies: SavedPolicies) -> None:
    payload = policies.to_payload()
    atomic_write_with(run_dir / POLICIES, lambda f: torch.save(payload, f))


def write_ratios(run_dir: Path, ratios: Ratios) -> None:
    """Streamed into the temporary file, as the checkpoint (the [Z, R] ratios once)."""
    arrays: dict[str, Any] = {
        "log_eta": ratios.log_eta,
        "log_eta_expert": ratios.log_eta_expert,
        "log_eta_absorbing": ratios.log_eta_absorbing,
        "log_eta_expert_absorbing": ratios.log_eta_expert_absorbing,
        "absorbing_count": np.int64(ratios.absorbing_count),
        "reward_expert": ratios.reward_expert,
    }
    atomic_write_with(run_dir / RATIOS, lambda f: np.savez(f, **arrays))


def write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    atomic_write_text(run_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")
