"""The one reader of JSON and YAML that npcskills did not just write itself.

Every file the tool reads back (a config, a dataset's metadata, an input log, a run's
summary, an evaluation, an export's manifest, a sweep's plan and results) and every JSON
string inside one (an ``.npz``'s ``metadata``, an asset's metadata values) comes through
here, bounded before it is parsed:

- size: at most ``limit`` bytes are read (:data:`MAX_BYTES` unless the caller says less);
- depth: arrays and objects nest at most :data:`MAX_DEPTH` levels (Python's parsers
  recurse, and a file of 100,000 ``[`` was a RecursionError traceback of thousands of lines);
- integers: at most :data:`MAX_INT_DIGITS` digits (thousands of digits were a ValueError
  traceback from Python's own limit, or minutes of arithmetic);
- YAML: at most :data:`MAX_ALIASES` aliases (``*name``; each may stand for a whole tree).

Each refusal is one line naming the file (:class:`~npcskills.errors.UserError`); so is a
file that is a folder, a named pipe, a device or a symbolic link loop
(:func:`npcskills.fileio.open_for_reading`). numpy, torch and Ray are not imported, so the
runtime can read manifests through this module.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import yaml

from npcskills.errors import UserError
from npcskills.fileio import open_for_reading, short_path

MAX_BYTES = 64 * 1024 * 1024
"""The largest JSON or YAML file read (an input log of 1000 episodes is about 30 MB)."""
MAX_DEPTH = 64
"""The deepest nesting of arrays and objects: no file npcskills writes goes past 5."""
MAX_INT_DIGITS = 40
"""The longest integer literal: 2^128 has 39 digits, seeds and ids stay below 2^64."""
MAX_ALIASES = 100
"""YAML aliases per document: each may stand for a whole tree (the "billion laughs")."""

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_BRACKETS = re.compile(rb"[^\[\]{}]+")


def read_bytes(path: str | os.PathLike[str], limit: int = MAX_BYTES, *,
               follow: bool = True) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (``follow=False``: not through
    a symbolic link); UserError naming the file otherwise."""
    with open_for_reading(path, follow=follow) as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise UserError(f"{short_path(path)}: larger than {limit} bytes; not read")
    return data


def read_text(path: str | os.PathLike[str], limit: int = MAX_BYTES, *,
              follow: bool = True) -> str:
    """A UTF-8 text file (a byte-order mark dropped), bounded as :func:`read_bytes`."""
    return _decode(read_bytes(path, limit, follow=follow), str(path))


def _decode(data: bytes, where: str) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UserError(f"{short_path(where)}: not UTF-8 text ({exc.reason} at byte "
                        f"{exc.start})") from None


def check_json_depth(text: str | bytes, where: str, depth: int = MAX_DEPTH) -> None:
    """Refuse JSON nested deeper than ``depth``, before a recursive parser sees it. Strings
    are cut out first (a ``[`` inside one does not nest); the rest is a running sum over the
    brackets."""
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    brackets = _BRACKETS.sub(b"", _STRING.sub(b"", data))
    level = deepest = 0
    for byte in brackets:
        level += 1 if byte in b"[{" else -1
        if level > deepest:
            deepest = level
            if deepest > depth:
                raise UserError(f"{short_path(where)}: JSON nested deeper than {depth} levels; "
                                "not read")


def _int(where: str) -> Any:
    def parse(literal: str) -> int:
        digits = len(literal.lstrip("-"))
        if digits > MAX_INT_DIGITS:
            raise UserError(f"{short_path(where)}: an integer of {digits} digits (at most "
                            f"{MAX_INT_DIGITS}); not read")
        return int(literal)

    return parse


def loads_json(text: str | bytes, where: str) -> Any:
    """``text`` parsed as JSON, bounded (module docstring); ``where`` names it in messages
    ("run/summary.json", "d.npz: field 'metadata'"). ``NaN`` and ``Infinity`` parse as floats,
    as Python writes them; what a field may hold is its reader's check."""
    if isinstance(text, bytes):
        text = _decode(text, where)
    check_json_depth(text, where)
    try:
        return json.loads(text, parse_int=_int(where))
    except json.JSONDecodeError as exc:
        raise UserError(f"{short_path(where)}: not valid JSON ({exc})") from None
    except RecursionError:  # cannot happen below MAX_DEPTH; kept as a line, not a traceback
        raise UserError(f"{short_path(where)}: JSON nested too deeply; not read") from None


def read_json(path: str | os.PathLike[str], limit: int = MAX_BYTES, *,
              follow: bool = True) -> Any:
    """A JSON file, bounded in size, depth and integer length (module docstring)."""
    return loads_json(read_text(path, limit, follow=follow), str(path))


def bounded_yaml(text: str, where: str) -> Any:
    """``yaml.safe_load(text)`` (plain data only) after one pass over its events bounds the
    nesting, the integers and the aliases (UserError); a syntax error stays yaml's own
    ``YAMLError``, for a caller that reads invalid YAML as plain text (``--set``). libyaml's
    parser where PyYAML has it (the same data, about ten times faster: a sweep of 10,000
    trials reads its config 10,000 times)."""
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        _check_yaml_events(yaml.parse(text, Loader=loader), where)
    except yaml.YAMLError as exc:
        if "nesting depth" not in str(getattr(exc, "problem", "")):
            raise
        raise UserError(f"{short_path(where)}: YAML nested deeper than {MAX_DEPTH} levels; "
                        "not read") from None  # libyaml's own limit (1000) came first
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 - a safe loader
    except RecursionError:  # cannot happen below MAX_DEPTH; kept as a line, not a traceback
        raise UserError(f"{short_path(where)}: YAML nested too deeply; not read") from None


def loads_yaml(text: str, where: str) -> Any:
    """``text`` parsed as YAML, bounded (:func:`bounded_yaml`). A syntax error is one line
    with its line number: ``where: line 3 mapping values are not allowed here``."""
    try:
        return bounded_yaml(text, where)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise UserError(f"{short_path(where)}:{line} {problem}") from None


def _check_yaml_events(events: Any, where: str) -> None:
    resolver = yaml.resolver.Resolver()
    level = aliases = 0
    for event in events:
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            level += 1
            if level > MAX_DEPTH:
                raise UserError(f"{short_path(where)}: YAML nested deeper than {MAX_DEPTH} "
                                "levels; not read")
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            level -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_ALIASES:
                raise UserError(f"{short_path(where)}: more than {MAX_ALIASES} YAML aliases; "
                                "not read")
        elif (isinstance(event, yaml.ScalarEvent) and event.implicit[0]  # plain: resolved
              and len(event.value) > MAX_INT_DIGITS
              and resolver.resolve(yaml.ScalarNode, event.value, (True, False))
              == "tag:yaml.org,2002:int"):
            raise UserError(f"{short_path(where)}: an integer of {len(event.value)} characters "
                            f"(at most {MAX_INT_DIGITS} digits); not read")


def read_yaml(path: str | os.PathLike[str], limit: int = 1024 * 1024) -> Any:
    """A YAML file of at most ``limit`` bytes (a config: 1 MiB), bounded as
    :func:`loads_yaml`."""
    return loads_yaml(read_text(Path(path), limit), str(path))
