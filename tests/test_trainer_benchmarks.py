"""benchmarks/policy_inputs.py, train_throughput.py and bc_weighed_rows.py on tiny sizes: they drive
the trainer's own steps (a refactor of the trainer that they no longer follow fails here,
not in the next person's measurement)."""

from __future__ import annotations

from pathlib import Path

import yaml
from benchmark_import import benchmarks_importable
from test_training import tiny

with benchmarks_importable():
    import bc_weighed_rows
    import policy_inputs
    import train_throughput


def _config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(tiny(tmp_path / "cache", batch_size=64)))
    return path


def test_policy_inputs_times_the_policy_step_and_the_stacked_gather(tmp_path: Path) -> None:
    report = policy_inputs.main(["--config", str(_config(tmp_path)), "--histories", "1", "3",
                                 "--steps", "2", "--repeats", "1"])
    rows = report["rows"]
    assert [r["history"] for r in rows] == [1, 3]
    assert rows[1]["input_width"] == 3 * rows[0]["input_width"]
    assert all(r["policy_step_ms"] > 0 and r["gather_ms"] > 0 for r in rows)


def test_train_throughput_times_both_variants_of_the_same_networks(tmp_path: Path) -> None:
    result = train_throughput.measure(3, 2, 1, 16, _config(tmp_path))
    assert result["hidden"] == [16, 16] and result["policy_hidden"] == [16, 16]
    for name in ("value", "policy"):
        assert result[f"{name}_batched_steps_per_s"] > 0
        assert result[f"{name}_loop_steps_per_s"] > 0


def test_bc_weighed_rows_times_the_cut_step_on_fewer_rows_than_drawn(tmp_path: Path) -> None:
    result = bc_weighed_rows.measure(_config(tmp_path), None, 2, 1, (2, 1, 3))
    assert result["skills"] == 3 and result["batch"] == 64
    assert 0 < result["rows_per_step_median"] < 64
    assert result["weighed_rows_steps_per_s"] > 0 and result["every_row_steps_per_s"] > 0
