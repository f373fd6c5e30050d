"""From ``--grid KEY=V1,V2`` and ``--seeds N`` to the list of trials, every config checked.

The plan is the sweep's own record (``sweep_plan.json``): what ``--resume`` reads, and the
only thing it takes from the sweep folder besides the trials' run directories. Read back, it
is checked field by field (:meth:`SweepPlan.from_json`): its format tag, the types and
bounds of every field, the trials being exactly those its grid, seeds and ``--set`` make,
and the config file still having the bytes (sha256) it had when the sweep started.
"""

from __future__ import annotations

import hashlib
import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from npcskills.config.bounds import check_data_paths
from npcskills.config.loading import load_config, to_dict
from npcskills.config.schema import TrainConfig
from npcskills.errors import UserError
from npcskills.untrusted import read_bytes

MAX_TRIALS = 10_000
MAX_SEEDS = 1000
MAX_EVAL_EPISODES = 1000
MAX_CPUS_PER_TRIAL = 1024
PLAN_FILE = "sweep_plan.json"
PLAN_FORMAT = "npcskills.sweep_plan"
PLAN_VERSION = 1
MAX_TEXT = 4096
"""The longest string a plan holds (a path, an override)."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial: its name (also its run directory's) and the ``--set`` overrides that make
    its config from the sweep's (the sweep's own ``--set`` first, then the grid's, then the
    seed)."""

    name: str
    overrides: tuple[str, ...]
    grid: dict[str, str]  # the grid's values as given on the command line, plus "seed"

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "overrides": list(self.overrides), "grid": dict(self.grid)}



@dataclass(frozen=True)
class SweepPlan:
    config_path: Path  # absolute
    base_overrides: tuple[str, ...]
    grid: dict[str, list[str]]
    seeds: list[int]
    eval_episodes: int
    trials: list[TrialSpec]
    config_sha256: str = ""  # of the config file's bytes when the sweep started

    def to_json(self) -> dict[str, Any]:
        return {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "config": str(self.config_path),
            "config_sha256": self.config_sha256,
            "set": list(self.base_overrides),
            "grid": self.grid,
            "seeds": self.seeds,
            "eval_episodes": self.eval_episodes,
            "trials": [t.to_json() for t in self.trials],
        }

    @classmethod
    def from_json(cls, raw: Any, where: str) -> SweepPlan:
        """A plan read back, every field checked (one line naming ``where`` and the field):
        the trials must be exactly those the grid, seeds and overrides make, so a plan
        cannot carry a trial of its own."""
        field = _Fields(where, raw)
        if field.get("format") != PLAN_FORMAT or field.get("version") != PLAN_VERSION:
            raise UserError(f"{where}: not a sweep plan npcskills wrote (its 'format' and "
                            f"'version' must be {PLAN_FORMAT!r} and {PLAN_VERSION})")
        config = field.text("config")
        if not Path(config).is_absolute():
            raise UserError(f"{where}: 'config' must be an absolute path, got {config[:200]!r}")
        grid_raw = field.get("grid")
        if not isinstance(grid_raw, dict) or not all(
            isinstance(k, str) and len(k) <= MAX_TEXT and _texts(v) for k, v in grid_raw.items()
        ):
            raise UserError(f"{where}: 'grid' must map config keys to lists of values")
        seeds = field.get("seeds")
        if not isinstance(seeds, list) or not 1 <= len(seeds) <= MAX_SEEDS or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32 for s in seeds
        ):
            raise UserError(f"{where}: 'seeds' must be a list of 1 to {MAX_SEEDS} seeds")
        episodes = field.get("eval_episodes")
        if isinstance(episodes, bool) or not isinstance(episodes, int) \
                or not 0 <= episodes <= MAX_EVAL_EPISODES:
            raise UserError(f"{where}: 'eval_episodes' must be an integer in "
                            f"[0, {MAX_EVAL_EPISODES}]")
        base = tuple(field.texts("set"))
        grid: dict[str, list[str]] = {k: list(v) for k, v in grid_raw.items()}
        trials = _trial_specs(grid, seeds, base)
        if [t.to_json() for t in trials] != field.get("trials"):
            raise UserError(f"{where}: 'trials' are not the ones its grid, seeds and 'set' "
                            "make (edited by hand?)")
        return cls(Path(config), base, grid, list(seeds), episodes, trials,
                   field.text("config_sha256"))

    def config_of(self, trial: TrialSpec) -> TrainConfig:
        return load_config(self.config_path, trial.overrides)

    def check_config_file(self) -> None:
        """The config file still holds the bytes the sweep started from: a resume runs the
        sweep that was planned, not an edited one."""
        found = config_sha256(self.config_path)
        if found != self.config_sha256:
            raise UserError(f"{self.config_path}: changed since the sweep started (sha256 "
                            f"{found[:12]}..., the plan's {self.config_sha256[:12]}...); put it "
                            "back, or start a new sweep")


class _Fields:
    """The fields of a JSON object read back, each checked where it is taken."""

    def __init__(self, where: str, raw: Any) -> None:
        if not isinstance(raw, dict):
            raise UserError(f"{where}: a sweep plan is a JSON object")
        self.where, self.raw = where, raw

    def get(self, key: str) -> Any:
        return self.raw.get(key)

    def text(self, key: str) -> str:
        value = self.raw.get(key)
        if not isinstance(value, str) or not value or len(value) > MAX_TEXT:
            raise UserError(f"{self.where}: '{key}' must be text of 1 to {MAX_TEXT} characters")
        return value

    def texts(self, key: str) -> list[str]:
        value: Any = self.raw.get(key)
        if not _texts(value):
            raise UserError(f"{self.where}: '{key}' must be a list of texts (got "
                            f"{type(value).__name__})")
        return list(value)


def _texts(value: Any) -> bool:
    return isinstance(value, list) and len(value) <= MAX_TRIALS and all(
        isinstance(v, str) and len(v) <= MAX_TEXT for v in value)


def config_sha256(path: Path) -> str:
    return hashlib.sha256(read_bytes(path, 1024 * 1024)).hexdigest()


def split_values(text: str) -> list[str]:
    """``0.5,1,[32,32]`` -> ``['0.5', '1', '[32,32]']``: commas inside brackets stay."""
    values, depth, current = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            values.append(current.strip())
            current = ""
        else:
            current += ch
    values.append(current.strip())
    return values


def parse_grid(items: tuple[str, ...] | list[str]) -> dict[str, list[str]]:
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, rest = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"--grid {item!r}: expected KEY=V1,V2,... (e.g. epsilon=0.5,1,2)")
        if key == "seed":
            raise UserError("--grid seed=...: use --seeds N for seeds")
        values = split_values(rest)
        if any(v == "" for v in values):
            raise UserError(f"--grid {item!r}: an empty value")
        if len(set(values)) != len(values):
            raise UserError(f"--grid {item!r}: a value is given twice")
        if key in grid:
            raise UserError(f"--grid {key}: given twice")
        grid[key] = values
    return grid


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", text)


def _trial_specs(
    grid: dict[str, list[str]], seeds: list[int], base_overrides: tuple[str, ...]
) -> list[TrialSpec]:
    """Every combination of the grid's values, each with every seed (the sweep's ``--set``
    first, then the grid's, then the seed); names checked distinct."""
    combos = list(itertools.product(*grid.values())) if grid else [()]
    if len(combos) * len(seeds) > MAX_TRIALS:
        raise UserError(f"the sweep has {len(combos) * len(seeds)} trials, more than "
                        f"{MAX_TRIALS}")
    trials = []
    for combo in combos:
        values = dict(zip(grid, combo))
        for seed in seeds:
            overrides = (*base_overrides, *(f"{k}={v}" for k, v in values.items()),
                         f"seed={seed}")
            name = _safe("_".join([*(f"{k}={v}" for k, v in values.items()), f"seed={seed}"]))
            trials.append(TrialSpec(name, overrides, {**values, "seed": str(seed)}))
    if len({t.name for t in trials}) != len(trials):
        raise UserError("two grid values give the same trial name; make them differ")
    return trials


def check_trials(plan: SweepPlan) -> None:
    """Every trial's config is built and checked, and every distinct data path it names
    (before Ray or any training starts: a mistake in one is one line naming the trial)."""
    seen: set[str] = set()
    for spec in plan.trials:
        try:
            config = plan.config_of(spec)
            key = repr(to_dict(config)["data"])
            if key not in seen:
                seen.add(key)
                check_data_paths(config)
        except UserError as exc:
            raise UserError(f"trial {spec.name}: {exc}") from None


def make_plan(
    config_path: Path,
    grid_items: tuple[str, ...] | list[str],
    seeds: int,
    base_overrides: tuple[str, ...] | list[str],
    eval_episodes: int,
) -> SweepPlan:
    """Every trial's config is built and checked here, before Ray or any training starts: a
    mistake in one is one line naming the trial's key."""
    if not 1 <= seeds <= MAX_SEEDS:
        raise UserError(f"--seeds {seeds}: must be in [1, {MAX_SEEDS}]")
    if not 0 <= eval_episodes <= MAX_EVAL_EPISODES:
        raise UserError(f"--eval-episodes {eval_episodes}: must be in [0, {MAX_EVAL_EPISODES}]")
    config_path = Path(config_path).resolve()
    base = load_config(config_path, tuple(base_overrides))
    grid = parse_grid(grid_items)
    seed_values = [base.seed + i for i in range(seeds)]
    trials = _trial_specs(grid, seed_values, tuple(base_overrides))
    plan = SweepPlan(config_path, tuple(base_overrides), grid, seed_values, eval_episodes,
                     trials, config_sha256(config_path))
    check_trials(plan)
    return plan
