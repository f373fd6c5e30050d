"""From ``--grid KEY=V1,V2`` and ``--seeds N`` to the list of trials, every config checked."""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from npcskills.config.loading import TrainConfig, load_config
from npcskills.errors import UserError

MAX_TRIALS = 10_000
MAX_SEEDS = 1000
MAX_EVAL_EPISODES = 1000
MAX_CPUS_PER_TRIAL = 1024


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

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> TrialSpec:
        return cls(str(raw["name"]), tuple(raw["overrides"]), dict(raw["grid"]))


@dataclass(frozen=True)
class SweepPlan:
    config_path: Path  # absolute
    base_overrides: tuple[str, ...]
    grid: dict[str, list[str]]
    seeds: list[int]
    eval_episodes: int
    trials: list[TrialSpec]

    def to_json(self) -> dict[str, Any]:
        return {
            "config": str(self.config_path),
            "set": list(self.base_overrides),
            "grid": self.grid,
            "seeds": self.seeds,
            "eval_episodes": self.eval_episodes,
            "trials": [t.to_json() for t in self.trials],
        }

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> SweepPlan:
        return cls(
            Path(raw["config"]),
            tuple(raw["set"]),
            {k: list(v) for k, v in raw["grid"].items()},
            [int(s) for s in raw["seeds"]],
            int(raw["eval_episodes"]),
            [TrialSpec.from_json(t) for t in raw["trials"]],
        )

    def config_of(self, trial: TrialSpec) -> TrainConfig:
        return load_config(self.config_path, trial.overrides)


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
    combos = list(itertools.product(*grid.values())) if grid else [()]
    if len(combos) * seeds > MAX_TRIALS:
        raise UserError(f"the sweep has {len(combos) * seeds} trials, more than {MAX_TRIALS}")
    seed_values = [base.seed + i for i in range(seeds)]
    trials = []
    for combo in combos:
        for seed in seed_values:
            values = dict(zip(grid, combo))
            overrides = (
                *base_overrides,
                *(f"{k}={v}" for k, v in values.items()),
                f"seed={seed}",
            )
            name = _safe("_".join([*(f"{k}={v}" for k, v in values.items()), f"seed={seed}"]))
            spec = TrialSpec(name, tuple(overrides), {**values, "seed": str(seed)})
            try:
                load_config(config_path, spec.overrides)
            except UserError as exc:
                raise UserError(f"trial {name}: {exc}") from None
            trials.append(spec)
    if len({t.name for t in trials}) != len(trials):
        raise UserError("two grid values give the same trial name; make them differ")
    return SweepPlan(config_path, tuple(base_overrides), grid, seed_values, eval_episodes, trials)
