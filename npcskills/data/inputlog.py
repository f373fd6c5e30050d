"""The input log of a recorded session (``npcskills record``): what the player held at every
control step, so that the session can be re-simulated exactly (``--inputs FILE``).

A JSON object (docs/data-formats.md, "Input log"); no pickle, every field bounded and checked
on load, every failure one line naming the file and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from npcskills import characters
from npcskills.behaviours.steering import STEERING
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text
from npcskills.untrusted import read_json

FORMAT = "npcskills.inputs"
VERSION = 1
ENDS = ("time_limit", "fall", "finished")
"""How an episode ended: the character's time limit, a fall (terminal), or the player
finished it early (Enter)."""
MAX_EPISODES = 1000
MAX_BYTES = 64 * 1024 * 1024
MAX_SEED = 2**63 - 1


@dataclass(frozen=True)
class LoggedEpisode:
    index: int
    """The episode's number in the session (discarded ones count): its seeds come from
    ``SeedSequence([seed, index])``, as in ``npcskills collect``."""
    end: str
    steps: tuple[tuple[float, ...], ...]  # (T, axes)


@dataclass(frozen=True)
class InputLog:
    character: str
    seed: int
    control_dt: float
    axes: tuple[str, ...]
    episodes: tuple[LoggedEpisode, ...]
    discarded: tuple[int, ...] = ()

    def to_json(self) -> str:
        """The file's text: one step per line, so that a log is readable and diffs well."""
        head = {
            "format": FORMAT,
            "version": VERSION,
            "character": self.character,
            "seed": self.seed,
            "control_dt": self.control_dt,
            "axes": list(self.axes),
            "discarded": list(self.discarded),
        }
        lines = ["{"] + [f" {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
        lines.append(' "episodes": [')
        for n, e in enumerate(self.episodes):
            steps = ",\n".join(f"   {json.dumps(list(s))}" for s in e.steps)
            close = "]}" + ("," if n < len(self.episodes) - 1 else "")
            lines.append(f'  {{"index": {e.index}, "end": {json.dumps(e.end)}, "steps": [')
            lines.append(steps)
            lines.append(f"  {close}")
        lines += [" ]", "}"]
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> InputLog:
        return parse(read_json(path, MAX_BYTES), str(path))


def parse(body: Any, where: str) -> InputLog:
    """An :class:`InputLog` from its JSON value, every field checked against its bound."""
    if not isinstance(body, dict):
        raise UserError(f"{where}: an input log is a JSON object")
    if body.get("format") != FORMAT or body.get("version") != VERSION:
        raise UserError(f"{where}: field 'format'/'version' must be '{FORMAT}' / {VERSION}")
    unknown = sorted(
        set(body)
        - {"format", "version", "character", "seed", "control_dt", "axes", "discarded", "episodes"}
    )
    if unknown:
        raise UserError(f"{where}: unknown field '{unknown[0]}'")
    character = body.get("character")
    if character not in characters.names():
        known = ", ".join(characters.names())
        raise UserError(f"{where}: field 'character' must be one of {known}")
    seed = _integer(where, "seed", body.get("seed"), 0, MAX_SEED)
    dt = characters.character_class(character).control_dt
    if body.get("control_dt") != dt:
        raise UserError(f"{where}: field 'control_dt' must be {dt} (the {character}'s)")
    axes = tuple(a.name for a in STEERING[character].axes)
    if body.get("axes") != list(axes):
        raise UserError(f"{where}: field 'axes' must be {list(axes)} for the {character}")
    raw = body.get("episodes")
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_EPISODES:
        raise UserError(f"{where}: field 'episodes' must be a list of 1 to {MAX_EPISODES}")
    discarded = body.get("discarded", [])
    if not isinstance(discarded, list) or len(discarded) > 100 * MAX_EPISODES:
        raise UserError(f"{where}: field 'discarded' must be a list of episode indices")
    dropped = tuple(
        _integer(where, f"discarded[{i}]", v, 0, MAX_SEED) for i, v in enumerate(discarded)
    )
    max_steps = max_episode_steps(character)
    episodes: list[LoggedEpisode] = []
    last = -1
    for i, entry in enumerate(raw):
        at = f"episodes[{i}]"
        if not isinstance(entry, dict) or set(entry) != {"index", "end", "steps"}:
            raise UserError(f"{where}: {at} must have exactly 'index', 'end' and 'steps'")
        index = _integer(where, f"{at}.index", entry["index"], last + 1, MAX_SEED)
        last = index
        if entry["end"] not in ENDS:
            raise UserError(f"{where}: {at}.end must be one of {', '.join(ENDS)}")
        steps = entry["steps"]
        if not isinstance(steps, list) or not 1 <= len(steps) <= max_steps:
            raise UserError(f"{where}: {at}.steps must be a list of 1 to {max_steps} steps")
        rows: list[tuple[float, ...]] = []
        for t, row in enumerate(steps):
            if (
                not isinstance(row, list)
                or len(row) != len(axes)
                or not all(_axis_value(v) for v in row)
            ):
                raise UserError(
                    f"{where}: {at}.steps[{t}] must be {len(axes)} numbers in [-1, 1] "
                    f"({', '.join(axes)}), got {json.dumps(row)[:60]}"
                )
            rows.append(tuple(float(v) for v in row))
        episodes.append(LoggedEpisode(index, entry["end"], tuple(rows)))
    return InputLog(character, seed, dt, axes, tuple(episodes), dropped)


def _integer(where: str, field: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise UserError(f"{where}: field '{field}' must be an integer in [{low}, {high}]")
    return value


def _axis_value(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and -1.0 <= value <= 1.0
    )


def max_episode_steps(character: str) -> int:
    """The character's time limit in control steps (what its ``TimeLimit`` is registered
    with)."""
    return characters.MAX_EPISODE_STEPS[character]


def log_path_for(traces: str | Path) -> Path:
    """Where a session's input log goes beside its traces: ``me.csv`` -> ``me.inputs.json``."""
    traces = Path(traces)
    return traces.with_name(f"{traces.stem}.inputs.json")
