"""Training reproduces its golden files (tests/golden/make.py): the same figures, ratios and
policy weights bit for bit on the machine that recorded them, and within float32 noise on
another CPU; a checkpoint recorded mid-run resumes to the same end.

A failure here means the trainer's behaviour moved. If that was meant, re-record with
``python tests/golden/make.py [--demo]`` and say why in the commit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml
from golden.make import CASES, HERE, Case, config_for, fingerprint, outcome, train_case

RTOL, ATOL = 1e-3, 1e-4
"""Another CPU: float32 results differ in the last bits, and a few dozen Adam steps carry
that to about 1e-5 relative here; 1e-3 still catches any change of the computation."""
SAME_RTOL, SAME_ATOL = 1e-12, 1e-15
"""The same CPU model: every array bit for bit, but a float64 figure that summary.json
reduces from them may differ in its last bits (numpy picks its SIMD kernels by the CPU's
feature flags, which one model name can hide: seen on 2026-12-21, an AMD EPYC with the same
fingerprint gave vx 0.9841400597302875 for the recorded ...882, from identical arrays)."""

TINY = [c for c in CASES if not c.slow]

ADDED_SINCE_RECORDING = ("singling", "expert_indistinct", "cloned_expert_feature_means",
                         "unlike_expert", "cloned_play_split", "mixed_play")
"""summary.json keys added after the golden files were recorded: new diagnostics beside the
recorded figures (each figure recorded is still compared)."""


def expected(case: Case) -> dict[str, Any]:
    out: dict[str, Any] = json.loads((HERE / case.name / "expected.json").read_text())
    return out


def same_machine(record: dict[str, Any]) -> bool:
    return bool(record["fingerprint"] == fingerprint())


def differences(a: Any, b: Any, where: str = "", rtol: float = RTOL,
                atol: float = ATOL) -> list[str]:
    """Where two JSON trees differ beyond rtol/atol (numbers) or at all (anything else)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{where}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in differences(a[k], b[k], f"{where}.{k}", rtol, atol)]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b))
                for d in differences(x, y, f"{where}[{i}]", rtol, atol)]
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool):
        if math.isnan(a) and math.isnan(b):
            return []
        return [] if math.isclose(a, b, rel_tol=rtol, abs_tol=atol) else [f"{where}: {a} != {b}"]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def check(case: Case, run_dir: Path) -> None:
    want = expected(case)
    got, arrays = outcome(run_dir)
    for key in ADDED_SINCE_RECORDING:
        got["summary"].pop(key, None)
    if same_machine(want):
        changed = sorted(k for k in want["sha256"] if got["sha256"].get(k) != want["sha256"][k])
        assert not changed, f"{case.name}: arrays changed bit for bit: {changed}"
        assert set(got["sha256"]) == set(want["sha256"])
        for key in ("summary", "metrics"):
            assert not differences(want[key], got[key], key, SAME_RTOL, SAME_ATOL), \
                differences(want[key], got[key], key, SAME_RTOL, SAME_ATOL)
        return
    problems = differences(want["summary"], got["summary"], "summary")
    problems += differences(want["metrics"], got["metrics"], "metrics")
    if not case.slow:
        with np.load(HERE / case.name / "expected.npz", allow_pickle=False) as old:
            for key in old.files:
                mine = arrays[key.replace("__", "/")]
                if not np.allclose(mine, old[key], rtol=RTOL, atol=ATOL, equal_nan=True):
                    problems.append(f"{key}: max |diff| {np.max(np.abs(mine - old[key])):.3g}")
    assert not problems, f"{case.name} (recorded on another CPU): {problems[:10]}"


@pytest.mark.parametrize("case", TINY, ids=[c.name for c in TINY])
def test_training_reproduces_its_golden_files(case: Case, tmp_path: Path) -> None:
    check(case, train_case(case, tmp_path))


RESUMABLE = [c for c in TINY if c.resume_at is not None]


@pytest.mark.parametrize("case", RESUMABLE, ids=[c.name for c in RESUMABLE])
def test_a_recorded_checkpoint_resumes_to_the_golden_end(case: Case, tmp_path: Path) -> None:
    """The checkpoint recorded at an early boundary (by the trainer of the recording) resumes
    under today's code to exactly the uninterrupted run's end."""
    from npcskills.config.loading import load_config, to_dict
    from npcskills.evaluate.selection import select_policies
    from npcskills.train.lifecycle import train

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config_for(case, tmp_path / "cache")))
    state = torch.load(HERE / case.name / "resume.pt", weights_only=True)
    assert state["trainer"]["phase"] != "done"  # a checkpoint from the middle of the run
    # the recording machine's data paths, put where this checkout keeps the same files (the
    # rest of the recorded config as it was written then)
    state["started"]["config"]["data"] = to_dict(load_config(run_dir / "config.yaml"))["data"]
    torch.save(state, run_dir / "checkpoint.pt")
    train(None, resume=run_dir, quiet=True, selector=select_policies)
    check(case, run_dir)


DEMO = next(c for c in CASES if c.slow)


@pytest.mark.slow
def test_the_runner_demo_reproduces_its_golden_files(tmp_path: Path) -> None:
    check(DEMO, train_case(DEMO, tmp_path))


def test_resume_between_any_two_steps_is_exact(tmp_path: Path) -> None:
    """A trainer stopped after any step (in every phase, mid-iteration included), its state
    through torch.save and a weights-only load into a new trainer, ends bit for bit where
    the uninterrupted one does."""
    import io

    from npcskills.config.loading import config_from_dict
    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer

    case = next(c for c in CASES if c.name == "doi-walker")
    config = config_from_dict({**config_for(case, tmp_path), "policy_selection_episodes": 0})
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)

    def trainer() -> SkillTrainer:
        return SkillTrainer(config, prepare(config, []))

    straight = trainer()
    assert straight.run()
    want = straight.outcome()
    total = straight.progress().total_steps
    # phases: 30 discriminator, 30 expert value, 10 skill init, 3 x (20 + 10) loop, 30 policy
    for stop_at in (7, 30, 45, 61, 75, 90, 95, 129, 131, 160, total - 1):
        first = trainer()
        assert not first.run(should_stop=lambda t=first, s=stop_at: t.progress().steps_done == s)
        buffer = io.BytesIO()
        torch.save(first.state_dict(), buffer)
        resumed = trainer()
        buffer.seek(0)
        resumed.load_state_dict(torch.load(buffer, weights_only=True))
        assert resumed.run()
        got = resumed.outcome()
        assert torch.equal(got.log_eta, want.log_eta), stop_at
        assert resumed.metrics == straight.metrics, stop_at
        for key, value in want.policies.state_dict().items():
            assert torch.equal(value, got.policies.state_dict()[key]), (stop_at, key)
