"""The training configuration: one dataclass, and the YAML file is that dataclass written out.

Unknown keys are an error that names the closest valid key; values are type-checked against
the annotations; ``--set a.b=value`` overrides any key (the value is read as YAML). Nothing
rewrites fields after loading, so the resolved config saved in a run directory loads back
to an equal config. Relative paths in a config file are resolved against the file's folder.
This module does not import torch.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import yaml

from npcskills.errors import UserError
from npcskills.stacking import HISTORY_MAX
from npcskills.train.algorithms import ALGORITHMS

CONSTRAINT_TOLERANCE = 1.1
"""A skill's constraint counts as met when its unclipped phi_z <= 1.1 epsilon: the multiplier
step reacts to the excess after it happens, so the last iterate can sit a little above."""


@dataclass
class DataConfig:
    """Where the offline dataset D_O and the expert traces D_E come from."""

    dataset: str | None = None
    """Path to an offline dataset (.npz, or a folder of .npy arrays, which is memory-mapped).
    Null: collect one with ``behaviour``/``episodes``."""
    traces: str | None = None
    """Path to expert traces (.npz or .csv). Null: collect ``expert_episodes`` of the expert."""
    behaviour: str = "mixed"
    """Behaviour that fills a collected offline dataset."""
    episodes: int = 200
    """Episodes of a collected offline dataset."""
    expert_episodes: int = 20
    """Episodes of collected expert traces."""
    seed: int = 0
    """Seed of the offline collection."""
    expert_seed: int = 1
    """Seed of the expert-trace collection (differs from ``seed``, so the traces are not the
    expert episodes hidden in the offline data)."""
    cache_dir: str | None = None
    """Where collected data is cached by content; null: $XDG_CACHE_HOME/npcskills."""


@dataclass
class TrainConfig:
    """Everything a training run depends on (docs/method.md names the symbols)."""

    algorithm: str = "doi"
    """doi: diverse skills under KL constraints; smodice: every skill an independent SMODICE
    expert (own seeds; the seed-noise floor of diversity); bc: behaviour cloning of all data."""
    skills: int = 5
    """|Z|, the number of skills."""
    epsilon: float = 1.0
    """The KL budget: each skill keeps KL(d_z || d_E) <= epsilon."""
    seed: int = 0
    """Fixes network initialisation and minibatch sampling."""
    character: str | None = None
    """Built-in character the data comes from (needed to collect and to evaluate); null for
    a game's own files, whose metadata then supplies names and bounds."""
    data: DataConfig = field(default_factory=DataConfig)
    """Where the offline dataset and the expert traces come from."""
    expert_features: list[str] | None = None
    """Pi_E, what the imitation constraint sees; null: every feature the traces carry."""
    diversity_features: list[str] | None = None
    """Pi_D, what the skill discriminator sees; null: every observation feature."""
    policy_features: list[str] | None = None
    """The observation features each skill's policy reads, in this order: the exported
    asset's input columns (a studio's logs may hold world positions or contact columns a
    policy should not see); null: every observation feature."""
    history: int = 1
    """k, the frames each policy reads: the last k observations of ``policy_features``,
    oldest first, zeros before an episode's first frame (ML-Agents' Stacked Vectors; the
    asset's input is then k times as wide)."""
    gamma: float = 0.99
    """Discount factor of the value functions."""
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    """Hidden layer sizes of every network ([] makes them linear)."""
    policy_hidden: list[int] | None = None
    """Hidden layer sizes of the skill policies; null: the same as ``hidden``."""
    batch_size: int = 512
    """Minibatch size of every gradient step."""
    lr: float = 3e-4
    """Adam learning rate of every network."""
    discriminator_steps: int = 1000
    """Phase 0: state-discriminator gradient steps."""
    gradient_penalty: float = 10.0
    """Weight of the state discriminator's one-sided gradient penalty max(0, |grad| - 1)^2."""
    expert_value_steps: int = 1000
    """Phase 0: expert value (KL dual) gradient steps."""
    skill_init_steps: int = 200
    """Steps fitting the skill discriminator to a k-means partition of the diversity
    features before the loop (symmetry breaking; 0 starts from its random initialisation)."""
    outer_iterations: int = 20
    """K, iterations of the alternating DOI loop."""
    value_steps: int = 100
    """Phase 1 gradient steps per outer iteration (warm-started)."""
    skill_steps: int = 50
    """Phase 2 skill-discriminator gradient steps per outer iteration."""
    policy_steps: int = 2000
    """Weighted behaviour-cloning steps of the skill policies."""
    policy_selection_episodes: int = 0
    """Episodes per skill with which a run that has a character rolls out snapshots of its
    policies (at 1/2, 2/3, 5/6 and the end of the policy phase) and keeps, per skill, the one
    that keeps the task and moves most like its ratios (docs/method.md, "Policy
    extraction"); 0: the last step's policies, as a run from files always has."""
    policy_skip_terminal_episodes: bool = False
    """Behaviour cloning gives weight 0 to every row of an episode that ends in a terminal
    (the ratios and every other phase still see them). Set it where a terminal is a failure,
    a fall, not a goal: a skill's ratios may put weight on the start of a falling episode,
    and a policy cloned from it learns the actions that led to the fall (docs/method.md,
    "Policy extraction")."""
    policy_episode_weights: bool = False
    """Behaviour cloning weights each row by its skill's mean weight over the row's episode
    instead of the row's own: the skill clones whole episodes in the shares its ratios give
    them. Where a skill's weight varies along an episode of a gait, the per-row weights
    over- and under-sample phases of the gait's cycle, and on HalfCheetah from files the
    clone ran at a fraction of the gait's pace (docs/method.md, "Policy extraction")."""
    lr_mu: float = 10.0
    """Gain of the multiplier step mu_z += lr_mu / 4 * s_z * e_z, e_z the KL's excess over
    epsilon relative to epsilon, bounded to [-1, 1], s_z an adaptive step size in (0, 1]
    (docs/method.md, "The multiplier step")."""
    mu_kp: float = 0.0
    """Proportional gain of the multipliers (a PID Lagrangian, Stooke et al. 2020): the
    imitation logit is mu_z + mu_kp e_z (e_z as in ``lr_mu``), so a skill past its budget
    gets more weight at once, not only after its integral has climbed back (0, the default:
    the step alone; docs/method.md says what was measured)."""
    mu_kd: float = 0.0
    """Derivative gain: mu_kd times the rise of e_z since the last iteration (rises only),
    damping an overshoot before it happens (0: off)."""
    mu_init: float = 0.0
    """Initial mu_z (sigma(0) = 0.5 weight on imitation)."""
    imitation_weight: float | None = None
    """Pin every sigma(mu_z) to this value in [0, 1] (no multiplier updates); null: learn
    them. 1 makes every skill the SMODICE expert (a test of the implementation)."""
    disdain_heads: int = 4
    """Skill-discriminator ensemble size k (1 turns DISDAIN off)."""
    disdain_beta: float = 0.0
    """Weight of the DISDAIN bonus in the diversity reward."""
    log_ratio_clip: float | None = None
    """Clip log eta_z to [-c, c] before use (null: no clipping)."""
    threads: int = 1
    """torch intra-op threads (fixed, so that runs are reproducible)."""
    chunk_size: int = 16384
    """Rows per chunk in full-dataset passes."""

    def policy_layers(self) -> list[int]:
        """The skill policies' hidden sizes: ``policy_hidden``, or ``hidden`` when null."""
        return list(self.policy_hidden if self.policy_hidden is not None else self.hidden)


# -- reading -----------------------------------------------------------------------------------
def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(key: str, tp: Any, value: Any) -> Any:
    """Check ``value`` of dotted ``key`` against annotation ``tp``; ints pass for floats."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        options = typing.get_args(tp)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(key, option, value)
            except UserError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise UserError(f"'{key}' must be a list of {_type_name(item)}, got {value!r}")
        return [_coerce(f"{key}[{i}]", item, v) for i, v in enumerate(value)]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise UserError(f"'{key}' must be a mapping of {tp.__name__} keys, got {value!r}")
        return _from_dict(tp, value, f"{key}.")
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in (int, float, str, bool) and (
        not isinstance(value, tp) or (tp is int and isinstance(value, bool))
    ):
        raise UserError(f"'{key}' must be {_type_name(tp)}, got {value!r}")
    return value


def _from_dict(cls: type, raw: dict[str, Any], prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in raw.items():
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise UserError(f"unknown key '{prefix}{key}'{hint}")
        kwargs[key] = _coerce(f"{prefix}{key}", hints[key], value)
    return cls(**kwargs)


def config_from_dict(raw: dict[str, Any]) -> TrainConfig:
    config: TrainConfig = _from_dict(TrainConfig, raw)
    validate(config)
    return config


def parse_overrides(pairs: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """``["a.b=3", "skills=4"]`` -> ``{"a": {"b": 3}, "skills": 4}`` (values read as YAML)."""
    tree: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--set expects key=value, got '{pair}'")
        try:
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError:
            value = text
        node = tree
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise UserError(f"--set {key}: '{part}' is not a section")
        node[parts[-1]] = value
    return tree


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(path: str | Path, overrides: tuple[str, ...] | list[str] = ()) -> TrainConfig:
    """Read a YAML config, apply ``--set`` overrides, resolve relative data paths."""
    path = Path(path)
    problem = path_problem(path)
    if problem is not None:
        raise UserError(f"the config path {problem}")
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a config file (.yaml)")
    if not path.is_file():
        raise UserError(f"{path}: no such config file")
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise UserError(f"{path}:{where} {problem}") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise UserError(f"{path}: a config is a mapping of keys, not {type(raw).__name__}")
    raw = _merge(raw, parse_overrides(overrides))
    try:
        config = config_from_dict(raw)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None
    data = config.data
    for name in ("dataset", "traces", "cache_dir"):
        value = getattr(data, name)
        if value is not None and not Path(value).expanduser().is_absolute():
            setattr(data, name, str((path.parent / value).resolve()))
    return config


def to_dict(config: TrainConfig) -> dict[str, Any]:
    return dataclasses.asdict(config)


def dump_yaml(config: TrainConfig) -> str:
    text: str = yaml.safe_dump(to_dict(config), sort_keys=False)
    return text


# -- bounds -----------------------------------------------------------------------------------
SEED_MAX = 2**32 - 1
PATH_MAX_BYTES = 4096  # Linux PATH_MAX
NAME_MAX_BYTES = 255  # one file or folder name (NAME_MAX on Linux, macOS and Windows)


@dataclass(frozen=True)
class Bound:
    """The values one config key accepts, in words, and why; the one table of them.

    Numeric bounds (``low``/``high``) are enforced by :func:`validate` from this record, for
    a list key on every item (with at most ``max_items`` items); keys without numbers
    (choices, names, paths) are checked by the code in :func:`validate` and
    :func:`check_data_paths` that ``words`` describes. ``npcskills init`` comments every key
    with ``words``; docs/training.md holds :func:`bounds_markdown` (a test compares them).
    """

    why: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    null: bool = False
    max_items: int | None = None
    text: str | None = None  # the words of a bound that has no numbers

    @property
    def numeric(self) -> bool:
        return self.low is not None or self.high is not None

    @property
    def words(self) -> str:
        if self.text is not None:
            return self.text
        low, high = _number(self.low), _number(self.high)
        if self.high is None:
            core = f"{'>' if self.low_open else '>='} {low}"
        else:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            core = f"in {left}{low}, {high}{right}"
        if self.max_items is not None:
            core = f"at most {self.max_items} sizes, each {core}"
        return core + (", or null" if self.null else "")

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` (already type-checked) is inside the bound; NaN never is."""
        if value is None:
            return self.null
        if isinstance(value, list):
            if self.max_items is not None and len(value) > self.max_items:
                return False
            return all(self._in_range(v) for v in value)
        return self._in_range(value)

    def _in_range(self, v: float) -> bool:
        above = self.low is None or (v > self.low if self.low_open else v >= self.low)
        below = self.high is None or (v < self.high if self.high_open else v <= self.high)
        return bool(above and below)


def _number(x: float | None) -> str:
    return str(int(x)) if x is not None and float(x).is_integer() else str(x)


_STEPS_WHY = "gradient steps; ten million is days on a CPU, so more is a typo"
_SEED_WHY = "numpy's and torch's generators take 32-bit seeds; a larger one overflowed torch"
_LAYERS_WHY = (
    "a 4096 x 4096 layer is 16.8 M weights per skill, and [200000, 200000] asked for 160 GB; "
    "8 layers is a typo guard (the demos use 2)"
)
_PATH_WHY = (
    f"a name over {NAME_MAX_BYTES} bytes or a path over {PATH_MAX_BYTES} bytes cannot be "
    "opened: 'File name too long'"
)

BOUNDS: dict[str, Bound] = {
    "algorithm": Bound("the trainer knows these", text=f"one of {', '.join(ALGORITHMS)}"),
    "skills": Bound(
        "every skill is a member of each batched network and a class of the skill "
        "discriminator; 1000 ran on for minutes in issue 9",
        1, 64,
    ),
    "epsilon": Bound(
        "a KL budget in nats: the runner demo's offline data measure 0.35 from the expert, "
        "100 constrains nothing, and inf made the loop's loss NaN", 0, 100,
    ),
    "seed": Bound(_SEED_WHY, 0, SEED_MAX),
    "character": Bound(
        "the built-in characters; null reads a game's own files",
        text="one of runner, walker, quadruped, or null",
    ),
    "data.dataset": Bound(
        _PATH_WHY,
        text="an existing .npz file or dataset folder (relative to this file's folder), or null",
    ),
    "data.traces": Bound(
        _PATH_WHY,
        text="an existing .npz or .csv file (relative to this file's folder), or null",
    ),
    "data.behaviour": Bound(
        "the collector runs these", text="mixed, expert, a style or random (see `npcskills envs`)"
    ),
    "data.episodes": Bound("collection time grows with it; 100000 is hours", 1, 100_000),
    "data.expert_episodes": Bound("collection time grows with it", 1, 100_000),
    "data.seed": Bound(_SEED_WHY, 0, SEED_MAX),
    "data.expert_seed": Bound(_SEED_WHY, 0, SEED_MAX),
    "data.cache_dir": Bound(_PATH_WHY, text="a folder (not a file), or null"),
    "expert_features": Bound(
        "the imitation constraint must see at least one feature; [] used to mean all of them",
        text="a non-empty list of the traces' feature names, or null (all of them)",
    ),
    "diversity_features": Bound(
        "the skill discriminator must see at least one feature; [] used to mean all of them",
        text="a non-empty list of observation feature names, or null (all of them)",
    ),
    "policy_features": Bound(
        "what each policy reads, in the asset's input order; [] would be no input at all",
        text="a non-empty list of observation feature names, each once, or null (all of them)",
    ),
    "history": Bound(
        "frames per policy input (ML-Agents' Stacked Vectors); the input grows k-fold, and "
        "16 frames at 50 Hz is a third of a second",
        1, HISTORY_MAX,
    ),
    "gamma": Bound(
        "1 drops the (1 - gamma) V(s0) term of the dual and the values diverge", 0, 1,
        low_open=True, high_open=True,
    ),
    "hidden": Bound(_LAYERS_WHY, 1, 4096, max_items=8),
    "policy_hidden": Bound(_LAYERS_WHY, 1, 4096, max_items=8, null=True),
    "batch_size": Bound(
        "rows per step; 2^17 rows of 256 units is 134 MB per layer and skill, and 10^9 was "
        "killed at 24 GB in issue 9. A batch at or above the data's rows means the whole data each "
        "value and policy step (exact; train and validate say so once)", 1, 2**17,
    ),
    "lr": Bound("Adam moves each weight by about lr a step, so above 1 it is no small step; "
                "inf was accepted", 0, 1,
                low_open=True),
    "discriminator_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "gradient_penalty": Bound("a weight beside a loss of order 1", 0, 10_000),
    "expert_value_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "skill_init_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "outer_iterations": Bound("each iteration is hundreds of steps and a checkpoint", 0, 10_000),
    "value_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "skill_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "policy_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "policy_selection_episodes": Bound(
        "rollouts: 4 snapshots x skills x this many episodes, each a full episode in the "
        "simulator", 0, 100,
    ),
    "policy_skip_terminal_episodes": Bound(
        "a switch; train.log says how many rows it takes out", text="true or false",
    ),
    "policy_episode_weights": Bound("a switch", text="true or false"),
    "lr_mu": Bound(
        "a multiplier step: the trainer clips |mu_z| at 5, so a huge one only makes mu bang "
        "between the bounds (a test does that at 1e6)", 0, 1_000_000, low_open=True,
    ),
    "mu_kp": Bound("gains on an error scaled by epsilon", 0, 100),
    "mu_kd": Bound("gains on an error scaled by epsilon", 0, 100),
    "mu_init": Bound(
        "the trainer keeps |mu_z| <= 5, sigma(mu) in [0.0067, 0.9933]; NaN and inf were "
        "accepted", -5, 5,
    ),
    "imitation_weight": Bound("a weight sigma(mu) in (0, 1]", 0, 1, low_open=True, null=True),
    "disdain_heads": Bound("an ensemble of skill discriminators", 1, 64),
    "disdain_beta": Bound("a weight beside a reward of order 1", 0, 100),
    "log_ratio_clip": Bound(
        "exp(50) is 5e21, inside float32; more is no clip at all", 0, 50,
        low_open=True, null=True,
    ),
    "threads": Bound(
        "torch's intra-op pool: 100000 crashed the process with a segmentation fault in "
        "issue 9, and more threads than cores only slow a run", 1, 256,
    ),
    "chunk_size": Bound("rows per full-dataset pass; 2^20 rows of 4096 units is 17 GB", 1, 2**20),
}
"""Every config key (dotted for ``data``) -> its bound and why (docs/training.md)."""


def bounds_markdown() -> str:
    """The bounds as the markdown table in docs/training.md."""
    rows = ["| key | bound | why |", "|---|---|---|"]
    rows += [f"| `{key}` | {b.words} | {b.why} |" for key, b in BOUNDS.items()]
    return "\n".join(rows) + "\n"


# -- checking ----------------------------------------------------------------------------------
def validate(config: TrainConfig) -> None:
    """Bounds and choices, before any work; each failure is one line naming the key."""

    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise UserError(f"'{key}' {what}, got {_value(config, key)!r}")

    for key, bound in BOUNDS.items():
        value = _value(config, key)
        if bound.numeric and not bound.accepts(value):
            raise UserError(f"'{key}' must be {bound.words}, got {value!r}: {bound.why}")
    need(config.algorithm in ALGORITHMS, "algorithm", f"must be one of {', '.join(ALGORITHMS)}")
    for key in ("expert_features", "diversity_features", "policy_features"):
        names = getattr(config, key)
        need(names is None or len(names) > 0, key,
             "must not be empty: null means every feature, [] would mean none")
        if names:
            dupes = sorted({n for n in names if names.count(n) > 1})
            need(not dupes, key, f"names {dupes[0]!r} more than once" if dupes else "")
            need(all(n for n in names), key, "must hold non-empty names")
    for key in ("dataset", "traces", "cache_dir"):
        value = getattr(config.data, key)
        if value is not None:
            problem = path_problem(value)
            if problem is not None:
                raise UserError(f"'data.{key}' {problem}: {BOUNDS['data.' + key].why}")
    if config.character is not None:
        from npcskills.envs import CHARACTER_NAMES

        need(
            config.character in CHARACTER_NAMES,
            "character",
            f"must be one of {', '.join(CHARACTER_NAMES)} or null",
        )
    if config.character is None and (config.data.dataset is None or config.data.traces is None):
        raise UserError(
            "'character' is null, so 'data.dataset' and 'data.traces' must name files "
            "(there is no character to collect data from)"
        )
    need(
        config.character is not None or config.policy_selection_episodes == 0,
        "policy_selection_episodes",
        "needs a character (selection rolls the policies out in its simulator); a run from "
        "files keeps the last step's policies, so set it to 0",
    )


def path_problem(path: str | Path) -> str | None:
    """Why ``path`` can never be opened (a name or the whole too long), or None."""
    text = str(path)
    if len(os.fsencode(text)) > PATH_MAX_BYTES:
        return f"is a path of {len(os.fsencode(text))} bytes, over {PATH_MAX_BYTES}"
    for part in Path(text).parts:
        if len(os.fsencode(part)) > NAME_MAX_BYTES:
            return (
                f"holds a name of {len(os.fsencode(part))} bytes ('{part[:20]}...'), "
                f"over {NAME_MAX_BYTES}"
            )
    return None


def check_data_paths(config: TrainConfig) -> None:
    """The config's data files exist and are files, its cache folder is not a file: checked
    before a run directory is made or data collected (each failure one line)."""
    data = config.data
    for key, kinds in (("dataset", (".npz",)), ("traces", (".npz", ".csv"))):
        value = getattr(data, key)
        if value is None:
            continue
        if key == "dataset" and Path(value).is_dir():
            check_dataset_folder(Path(value))
        else:
            check_input_file(Path(value), f"data.{key}", kinds)
    if data.cache_dir is not None and (data.dataset is None or data.traces is None):
        folder = Path(data.cache_dir).expanduser()
        if folder.exists() and not folder.is_dir():
            raise UserError(
                f"'data.cache_dir': {folder} is a file; collected data is cached in a folder"
            )


def check_dataset_folder(path: Path) -> None:
    """A folder given as the dataset must be the memory-mapped form (docs/data-formats.md):
    one line if it holds no ``metadata.json``; its arrays are checked when it is read."""
    from npcskills.data.minarifolder import minari_data_dir
    from npcskills.data.npyfolder import METADATA

    problem = path_problem(path)
    if problem is not None:
        raise UserError(f"'data.dataset' {problem}")
    if not (path / METADATA).is_file() and minari_data_dir(path) is None:
        raise UserError(
            f"{path}: is a folder without {METADATA}; 'data.dataset' must be a .npz file or a "
            "dataset folder (.npy arrays and metadata.json, written by npcskills collect, or a "
            "Minari dataset: its folder or its data/ folder)"
        )


def check_input_file(path: Path, what: str, kinds: tuple[str, ...]) -> None:
    """``path`` names an existing file ending in one of ``kinds`` (one line if not)."""
    wanted = " or ".join(f"a {k} file" for k in kinds)
    problem = path_problem(path)
    if problem is not None:
        raise UserError(f"'{what}' {problem}")
    if path.is_dir():
        raise UserError(f"{path}: is a folder; '{what}' must be {wanted}")
    if not path.is_file():
        raise UserError(f"{path}: no such file ('{what}' must be {wanted})")
    if path.suffix.lower() not in kinds:
        raise UserError(f"{path}: '{what}' must be {wanted}, not '{path.suffix or path.name}'")
    if path.suffix.lower() == ".npz":
        from npcskills.data.npz import check_is_zip

        check_is_zip(path)



def _value(config: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        config = getattr(config, part)
    return config
