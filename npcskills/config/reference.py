"""The config reference, docs/config.md, generated from the schema and the bounds table.

Every key's default, its meaning (the field's docstring in :mod:`npcskills.config.schema`)
and its bound with the reason (:data:`npcskills.config.bounds.BOUNDS`), section by section;
a test holds docs/config.md equal to :func:`markdown`. Regenerate it with
``python -m npcskills.config.reference > docs/config.md``.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import typing
from typing import Any

import yaml

from npcskills.config import schema
from npcskills.config.bounds import BOUNDS
from npcskills.config.schema import FLAT_KEYS, SECTIONS, TrainConfig


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its docstring (the string literal after the field), one line each."""
    tree = ast.parse(inspect.getsource(schema))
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


def _shown(value: Any) -> str:
    text = str(yaml.safe_dump(value, default_flow_style=True, width=1000)).strip()
    return text.removesuffix("\n...").removesuffix(" ...").strip()


def _cell(text: str) -> str:
    """Markdown table cell text: a pipe would end the cell."""
    return text.replace("|", "\\|")


def _rows(cls: type, values: Any, prefix: str, skip: tuple[str, ...] = ()) -> list[str]:
    docs = field_docs(cls)
    rows = ["| key | default | meaning | bound (why) |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        bound = BOUNDS[prefix + f.name]
        rows.append(f"| `{prefix}{f.name}` | `{_shown(getattr(values, f.name))}` | "
                    f"{_cell(docs[f.name])} | {_cell(f'{bound.words} ({bound.why})')} |")
    return rows


def markdown() -> str:
    """docs/config.md."""
    config = TrainConfig()
    hints = typing.get_type_hints(TrainConfig)
    out = [
        "# Config reference",
        "",
        "Generated from `npcskills/config/schema.py` and `npcskills/config/bounds.py` "
        "(`python -m npcskills.config.reference > docs/config.md`; a test keeps it equal). "
        "A key left out of a config takes the default shown. `npcskills init NAME` writes "
        "every key, commented; docs/training.md says how to choose them.",
        "",
        "## Top level",
        "",
        *_rows(TrainConfig, config, "", SECTIONS),
    ]
    for section in SECTIONS:
        cls = hints[section]
        out += ["", f"## `{section}`", "", " ".join((cls.__doc__ or "").split()), ""]
        out += _rows(cls, getattr(config, section), f"{section}.")
    out += ["", "## Configs from before the sections", "",
            "A flat config (every key at the top level, as written before the sections) "
            "still loads: each flat key is read in its place, and one note says so.", "",
            "| flat key | now |", "|---|---|"]
    out += [f"| `{key}` | `{dotted}` |" for key, (dotted, _) in FLAT_KEYS.items()]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
