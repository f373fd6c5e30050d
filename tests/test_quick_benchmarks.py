"""benchmarks/sim_throughput.py and benchmarks/sweep_plan_speed.py on tiny sizes (a second or
two each): they call the collector, the simulator and the sweep's planner directly, so a
change of those APIs fails here, not in the next person's measurement."""

from __future__ import annotations

from typing import Any

import pytest
import yaml
from benchmark_import import benchmarks_importable

with benchmarks_importable():
    import sim_throughput
    import sweep_plan_speed


def test_sim_throughput_times_raw_physics_and_collection_of_the_same_actions() -> None:
    row: dict[str, Any] = sim_throughput.measure("runner", 1)
    assert row["character"] == "runner" and row["episodes"] == sim_throughput.EPISODES["runner"]
    assert row["transitions"] > 0
    raw, collection = row["raw_physics_steps_per_s"], row["collection_steps_per_s"]
    assert raw > 0 and collection > 0
    assert row["raw_runs"] == [raw] and row["collection_runs"] == [collection]
    assert row["collection_over_raw"] == pytest.approx(collection / raw, abs=1e-3)


@pytest.mark.skipif(not getattr(yaml, "__with_libyaml__", False), reason="PyYAML without libyaml")
def test_sweep_plan_speed_plans_once_with_libyaml_and_once_without(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    loaders: list[Any] = []
    parse = yaml.parse

    def spy(stream: Any, Loader: Any = yaml.Loader) -> Any:  # noqa: N803 - yaml's own name
        loaders.append(Loader)
        return parse(stream, Loader=Loader)

    monkeypatch.setattr(yaml, "parse", spy)
    c_loader = yaml.CSafeLoader
    report = sweep_plan_speed.main(["--trials", "20"])
    assert report["trials"] == 20
    assert set(report) == {"trials", "seconds_libyaml", "seconds_pure_python_yaml", "ratio"}
    # the first plan read every trial's config with libyaml, the second with pure Python
    assert yaml.CSafeLoader is c_loader  # put back afterwards
    half = len(loaders) // 2
    assert half > 0 and len(loaders) == 2 * half
    assert set(loaders[:half]) == {c_loader} and set(loaders[half:]) == {yaml.SafeLoader}
