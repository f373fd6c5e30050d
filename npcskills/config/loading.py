"""Reading a training config: YAML -> the dataclasses of :mod:`npcskills.config.schema`.

Unknown keys are an error that names the closest valid key; values are type-checked against
the annotations, then bounded (:mod:`npcskills.config.bounds`); ``--set a.b=value``
overrides any key (the value is read as YAML). Nothing rewrites fields after loading, so the
resolved config saved in a run directory loads back to an equal config. Relative paths in a
config file are resolved against the file's folder. A config written before the sections
(one flat mapping, ``policy_steps: 3000``) still loads: :data:`FLAT_KEYS` maps each flat key
to its section, and one note says so. This module does not import torch.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import types
import typing
from pathlib import Path
from typing import Any, Union

import yaml

from npcskills.config.bounds import path_problem, unused_keys, validate
from npcskills.config.schema import (
    ADDED_SINCE_FLAT,
    CONSTRAINT_TOLERANCE,
    FLAT_KEYS,
    SECTIONS,
    DataConfig,
    TrainConfig,
)
from npcskills.errors import UserError
from npcskills.fileio import not_a_file
from npcskills.untrusted import bounded_yaml, read_yaml

__all__ = [
    "CONSTRAINT_TOLERANCE", "DataConfig", "TrainConfig", "config_from_dict", "dump_yaml",
    "load_config", "parse_overrides", "to_dict",
]

# -- configs from before the sections ------------------------------------------------------
def from_flat(raw: dict[str, Any], whole: bool = True) -> tuple[dict[str, Any], list[str]]:
    """``raw`` with its flat keys moved into their sections, and those keys as
    ``"old -> new"`` (none when there were none). A key given both ways is an error.
    ``whole``: ``raw`` is a whole config (a file), so a flat one also gets the keys added
    since the flat form as that form meant them (off); ``--set`` overrides are not a whole
    config, and a flat override must not switch off what the file turned on."""
    moved: list[str] = []
    out = {k: v for k, v in raw.items() if k not in FLAT_KEYS}
    for key, value in raw.items():
        if key not in FLAT_KEYS:
            continue
        dotted, convert = FLAT_KEYS[key]
        section, name = dotted.split(".")
        node = out.setdefault(section, {})
        if not isinstance(node, dict):
            raise UserError(f"'{section}' must be a mapping of keys, got {node!r:.60}")
        if name in node:
            raise UserError(f"'{key}' and '{dotted}' are the same key (the first is its name "
                            "before the config had sections); give it once")
        node[name] = convert(value) if convert is not None else value
        moved.append(f"{key} -> {dotted}")
    if moved and whole:  # the flat form: what it meant before the keys added since existed
        for dotted, value in ADDED_SINCE_FLAT.items():
            section, name = dotted.split(".")
            node = out.setdefault(section, {})
            if isinstance(node, dict):
                node.setdefault(name, value)
    return out, moved


def flat_note(moved: list[str]) -> list[str]:
    """The one note about keys of the flat form that were read in their sections."""
    if not moved:
        return []
    shown = ", ".join(moved[:4]) + (f" and {len(moved) - 4} more" if len(moved) > 4 else "")
    return [f"read {len(moved)} key(s) of the flat form in their sections ({shown}); "
            "`npcskills init` writes the sectioned form (docs/training.md)"]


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


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The resolved annotations of a config dataclass, once per class: resolving them is most
    of the time a 10,000-trial sweep spends checking its trials' configs
    (benchmarks/sweep_plan_speed.py)."""
    return typing.get_type_hints(cls)


def _from_dict(cls: type, raw: dict[str, Any], prefix: str = "") -> Any:
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in raw.items():
        if key not in names:
            raise UserError(f"unknown key '{prefix}{key}'{_hint(str(key), names, prefix)}")
        kwargs[key] = _coerce(f"{prefix}{key}", hints[key], value)
    return cls(**kwargs)


def _hint(key: str, names: list[str], prefix: str) -> str:
    """' (did you mean ...?)' for a close key of this section, or another section's key."""
    close = difflib.get_close_matches(key, names, n=1)
    if close:
        return f" (did you mean '{prefix}{close[0]}'?)"
    if not prefix:
        for section in SECTIONS:
            cls = _hints(TrainConfig)[section]
            if key in [f.name for f in dataclasses.fields(cls)]:
                return f" (did you mean '{section}.{key}'?)"
    return ""


def config_from_dict(raw: dict[str, Any], notes: list[str] | None = None) -> TrainConfig:
    """The checked config of a mapping (flat keys moved into their sections; the note about
    that appended to ``notes``)."""
    sectioned, moved = from_flat(raw)
    if notes is not None:
        notes.extend(flat_note(moved))
    config: TrainConfig = _from_dict(TrainConfig, sectioned)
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
            value = bounded_yaml(text, f"--set {key}") if text.strip() else None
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


def read_config_file(path: Path) -> dict[str, Any]:
    """The raw mapping of a YAML config file (one line when it cannot be one)."""
    problem = path_problem(path)
    if problem is not None:
        raise UserError(f"the config path {problem}")
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a config file (.yaml)")
    if not path.is_file():
        raise UserError(f"{path}: {not_a_file(path, 'no such config file')}")
    try:
        raw = read_yaml(path)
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
    return raw


def load_config(
    path: str | Path,
    overrides: tuple[str, ...] | list[str] = (),
    notes: list[str] | None = None,
    warnings: list[str] | None = None,
) -> TrainConfig:
    """Read a YAML config, apply ``--set`` overrides, resolve relative data paths. ``notes``
    gets a line when flat keys were read in their sections, ``warnings`` one for each key
    the config states that another key makes meaningless (:func:`bounds.unused_keys`)."""
    path = Path(path)
    said: list[str] = []
    from_file = read_config_file(path)
    asked = parse_overrides(overrides)
    try:
        # each in today's form first, so that a flat --set overrides the file's sectioned key
        from_file, moved = from_flat(from_file)
        asked, moved_set = from_flat(asked, whole=False)
        said += flat_note(moved + [f"{m} (--set)" for m in moved_set])
        raw = _merge(from_file, asked)
        config = config_from_dict(raw)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None
    if notes is not None:
        notes.extend(f"{path}: {note}" for note in said)
    if warnings is not None:
        stated = stated_keys(raw)
        warnings.extend(f"{path}: {line}" for line in unused_keys(config, stated))
    data = config.data
    for name in ("dataset", "traces", "cache_dir"):
        value = getattr(data, name)
        if value is not None and not Path(value).expanduser().is_absolute():
            setattr(data, name, str((path.parent / value).resolve()))
    return config


def stated_keys(raw: dict[str, Any], prefix: str = "") -> set[str]:
    """The dotted keys a raw (sectioned) mapping gives a value to."""
    out: set[str] = set()
    for key, value in raw.items():
        if isinstance(value, dict) and prefix == "" and key in SECTIONS:
            out |= stated_keys(value, f"{key}.")
        else:
            out.add(prefix + str(key))
    return out


def to_dict(config: TrainConfig) -> dict[str, Any]:
    return dataclasses.asdict(config)


def normalised(raw: dict[str, Any]) -> dict[str, Any]:
    """A saved config mapping (flat or sectioned) in today's sectioned form with every key,
    for comparing configs saved at different times (a resume's check); one that no longer
    reads is returned as it is (and so differs)."""
    try:
        return to_dict(config_from_dict(raw))
    except UserError:
        return raw


def dump_yaml(config: TrainConfig) -> str:
    text: str = yaml.safe_dump(to_dict(config), sort_keys=False)
    return text
