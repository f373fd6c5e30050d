"""``npcskills init``: a commented starter config, generated from the config dataclasses.

Every key, its default and its meaning come from :mod:`npcskills.config.schema` (the field
docstrings are read from its source); :data:`BOUNDS` states, in words, the range that
:func:`~npcskills.config.bounds.validate` enforces (both read
:data:`npcskills.config.bounds.BOUNDS`). A starter for a built-in character is its demo config
(``demos/<character>.yaml``, installed with the package as ``npcskills.demos``) over the
defaults, so it trains as is in a few minutes; the ``custom`` starter reads a studio's own
files (``character: null``). This module does not import torch.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import re
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from npcskills.config.bounds import BOUNDS as _BOUNDS
from npcskills.config.loading import config_from_dict
from npcskills.config.reference import field_docs
from npcskills.config.schema import TrainConfig
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text, ensure_writable

CUSTOM = "custom"
"""The starter name for a studio's own dataset and traces (``character: null``)."""

BOUNDS: dict[str, str] = {key: bound.words for key, bound in _BOUNDS.items()}
"""Every config key (dotted within its section) -> the values ``validate`` accepts, in words
(from the one table, :data:`npcskills.config.bounds.BOUNDS`)."""

ADVANCED_FROM = "networks"
"""The first section of the part of the file that is rarely changed."""

COLLECTION_KEYS = ("behaviour", "episodes", "expert_episodes", "seed", "expert_seed")
"""``data`` keys that only matter when data is collected (left out of the custom starter)."""


@dataclass(frozen=True)
class Starter:
    """What ``npcskills init NAME`` writes: a description and values over the defaults (a
    demo's starter reads its values from the demo config)."""

    description: str
    values: dict[str, Any] = field(default_factory=dict)
    demo: str | None = None  # the demo config in npcskills.demos (demos/ in the repository)


STARTERS: dict[str, Starter] = {
    "runner": Starter(
        "5 runner skills that each reach the goal like the expert, each by its own route "
        "(demos/runner.yaml).", demo="runner.yaml",
    ),
    "walker": Starter(
        "5 walker gaits at the expert's forward speed that differ in torso height and pitch, "
        "without the scripted gait's phase clock (demos/walker.yaml).", demo="walker.yaml",
    ),
    "quadruped": Starter(
        "5 quadruped trots at the expert's velocity that differ in base height and posture "
        "(demos/quadruped.yaml).", demo="quadruped.yaml",
    ),
    CUSTOM: Starter(
        "skills learnt from a studio's own files, no built-in character. Put your offline "
        "dataset and expert traces beside this file (formats: docs/data-formats.md), or "
        "edit data.dataset and data.traces; to try it first on built-in data: "
        "npcskills collect runner -o dataset.npz && "
        "npcskills collect runner --behaviour expert --state-only -o traces.npz",
        {"character": None, "data": {"dataset": "dataset.npz", "traces": "traces.npz"}},
    ),
}
"""``npcskills init NAME``: one starter per built-in character, and ``custom``."""

STARTER_NAMES = tuple(STARTERS)


def demo_values(name: str) -> dict[str, Any]:
    """The raw mapping of the installed demo config ``name`` (``demos/`` in the repository)."""
    text = (importlib.resources.files("npcskills.demos") / name).read_text(encoding="utf-8")
    raw = yaml.safe_load(text)
    assert isinstance(raw, dict), name
    return raw


def _comment(text: str, indent: str) -> list[str]:
    wrapped = textwrap.wrap(text, width=90 - len(indent), break_on_hyphens=False)
    return [f"{indent}# {line}" for line in wrapped]


def _value_line(key: str, value: Any, indent: str) -> str:
    text = yaml.safe_dump({key: value}, default_flow_style=True, sort_keys=False, width=1000)
    # safe_dump writes a one-key flow mapping "{key: value}"; keep "key: value"
    body = text.strip()
    return indent + re.sub(r"^\{(.*)\}$", r"\1", body)


def _section(cls: type, values: Any, prefix: str, indent: str, skip: tuple[str, ...]) -> list[str]:
    docs = field_docs(cls)
    lines: list[str] = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        key = prefix + f.name
        if f.name == ADVANCED_FROM and not prefix:
            lines += [
                "",
                "# ---- How the method runs: the defaults below are what the demos train "
                "with; lower the *steps to try things fast. ----",
            ]
        if lines or not prefix:
            lines.append("")
        value = getattr(values, f.name)
        bound = "" if dataclasses.is_dataclass(value) else f" Bound: {BOUNDS[key]}."
        lines += _comment(docs[f.name] + bound, indent)
        if dataclasses.is_dataclass(value):
            lines.append(f"{indent}{f.name}:")
            extra = COLLECTION_KEYS if f.name == "data" and values.character is None else ()
            lines += _section(type(value), value, f"{key}.", indent + "  ", extra)
            if extra:
                lines += _comment(
                    f"({', '.join(extra)}: only used to collect data from a built-in "
                    "character.)",
                    indent + "  ",
                )
        else:
            lines.append(_value_line(f.name, value, indent))
    return lines


def starter_config(name: str) -> TrainConfig:
    """The config that the starter ``name`` writes (defaults, then the starter's values)."""
    if name not in STARTERS:
        raise UserError(
            f"unknown starter '{name}' (choose one of {', '.join(STARTER_NAMES)})"
        )
    starter = STARTERS[name]
    return config_from_dict(demo_values(starter.demo) if starter.demo else dict(starter.values))


def starter_text(name: str, file_name: str = "demo.yaml") -> str:
    """The commented YAML of starter ``name`` (``file_name`` is quoted in its header)."""
    config = starter_config(name)
    header = [
        f"npcskills training config: {STARTERS[name].description}",
        f"Written by `npcskills init {name}`. Train it: npcskills train {file_name}",
        "Each comment gives the key's meaning and its bound. A key left out takes its "
        f"default; --set overrides one for a run: npcskills train {file_name} --set skills=3 "
        "--set data.episodes=50",
        (
            "Then: npcskills export --format onnx --run RUN_DIR (eval, report and demo run "
            "a built-in character's simulator). Guide: docs/training.md."
            if config.character is None
            else "Then: npcskills eval RUN_DIR, npcskills report RUN_DIR, npcskills export "
            "--format onnx --run RUN_DIR, npcskills demo RUN_DIR/onnx. Guide: docs/training.md."
        ),
    ]
    lines = [line for paragraph in header for line in _comment(paragraph, "")]
    lines += _section(TrainConfig, config, "", "", ())
    return "\n".join(lines) + "\n"


def write_starter(name: str, out: Path, force: bool = False) -> Path:
    """Write starter ``name`` to ``out`` atomically; refuse to overwrite without ``force``."""
    text = starter_text(name, str(out))
    if out.exists() and not out.is_dir() and not force:
        raise UserError(f"{out}: already exists; use --force to overwrite it")
    ensure_writable(out)
    atomic_write_text(out, text)
    return out
