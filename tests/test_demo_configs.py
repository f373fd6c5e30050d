"""The shipped demos on one recipe (issue 25 item 6): no demo config sets a switch (a key
with a fixed set of choices) that the others do not, so no demo's figures rest on a rule
chosen for it alone. What may differ per demo is numeric (sizes, epsilon, step counts) and
what the policies read (docs/results/2026-12-21-demos-on-one-recipe.md)."""

from __future__ import annotations

from pathlib import Path

from npcskills.config.bounds import BOUNDS, value_at
from npcskills.config.loading import load_config

DEMOS = sorted((Path(__file__).resolve().parent.parent / "demos").glob("*.yaml"))
SWITCHES = sorted(key for key, bound in BOUNDS.items() if bound.choices is not None)


def test_there_are_three_demos_and_switches_to_compare() -> None:
    assert [d.stem for d in DEMOS] == ["quadruped", "runner", "walker"]
    assert "extraction.focus" in SWITCHES and "extraction.leave_out" in SWITCHES


def test_every_demo_sets_every_switch_alike() -> None:
    configs = {d.stem: load_config(d) for d in DEMOS}
    for key in SWITCHES:
        values = {name: value_at(config, key) for name, config in configs.items()}
        assert len(set(values.values())) == 1, f"{key} differs between the demos: {values}"
    assert len({c.algorithm for c in configs.values()}) == 1
