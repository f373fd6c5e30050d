"""``npcskills init``: a commented starter config, generated from the config dataclasses.

Every key, its default and its meaning come from :mod:`npcskills.train.config` (the field
docstrings are read from its source); :data:`BOUNDS` states, in words, the range that
:func:`~npcskills.train.config.validate` enforces (both read
:data:`npcskills.train.config.BOUNDS`). A starter for a built-in character carries its demo's values
(``demos/<character>.yaml``, checked by a test), so it trains as is in a few minutes;
the ``custom`` starter reads a studio's own files (``character: null``).
This module does not import torch.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from npcskills.envs.walker import WalkerEnv
from npcskills.errors import UserError
from npcskills.train import config as config_module
from npcskills.train.config import DataConfig, TrainConfig

CUSTOM = "custom"
"""The starter name for a studio's own dataset and traces (``character: null``)."""

BOUNDS: dict[str, str] = {key: bound.words for key, bound in config_module.BOUNDS.items()}
"""Every config key (dotted for ``data``) -> the values ``validate`` accepts, in words (from
the one table, :data:`npcskills.train.config.BOUNDS`)."""

ADVANCED_FROM = "gamma"
"""The first key of the part of the file that is rarely changed."""

COLLECTION_KEYS = ("behaviour", "episodes", "expert_episodes", "seed", "expert_seed")
"""``data`` keys that only matter when data is collected (left out of the custom starter)."""


@dataclass(frozen=True)
class Starter:
    """What ``npcskills init NAME`` writes: a description and values over the defaults."""

    description: str
    values: dict[str, Any] = field(default_factory=dict)


_DEMO_TUNING: dict[str, Any] = {
    "hidden": [128, 128],
    "batch_size": 512,
    "discriminator_steps": 500,
    "expert_value_steps": 1000,
    "skill_init_steps": 200,
    "value_steps": 300,
    "skill_steps": 100,
    "policy_hidden": [256, 256],
    "lr_mu": 10.0,
}
_DEMO_DATA: dict[str, Any] = {"behaviour": "mixed", "seed": 0, "expert_seed": 1}

STARTERS: dict[str, Starter] = {
    "runner": Starter(
        "5 runner skills that each reach the goal like the expert, each by its own route "
        "(demos/runner.yaml; about 3.5 minutes on 2 cores).",
        {
            "character": "runner",
            "data": {**_DEMO_DATA, "episodes": 200, "expert_episodes": 20},
            "expert_features": ["vx", "goal_dx"],
            "diversity_features": ["y"],
            **_DEMO_TUNING,
            "outer_iterations": 12,
            "policy_steps": 3000,
        },
    ),
    "walker": Starter(
        "5 walker gaits at the expert's forward speed that differ in torso height and pitch, "
        "without the scripted gait's phase clock (demos/walker.yaml; about 6 minutes on 2 "
        "cores).",
        {
            "character": "walker",
            "data": {**_DEMO_DATA, "episodes": 150, "expert_episodes": 10},
            "expert_features": ["torso_vx", "torso_vy"],
            "diversity_features": ["torso_height", "torso_pitch"],
            **_DEMO_TUNING,
            "outer_iterations": 18,
            "policy_steps": 6000,
            "policy_skip_terminal_episodes": True,
            "epsilon": 1.5,
            # every feature but the scripted gait's phase clock
            "policy_features": [
                n for n in WalkerEnv.observation_names if n not in ("phase_sin", "phase_cos")
            ],
            "history": 4,
        },
    ),
    "quadruped": Starter(
        "5 quadruped trots at the expert's velocity that differ in base height and posture "
        "(demos/quadruped.yaml; about 4.5 minutes on 2 cores).",
        {
            "character": "quadruped",
            "data": {**_DEMO_DATA, "episodes": 150, "expert_episodes": 10},
            "expert_features": ["base_vx", "base_vy", "yaw_rate"],
            "diversity_features": ["base_height", "gravity_x", "gravity_y"],
            **_DEMO_TUNING,
            "outer_iterations": 18,
            "policy_steps": 6000,
            "log_ratio_clip": 5.0,
        },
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


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its docstring (the string literal after the field), one line each."""
    tree = ast.parse(inspect.getsource(config_module))
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls.__name__)
    docs: dict[str, str] = {}
    for stmt, after in zip(node.body, node.body[1:]):
        if (
            isinstance(stmt, ast.AnnAssign)
            and isinstance(stmt.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[stmt.target.id] = " ".join(after.value.value.split()).replace("``", "`")
    return docs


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
                "# ---- Networks and optimisation: the values below usually do; lower the "
                "*_steps to try things fast. ----",
            ]
        if lines or not prefix:
            lines.append("")
        value = getattr(values, f.name)
        bound = "" if dataclasses.is_dataclass(value) else f" Bound: {BOUNDS[key]}."
        lines += _comment(docs[f.name] + bound, indent)
        if dataclasses.is_dataclass(value):
            lines.append(f"{indent}{f.name}:")
            extra = COLLECTION_KEYS if values.character is None else ()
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
    values = dict(STARTERS[name].values)
    data = DataConfig(**values.pop("data", {}))
    return TrainConfig(data=data, **values)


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
    from npcskills.fileio import atomic_write_text, ensure_writable

    text = starter_text(name, str(out))
    if out.exists() and not out.is_dir() and not force:
        raise UserError(f"{out}: already exists; use --force to overwrite it")
    ensure_writable(out)
    atomic_write_text(out, text)
    return out
