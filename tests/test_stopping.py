"""When training stops (docs/training.md): the loop once it has settled, behaviour cloning
once its held-out loss stops falling; both stated in the log and summary, reproducible and
resumable between any two steps."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import pytest
import torch
from test_training import tiny

from npcskills.config.loading import config_from_dict
from npcskills.train.data import prepare
from npcskills.train.extraction import stalled
from npcskills.train.lifecycle import train
from npcskills.train.trainer import SkillTrainer


def test_stalled_needs_patience_checks_without_a_real_fall() -> None:
    falling = [[5.0, 5.0], [4.0, 4.5], [3.0, 4.4]]
    assert not stalled(falling, 1)
    flat = [[5.0, 5.0], [4.0, 4.0], [4.0, 4.0], [3.999, 4.0]]  # under 0.1% of (1 + 4)
    assert stalled(flat, 2) and not stalled(flat[:3], 2)
    one_skill_moves = [[5.0, 5.0], [4.0, 4.0], [4.0, 3.0], [4.0, 2.0]]
    assert not stalled(one_skill_moves, 2)  # every skill must have stopped
    assert not stalled([[1.0]], 1)  # nothing to compare with yet


SETTLING: dict[str, Any] = {
    # a pinned weight of 1 makes every skill the SMODICE expert: its KL is about 0 and its
    # ratios stop moving once V_z has fit, so the loop settles long before its 12 iterations
    "experimental": {"imitation_weight": 1.0},
    "loop": {"outer_iterations": 12, "settle_iterations": 2, "value_steps": 20,
             "skill_steps": 5, "skill_init_steps": 5, "discriminator_heads": 2},
    "extraction": {"steps": 2000, "patience": 2, "check_every": 10},
}


def test_the_loop_settles_and_cloning_stops_early_and_say_so(tmp_path: Path) -> None:
    raw = tiny(tmp_path / "cache", **SETTLING)
    (tmp_path / "c.yaml").write_text(json.dumps(raw))
    summary = train(tmp_path / "c.yaml", out=tmp_path / "run", quiet=True).summary
    stopping = summary["stopping"]
    settled_at = stopping["loop"]["stopped_at_iteration"]
    assert settled_at is not None and 2 <= settled_at < 12, stopping
    rows = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert len(rows) == settled_at
    last = json.loads(rows[-1])
    assert all(last[f"train/ratio_change/{z}"] < 0.05 for z in range(3))
    step = stopping["policy"]["stopped_at_step"]
    assert step is not None and step % 10 == 0 and step < 2000, stopping
    log = (tmp_path / "run" / "train.log").read_text()
    assert f"loop settled at iteration {settled_at} of 12" in log
    assert f"behaviour cloning stopped at step {step} of 2000" in log


def test_without_the_rules_every_iteration_and_step_runs(tmp_path: Path) -> None:
    raw = tiny(tmp_path / "cache", **{**SETTLING, "loop": {**SETTLING["loop"],
               "outer_iterations": 4, "settle_iterations": 0},
               "extraction": {"steps": 40, "patience": 0}})
    (tmp_path / "c.yaml").write_text(json.dumps(raw))
    summary = train(tmp_path / "c.yaml", out=tmp_path / "run", quiet=True).summary
    assert "stopping" not in summary
    assert len((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()) == 4


@pytest.mark.parametrize("stop_at", [2, 5])  # mid-loop, and mid-extraction (steps in)
def test_a_stop_is_where_it_would_be_after_a_resume(tmp_path: Path, stop_at: int) -> None:
    """Stopped between two steps (in the loop, or in cloning between two checks), saved and
    resumed: the same iteration and step of stopping, the same policies bit for bit."""
    config = config_from_dict(tiny(tmp_path / "cache", **SETTLING))
    data = prepare(config, [])
    torch.set_num_threads(1)
    straight = SkillTrainer(config, data)
    assert straight.run()
    want = straight.outcome()

    def stop(t: SkillTrainer) -> bool:
        where = t.progress()
        if stop_at == 2:
            return where.phase == "loop" and where.iteration == 1 and where.step == 7
        return where.phase == "policy" and where.step == 25  # between checks 2 and 3

    first = SkillTrainer(config, data)
    assert not first.run(should_stop=lambda: stop(first))
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)
    buffer.seek(0)
    resumed = SkillTrainer(config, data)
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    assert resumed.run()
    got = resumed.outcome()
    assert got.stopped == want.stopped and got.held_out == want.held_out
    for key, value in want.policies.state_dict().items():
        assert torch.equal(value, got.policies.state_dict()[key]), key
