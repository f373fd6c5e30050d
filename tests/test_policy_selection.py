"""Policy selection by rollouts (npcskills/evaluate/selection.py): the rule, the composition of
the chosen snapshots, the seed stream, and a tiny run end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_training import Run, write_config

from npcskills import rundir
from npcskills.data.collect import episode_seeds
from npcskills.evaluate.selection import SELECTION_STREAM, Candidate, compose, pick
from npcskills.train.extraction import snapshot_steps


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


def _c(step: int, task: float, falls: int, style: float, keeps: bool) -> Candidate:
    return Candidate(step=step, task_metric=task, falls=falls, style_distance=style,
                     keeps_task=keeps)


def test_the_rule_keeps_the_task_first_then_the_style() -> None:
    # keeping the task beats a nearer style; among keepers the nearest style wins
    row = [_c(1, 0.95, 0, 0.1, True), _c(2, 0.99, 0, 0.5, True), _c(3, 0.5, 0, 0.01, False)]
    assert pick(row) == 0
    # none keeps it: the fewest falls, then the highest task metric, whatever the style
    row = [_c(1, 0.9, 2, 0.0, False), _c(2, 0.3, 0, 9.0, False), _c(3, 0.6, 0, 9.0, False)]
    assert pick(row) == 2
    # equal candidates: the later snapshot
    same = [_c(1, 0.9, 0, 0.2, True), _c(2, 0.9, 0, 0.2, True)]
    assert pick(same) == 1
    assert snapshot_steps(6000) == (3000, 4000, 5000, 6000)
    assert snapshot_steps(2) == (1, 2) and snapshot_steps(0) == ()


def test_compose_takes_each_skill_from_its_snapshot() -> None:
    snaps = {s: {"w": torch.full((3, 2, 2), float(s)), "b": torch.full((3, 1, 2), -float(s))}
             for s in (10, 20)}
    out = compose(snaps, [20, 10, 20])
    assert out["w"][:, 0, 0].tolist() == [20.0, 10.0, 20.0]
    assert out["b"][:, 0, 0].tolist() == [-20.0, -10.0, -20.0]


def test_the_selection_stream_never_meets_an_evaluation_seed() -> None:
    selection = {episode_seeds(s, i, SELECTION_STREAM)[0] for s in range(20) for i in range(20)}
    evaluation = {episode_seeds(s, i)[0] for s in range(400) for i in range(20)}
    assert not selection & evaluation
    assert episode_seeds(3, 4)[0] == episode_seeds(3, 4, 0)[0]  # stream 0 is the old seeds


def test_a_run_keeps_per_skill_the_snapshot_its_rollouts_chose(
    tmp_path: Path, cache: Path
) -> None:
    from npcskills.evaluate.selection import select_policies
    from npcskills.train.lifecycle import train

    config = write_config(tmp_path / "c.yaml", cache, policy_steps=40,
                          policy_selection_episodes=2)
    summary = train(config, out=tmp_path / "run", quiet=True, selector=select_policies).summary
    record = summary["policy_selection"]
    assert record["snapshots"] == [20, 27, 33, 40] and record["episodes"] == 2
    assert len(record["candidates"]) == 3 and all(len(r) == 4 for r in record["candidates"])
    for row, chosen in zip(record["candidates"], record["chosen_step"]):
        cands = [Candidate(**c) for c in row]
        assert chosen == cands[pick(cands)].step
        assert all(np.isfinite(c.style_distance) and c.style_distance >= 0 for c in cands)
    snaps = rundir.load_checkpoint(tmp_path / "run").trainer["policy_snapshots"]
    saved = rundir.load_completed(tmp_path / "run").policies.state_dict
    for z, step in enumerate(record["chosen_step"]):
        for key, value in saved.items():
            assert torch.equal(value[z], snaps[step][key][z]), (z, step, key)
    # selection only chooses: the same run without it trains exactly the last snapshot
    off = write_config(tmp_path / "off.yaml", cache, policy_steps=40)
    train(off, out=tmp_path / "off", quiet=True)
    plain = rundir.load_completed(tmp_path / "off").policies.state_dict
    assert all(torch.equal(plain[k], snaps[40][k]) for k in plain)
    # the record is plain JSON, and a second run with the same seed chooses the same
    again = train(config, out=tmp_path / "again", quiet=True,
                  selector=select_policies).summary["policy_selection"]
    assert json.loads(json.dumps(record)) == again
    # the report says which steps were chosen
    from npcskills.evaluate.command import run_eval
    from npcskills.evaluate.report import build

    run_eval(tmp_path / "run", 1, 0, None, False)
    page = build(tmp_path / "run")
    steps = ", ".join(str(s) for s in record["chosen_step"])
    assert "policies chosen by rollouts (2 episodes per snapshot" in page
    assert f"policy steps {steps}</li>" in page


def test_selection_without_a_character_is_refused(run_cli: Run, tmp_path: Path) -> None:
    data = tmp_path / "d.npz"
    data.write_bytes(b"")
    config = tmp_path / "c.yaml"
    config.write_text(
        "character: null\npolicy_selection_episodes: 3\n"
        f"data: {{dataset: {data}, traces: {data}}}\n"
    )
    code, out, err = run_cli("train", str(config), "--out", str(tmp_path / "run"))
    assert code == 2
    assert "'experimental.policy_selection_episodes' needs a character" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
