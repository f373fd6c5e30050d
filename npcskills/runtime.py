"""Run exported skills with onnxruntime alone: numpy and onnxruntime, no torch, no training code.

This is what a game's Python tooling (or the headless demo) loads. It is also where the
asset contract is written down once: the format version and the metadata keys (each
flavor's tensor names are its record in :mod:`npcskills.flavors`); the exporter imports
them from here.

- :meth:`SkillPolicy.load` opens one ``.onnx`` asset, checks its format version and
  metadata, and exposes names and bounds; ``policy(obs)`` maps a batch ``(B, D)`` of
  observations to actions ``(B, A)`` in the character's units, whatever the flavor.
- :meth:`SkillSet.load` opens an export folder through its ``manifest.json`` and checks
  every file's sha256 first.
- :meth:`SkillPolicy.controller` gives a :class:`SkillController`: the policy for a set of
  NPCs that keeps each one's observation history (``obs.history`` frames, zero-filled at an
  episode's start), so a game calls it with the current observation only.

Sessions run with one intra-op thread by default (``threads=``, 1 to :data:`MAX_THREADS`),
so a game's own worker threads are never competed with behind its back. Every problem with
an asset (a missing or corrupted file, a manifest entry outside its folder, a missing
metadata key, an unknown format version, observations of the wrong width, a skill index
that is not an integer) is a :class:`~npcskills.errors.UserError` that names the file.
Observations holding NaN or inf give NaN (or saturated) actions; ``nonfinite=`` says what
happens then: ``"warn"`` (the default) warns once per asset, ``"raise"`` refuses the call.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
from numpy.typing import NDArray

from npcskills.errors import UserError
from npcskills.fileio import file_sha256, inside, not_a_file
from npcskills.flavors import FLAVORS
from npcskills.stacking import ObservationHistory
from npcskills.untrusted import loads_json, read_json

FORMAT_VERSION = "1"
"""``npcskills.format_version`` of the assets this runtime reads (and the exporter writes)."""

MANIFEST = "manifest.json"
SKILL_INPUT = "skill"
"""The bundle's extra input: int64 ``[batch]``, the skill index of each row."""
BUNDLE_INDEX = "all"
"""``skill.index`` of the bundle, which holds every skill."""

METADATA_KEYS: tuple[str, ...] = (
    "npcskills.format_version",
    "npcskills.version",
    "model.flavor",
    "env.name",
    "env.id",
    "env.version",
    "obs.names",
    "obs.dim",
    "obs.mean",
    "obs.std",
    "action.names",
    "action.dim",
    "action.low",
    "action.high",
    "action.space",
    "control.dt",
    "skill.index",
    "skill.count",
    "skill.name",
    "train.algorithm",
    "train.epsilon",
    "train.kl_estimate",
    "train.run_id",
    "train.config_sha256",
    "data.sha256",
)
"""Every ``metadata_props`` key an asset carries (docs/asset-format.md says what each means)."""

HISTORY_KEYS: tuple[str, ...] = ("obs.history", "obs.frame_names")
"""Keys every export writes since ``policy_features`` and ``history``: the frames stacked in
the input and each frame's feature names. An older asset has neither: it reads as one frame
of ``obs.names``."""


MAX_NPCS = 1_000_000
"""The most NPCs one controller keeps a history for (its stack is NPCs x history x frame)."""
MANIFEST_MAX_BYTES = 16 * 1024 * 1024
"""The largest manifest read (one of 64 skills with their metadata is about 200 kB)."""

MAX_THREADS = 256
"""The most intra-op threads a session may ask for. onnxruntime starts every thread up front
(``threads=10**6`` grew past 17 GB before failing); a policy this size gains nothing beyond a
few, and no game machine has more cores than this."""
NONFINITE = ("warn", "raise")
"""What a call does with NaN or inf observations: warn once per asset, or refuse."""


def session_options(threads: int = 1) -> ort.SessionOptions:
    """Explicit thread settings: ``threads`` intra-op threads, one inter-op, sequential."""
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) \
            or not 1 <= threads <= MAX_THREADS:
        raise UserError(f"threads must be an integer from 1 to {MAX_THREADS}, got {threads!r}")
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3  # errors only: a game's log is not ours to fill
    return options


class SkillPolicy:
    """One exported asset: a single skill, or the bundle of every skill (``skill`` input)."""

    def __init__(self, path: Path, session: ort.InferenceSession, meta: dict[str, str],
                 nonfinite: str = "warn") -> None:
        self.path = path
        self.session = session
        self.metadata = dict(meta)
        self._bound = threading.local()  # per thread: IOBinding and buffers (see _run)
        self.nonfinite = _nonfinite(nonfinite)
        self._warned_nonfinite = False
        where = str(path)
        self.flavor = meta["model.flavor"]
        if self.flavor not in FLAVORS:
            raise UserError(f"{where}: unknown flavor '{self.flavor}' (model.flavor)")
        self.contract = FLAVORS[self.flavor]
        self.observation_names = _names(where, meta, "obs.names")
        self.action_names = _names(where, meta, "action.names")
        self.obs_dim = _int(where, meta, "obs.dim")
        self.act_dim = _int(where, meta, "action.dim")
        self.action_low = _floats(where, meta, "action.low")  # (A,)
        self.action_high = _floats(where, meta, "action.high")  # (A,)
        self.control_dt = _float(where, meta, "control.dt")
        self.skill_count = _int(where, meta, "skill.count")
        self.skill_name = meta["skill.name"]
        self.env_name: str | None = meta["env.name"] or None
        self.env_id: str | None = meta["env.id"] or None
        index = meta["skill.index"]
        self.is_bundle = index == BUNDLE_INDEX
        self.skill_index: int | None = None if self.is_bundle else _int(where, meta, "skill.index")
        if len(self.observation_names) != self.obs_dim:
            raise UserError(f"{where}: obs.names has {len(self.observation_names)} names, "
                            f"obs.dim says {self.obs_dim}")
        self.history = _int(where, meta, "obs.history") if "obs.history" in meta else 1
        self.frame_names: tuple[str, ...] = (
            tuple(_json(where, meta, "obs.frame_names")) if "obs.frame_names" in meta
            else self.observation_names
        )  # the features of one frame, in order
        if self.history < 1 or self.history * len(self.frame_names) != self.obs_dim:
            raise UserError(f"{where}: obs.history {self.history} frames of "
                            f"{len(self.frame_names)} obs.frame_names do not make obs.dim "
                            f"{self.obs_dim}")
        if len(self.action_names) != self.act_dim or self.action_low.shape != (self.act_dim,) \
                or self.action_high.shape != (self.act_dim,):
            raise UserError(f"{where}: action.names, action.low and action.high must each have "
                            f"action.dim = {self.act_dim} entries")
        inputs = {i.name: i for i in session.get_inputs()}
        outputs = {o.name for o in session.get_outputs()}
        expected = {self.contract.obs_input}
        if self.contract.state_input:
            expected.add(self.contract.state_input)
        if self.is_bundle:
            expected.add(SKILL_INPUT)
        if set(inputs) != expected or self.contract.action_output not in outputs:
            raise UserError(f"{where}: tensors {sorted(inputs)} -> {sorted(outputs)} do not "
                            f"match the '{self.flavor}' contract")
        width = inputs[self.contract.obs_input].shape[-1]
        if width != self.obs_dim:
            raise UserError(f"{where}: the graph takes {width} observation features, "
                            f"obs.dim says {self.obs_dim}")

    @classmethod
    def load(cls, path: str | Path, threads: int = 1, nonfinite: str = "warn") -> SkillPolicy:
        """Open ``path`` and check that it is an npcskills asset this runtime can read."""
        path = Path(path)
        options = session_options(threads)  # the bound, before any file is opened
        _nonfinite(nonfinite)
        problem = not_a_file(path)
        if problem is not None:
            raise UserError(f"{path}: {problem}")
        try:
            session = ort.InferenceSession(
                str(path), sess_options=options, providers=["CPUExecutionProvider"]
            )
        except UserError:
            raise
        except Exception as exc:  # onnxruntime raises its own types (InvalidProtobuf, Fail, ...)
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"{path}: not a readable ONNX model ({reason[:200]})") from None
        meta = dict(session.get_modelmeta().custom_metadata_map)
        version = meta.get("npcskills.format_version")
        if version is None:
            raise UserError(f"{path}: metadata key 'npcskills.format_version' is missing "
                            "(not an npcskills asset)")
        if version != FORMAT_VERSION:
            raise UserError(f"{path}: asset format version '{version}' is not supported; this "
                            f"runtime reads version {FORMAT_VERSION}")
        missing = [k for k in METADATA_KEYS if k not in meta]
        if missing:
            raise UserError(f"{path}: metadata key{'s' if len(missing) > 1 else ''} "
                            f"{', '.join(repr(k) for k in missing)} missing")
        return cls(path, session, meta, nonfinite)

    def __call__(
        self, obs: NDArray[np.floating[Any]], skills: NDArray[np.integer[Any]] | None = None
    ) -> NDArray[np.float32]:
        """Actions ``(B, A)`` in the character's units for observations ``(B, D)``.

        A single observation ``(D,)`` gives a single action ``(A,)``. The bundle needs
        ``skills`` ``(B,)``, one integer skill index per row (a float index is refused, not
        truncated). NaN or inf in ``obs``: see ``nonfinite`` in the module's docstring.
        """
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            got = x.shape[-1] if x.ndim in (1, 2) else f"shape {tuple(np.shape(obs))}"
            raise UserError(f"{self.path}: observations have {got} features; this model takes "
                            f"{self.obs_dim} ({', '.join(self.observation_names)})")
        if not np.isfinite(x).all():  # cost: benchmarks/runtime_nonfinite_check.py
            self._nonfinite_observations(x)
        rows = 1 if single else x.shape[0]
        index = None
        if self.is_bundle:
            if skills is None:
                raise UserError(f"{self.path}: the bundle needs a skill index per row (skills=)")
            given = np.asarray(skills)
            if given.dtype.kind not in "iu":
                raise UserError(f"{self.path}: skill indices must be integers, got "
                                f"{given.dtype} (a float index is not rounded)")
            index = given.astype(np.int64).reshape(-1)  # (B,)
            if index.shape[0] != rows:
                raise UserError(f"{self.path}: {index.shape[0]} skill indices for "
                                f"{rows} observations")
            if index.size and (index.min() < 0 or index.max() >= self.skill_count):
                raise UserError(f"{self.path}: skill indices must be in 0..{self.skill_count - 1}")
        elif skills is not None:
            raise UserError(f"{self.path}: holds one skill ({self.skill_name}); skills= is for "
                            "the bundle")
        out = self._run(x, index, rows)  # (B, A)
        if self.contract.action_space == "unit":  # [-1, 1] -> the character's bounds
            out = self.action_low + (out + 1.0) * 0.5 * (self.action_high - self.action_low)
        return out[0] if single else out

    def _nonfinite_observations(self, x: NDArray[np.float32]) -> None:
        """NaN or inf in the observations: refuse, or warn once per asset (``nonfinite``)."""
        rows, cols = np.nonzero(~np.isfinite(np.atleast_2d(x)))
        message = (f"{self.path}: observation '{self.observation_names[cols[0]]}' is "
                   f"{np.atleast_2d(x)[rows[0], cols[0]]} (row {rows[0]}; "
                   f"{len(rows)} non-finite value{'s' if len(rows) > 1 else ''}): "
                   "its actions are NaN or saturated")
        if self.nonfinite == "raise":
            raise UserError(message)
        if not self._warned_nonfinite:
            self._warned_nonfinite = True
            warnings.warn(message + " (warned once per asset; nonfinite='raise' refuses)",
                          RuntimeWarning, stacklevel=3)

    def _run(
        self, x: NDArray[np.float32], index: NDArray[np.int64] | None, rows: int
    ) -> NDArray[np.float32]:
        """One onnxruntime call through an IOBinding kept per thread and batch size: the
        observations are copied into a bound buffer and the action is written into a bound
        one. For one observation inside the quadruped's demo loop that cost less than
        ``session.run`` (measured: docs/results/2026-12-14-engine-side-timings.md)."""
        bound = self._bound
        if getattr(bound, "rows", None) != rows:
            bound.obs = np.empty((rows, self.obs_dim), dtype=np.float32)  # (B, D)
            bound.skill = np.empty(rows, dtype=np.int64)  # (B,), the bundle's
            bound.output = np.empty((rows, self.act_dim), dtype=np.float32)  # (B, A)
            binding = self.session.io_binding()
            binding.bind_cpu_input(self.contract.obs_input, bound.obs)
            if self.is_bundle:
                binding.bind_cpu_input(SKILL_INPUT, bound.skill)
            if self.contract.state_input:  # a placeholder the graph passes through: zeros
                bound.state = np.zeros(rows, dtype=np.float32)
                binding.bind_cpu_input(self.contract.state_input, bound.state)
            if rows:
                binding.bind_output(self.contract.action_output, "cpu", element_type=np.float32,
                                    shape=bound.output.shape, buffer_ptr=bound.output.ctypes.data)
            else:  # nothing to point at: let onnxruntime allocate the empty output
                binding.bind_output(self.contract.action_output, "cpu")
            bound.binding, bound.rows = binding, rows
        bound.obs[...] = x
        if index is not None:
            bound.skill[...] = index
        self.session.run_with_iobinding(bound.binding)
        if rows == 0:
            empty: NDArray[np.float32] = bound.binding.copy_outputs_to_cpu()[0]
            return empty
        result: NDArray[np.float32] = bound.output.copy()
        return result

    def controller(
        self, npcs: int = 1, observation_names: Sequence[str] | None = None
    ) -> SkillController:
        """This policy for ``npcs`` NPCs that keeps each one's last ``history`` frames.

        ``observation_names`` names the columns of what the game will pass (for example a
        character's full observation, of which the policy reads ``frame_names``); None: the
        game passes exactly ``frame_names``."""
        return SkillController(self, self.frame_names, self.history, npcs, observation_names,
                               where=str(self.path))

    def __repr__(self) -> str:
        return (f"SkillPolicy({self.path.name}: {self.skill_name}, {self.env_name or 'game data'}, "
                f"obs {self.obs_dim} -> action {self.act_dim}, {self.flavor})")


class SkillController:
    """A policy for ``npcs`` NPCs, each with its own observation history.

    Each call takes the NPCs' current observations only, keeps the policy's frame features
    (``frame_names``, picked out of ``observation_names`` by name), appends them to each
    NPC's stack of the last ``history`` frames, and calls the policy on the stacked
    ``(B, history * P)`` input: oldest frame first, zeros before an episode's first frame,
    as ML-Agents' ``StackingSensor`` does (docs/asset-format.md, "Observation history").
    Call :meth:`reset` for an NPC whose episode starts again. ``act`` is any batch policy
    of stacked inputs: a :class:`SkillPolicy`, or the torch policy in the evaluation.
    """

    def __init__(
        self, act: Callable[..., NDArray[np.float32]], frame_names: Sequence[str], history: int,
        npcs: int = 1, observation_names: Sequence[str] | None = None, where: str = "policy",
    ) -> None:
        self.frame_names = tuple(frame_names)
        self.observation_names = (
            tuple(observation_names) if observation_names is not None else self.frame_names
        )
        position = _distinct(where, "observation_names", self.observation_names)
        _distinct(where, "the policy's frame names", self.frame_names)
        missing = [n for n in self.frame_names if n not in position]
        if missing:
            raise UserError(f"{where}: the observations have no {', '.join(missing[:5])} "
                            f"(the policy reads {', '.join(self.frame_names[:20])})")
        self.columns = np.array([position[n] for n in self.frame_names],
                                dtype=np.int64)  # (P,)
        if isinstance(npcs, bool) or not isinstance(npcs, (int, np.integer)) \
                or not 0 <= npcs <= MAX_NPCS:
            raise UserError(f"{where}: npcs must be an integer from 0 to {MAX_NPCS}, "
                            f"got {npcs!r}")
        self.where = where
        self._act = act
        self._history = ObservationHistory(int(npcs), history, len(self.frame_names))

    @property
    def history(self) -> int:
        return self._history.history

    @property
    def npcs(self) -> int:
        return self._history.npcs

    def reset(self, npcs: Sequence[int] | NDArray[np.integer[Any]] | None = None) -> None:
        """Start the episode again for every NPC (``npcs`` None) or those listed: their
        history is zero-filled. Indices are integers in ``0..npcs-1``: -1 is not the last
        NPC, and 0.5 is not NPC 0 (each is refused with UserError)."""
        self._history.reset(None if npcs is None else self._indices(npcs, unique=False))

    def _indices(
        self, npcs: Sequence[int] | NDArray[np.integer[Any]], unique: bool
    ) -> NDArray[np.int64]:
        """``npcs`` as int64 NPC indices, each checked: an integer (not a float or a bool),
        in ``0..npcs-1`` (no counting from the end), and with ``unique`` listed once."""
        given = np.asarray(npcs)
        if given.size and given.dtype.kind not in "iu":
            raise UserError(f"{self.where}: NPC indices must be integers, got {given.dtype} "
                            "(a float index is not rounded, a bool is not an index)")
        index = given.astype(np.int64).reshape(-1)  # (B,)
        if index.size and (index.min() < 0 or index.max() >= self.npcs):
            bad = int(index[(index < 0) | (index >= self.npcs)][0])
            raise UserError(f"{self.where}: NPC indices must be in 0..{self.npcs - 1}, got {bad} "
                            "(a negative index does not count from the end)")
        if unique and len(np.unique(index)) != len(index):
            values, counts = np.unique(index, return_counts=True)
            raise UserError(f"{self.where}: NPC {int(values[counts > 1][0])} is listed twice "
                            "in one call (one observation per NPC)")
        return index

    def __call__(
        self, obs: NDArray[np.floating[Any]],
        npcs: Sequence[int] | NDArray[np.integer[Any]] | None = None,
        skills: NDArray[np.integer[Any]] | None = None,
    ) -> NDArray[np.float32]:
        """Actions ``(B, A)`` for the current observations ``(B, len(observation_names))`` of
        NPCs ``npcs`` (None: every NPC, in order; one observation ``(D,)`` for one NPC gives
        one action). ``skills``: the bundle's skill index per row."""
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        x = x[None] if single else x
        width = len(self.observation_names)
        if x.ndim != 2 or x.shape[1] != width:
            raise UserError(f"{self.where}: observations of shape {tuple(np.shape(obs))}; the "
                            f"controller takes (B, {width}) ({', '.join(self.observation_names)})")
        index = None if npcs is None else self._indices(npcs, unique=True)
        rows = self.npcs if index is None else len(index)
        if rows != len(x):
            raise UserError(f"{self.where}: {len(x)} observations for {rows} NPCs")
        stacked = self._history.push(x[:, self.columns], index)  # (B, history * P)
        out = self._act(stacked) if skills is None else self._act(stacked, skills)
        return out[0] if single else out


class SkillSet:
    """Every asset of one export folder, loaded through its manifest (sha256 checked).

    ``skills[z]`` is skill ``z``: the manifest must list every skill of ``skill.count``
    exactly once (a gap would otherwise shift every later skill down by one).
    """

    def __init__(
        self, directory: Path, manifest: dict[str, Any], skills: Sequence[SkillPolicy],
        bundle: SkillPolicy | None,
    ) -> None:
        self.directory = directory
        self.manifest = manifest
        self.skills = list(skills)
        self.bundle = bundle

    @classmethod
    def load(cls, directory: str | Path, threads: int = 1, nonfinite: str = "warn") -> SkillSet:
        directory = Path(directory)
        session_options(threads)  # the bounds, before any file is opened
        _nonfinite(nonfinite)
        path = directory / MANIFEST
        if not os.path.lexists(path):
            raise UserError(f"{directory}: no {MANIFEST} (not an npcskills export folder)")
        manifest = read_json(path, MANIFEST_MAX_BYTES, follow=False)
        try:
            version = manifest["npcskills.format_version"]
            entries = manifest["files"]
        except (ValueError, KeyError, TypeError) as exc:
            raise UserError(f"{path}: not a valid manifest ({type(exc).__name__}: {exc})") from None
        if version != FORMAT_VERSION:
            raise UserError(f"{path}: format version '{version}' is not supported; this runtime "
                            f"reads version {FORMAT_VERSION}")
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise UserError(f"{path}: 'files' must be a list of entries "
                            '{"file": ..., "sha256": ...}')
        skills: dict[int, SkillPolicy] = {}
        bundle = None
        for i, entry in enumerate(entries):
            file = inside(directory, entry.get("file"), f"{path}: files[{i}].file")
            problem = not_a_file(file)
            if problem is not None:
                raise UserError(f"{file}: listed in {MANIFEST} but "
                                + ("missing" if problem == "no such file" else problem))
            if file_sha256(file) != entry.get("sha256"):
                raise UserError(f"{file}: sha256 differs from {MANIFEST} (changed or corrupted)")
            policy = SkillPolicy.load(file, threads=threads, nonfinite=nonfinite)
            if policy.is_bundle:
                bundle = policy
                continue
            assert policy.skill_index is not None
            if policy.skill_index in skills:
                raise UserError(f"{path}: skill {policy.skill_index} is listed twice "
                                f"({skills[policy.skill_index].path.name}, {file.name})")
            skills[policy.skill_index] = policy
        if not skills:
            raise UserError(f"{path}: lists no skill")
        ordered = [skills[z] for z in sorted(skills)]
        first = ordered[0]
        missing = sorted(set(range(first.skill_count)) - set(skills))
        if missing or len(skills) != first.skill_count:
            raise UserError(f"{path}: lists skills {sorted(skills)} of skill.count "
                            f"{first.skill_count}; "
                            + (f"skill {missing[0]} is missing" if missing else
                               "indices outside 0..skill.count-1")
                            + " (skills are addressed by their index)")
        for policy in ordered[1:] + ([bundle] if bundle else []):
            if (policy.observation_names, policy.action_names, policy.env_id) != (
                first.observation_names, first.action_names, first.env_id
            ):
                raise UserError(f"{policy.path}: names or env differ from {first.path.name}")
        return cls(directory, manifest, ordered, bundle)

    @property
    def env_name(self) -> str | None:
        return self.skills[0].env_name

    @property
    def observation_names(self) -> tuple[str, ...]:
        return self.skills[0].observation_names

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.skills[0].action_names

    def __len__(self) -> int:
        return len(self.skills)

    def __getitem__(self, index: int) -> SkillPolicy:
        return self.skills[index]

    def __iter__(self) -> Iterator[SkillPolicy]:
        return iter(self.skills)


def _json(where: str, meta: dict[str, str], key: str) -> Any:
    try:
        return loads_json(meta[key], f"{where}: metadata '{key}'")
    except UserError as exc:
        if "not valid JSON" not in str(exc):
            raise
        value = meta[key][:80]
        raise UserError(f"{where}: metadata '{key}' is not valid JSON: {value!r}") from None


def _names(where: str, meta: dict[str, str], key: str) -> tuple[str, ...]:
    value = _json(where, meta, key)
    if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
        raise UserError(f"{where}: metadata '{key}' must be a JSON list of names, got "
                        f"{meta[key][:80]!r}")
    return tuple(value)


def _floats(where: str, meta: dict[str, str], key: str) -> NDArray[np.float32]:
    value = _json(where, meta, key)
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise UserError(f"{where}: metadata '{key}' must be a JSON list of numbers, got "
                        f"{meta[key][:80]!r}")
    return np.asarray(value, dtype=np.float32)


def _distinct(where: str, what: str, names: Sequence[str]) -> dict[str, int]:
    """Each name's position; UserError naming the first that is given twice (a dict, so a
    100,000-name list is checked in linear time)."""
    position: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in position:
            raise UserError(f"{where}: {what} names {name!r:.80} twice (columns "
                            f"{position[name]} and {i})")
        position[name] = i
    return position


def _nonfinite(value: str) -> str:
    if value not in NONFINITE:
        raise UserError(f"nonfinite must be one of {', '.join(NONFINITE)}, got {value!r}")
    return value


def _int(where: str, meta: dict[str, str], key: str) -> int:
    try:
        return int(meta[key])
    except ValueError:
        raise UserError(f"{where}: metadata '{key}' is not an integer: {meta[key]!r}") from None


def _float(where: str, meta: dict[str, str], key: str) -> float:
    try:
        return float(meta[key])
    except ValueError:
        raise UserError(f"{where}: metadata '{key}' is not a number: {meta[key]!r}") from None
