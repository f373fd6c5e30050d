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
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import yaml

from npcskills.errors import UserError
from npcskills.stacking import HISTORY_MAX
from npcskills.train.algorithms import ALGORITHMS


@dataclass
class DataConfig:
    """Where the offline dataset D_O and the expert traces D_E come from."""

    dataset: str | None = None
    """Path to an offline dataset (.npz). Null: collect one with ``behaviour``/``episodes``."""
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
    """Weight of the state discriminator's gradient penalty."""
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
    lr_mu: float = 10.0
    """Learning rate of the Lagrange multipliers mu_z."""
    mu_kp: float = 0.0
    """Proportional gain of the multipliers (a PID Lagrangian, Stooke et al. 2020): the
    imitation logit is mu_z + mu_kp (phi_z - epsilon) / epsilon, so a skill past its budget
    gets more weight at once, not only after its integral has climbed back (0, the default:
    the plain gradient step; docs/method.md says what was measured)."""
    mu_kd: float = 0.0
    """Derivative gain: mu_kd times the rise of (phi_z - epsilon) / epsilon since the last
    iteration (rises only), damping an overshoot before it happens (0: off)."""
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


# -- checking ----------------------------------------------------------------------------------
def validate(config: TrainConfig) -> None:
    """Ranges and choices; each failure names the key."""

    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise UserError(f"'{key}' {what}, got {_value(config, key)!r}")

    need(config.algorithm in ALGORITHMS, "algorithm", f"must be one of {', '.join(ALGORITHMS)}")
    need(config.skills >= 1, "skills", "must be at least 1")
    need(config.epsilon >= 0, "epsilon", "must be >= 0")
    need(config.seed >= 0, "seed", "must be a non-negative integer")
    need(0 < config.gamma < 1, "gamma", "must be in (0, 1)")
    _check_policy_inputs(config)
    need(all(h >= 1 for h in config.hidden), "hidden", "must hold positive layer sizes")
    need(config.policy_hidden is None or all(h >= 1 for h in config.policy_hidden),
         "policy_hidden", "must hold positive layer sizes or be null")
    for key in ("batch_size", "threads", "chunk_size", "disdain_heads"):
        need(getattr(config, key) >= 1, key, "must be at least 1")
    for key in (
        "discriminator_steps",
        "expert_value_steps",
        "skill_init_steps",
        "outer_iterations",
        "value_steps",
        "skill_steps",
        "policy_steps",
    ):
        need(getattr(config, key) >= 0, key, "must be >= 0")
    for key in ("lr", "lr_mu"):
        need(getattr(config, key) > 0, key, "must be > 0")
    for key in ("mu_kp", "mu_kd"):
        need(0 <= getattr(config, key) <= 100, key, "must be in [0, 100]")
    need(config.gradient_penalty >= 0, "gradient_penalty", "must be >= 0")
    need(config.disdain_beta >= 0, "disdain_beta", "must be >= 0")
    need(
        config.imitation_weight is None or 0 < config.imitation_weight <= 1,
        "imitation_weight",
        "must be in (0, 1] or null",
    )
    need(
        config.log_ratio_clip is None or config.log_ratio_clip > 0,
        "log_ratio_clip",
        "must be > 0 or null",
    )
    for key in ("episodes", "expert_episodes"):
        need(getattr(config.data, key) >= 1, f"data.{key}", "must be at least 1")
    for key in ("seed", "expert_seed"):
        need(getattr(config.data, key) >= 0, f"data.{key}", "must be a non-negative integer")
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


def _check_policy_inputs(config: TrainConfig) -> None:
    """``policy_features`` (names checked against the data in ``train.data.prepare``) and
    ``history``."""
    features = config.policy_features
    if features is not None:
        if not features:
            raise UserError("'policy_features' must name at least one feature, or be null "
                            "(every observation feature)")
        twice = sorted({name for name in features if features.count(name) > 1})
        if twice:
            raise UserError(f"'policy_features' names {', '.join(repr(n) for n in twice)} "
                            "more than once")
    if not 1 <= config.history <= HISTORY_MAX:
        raise UserError(f"'history' must be in [1, {HISTORY_MAX}], got {config.history!r}")


def _value(config: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        config = getattr(config, part)
    return config
