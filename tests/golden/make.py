"""Record the golden files of tests/test_golden.py: what training produces, bit for bit.

    python tests/golden/make.py            # the tiny cases (seconds each)
    python tests/golden/make.py --demo     # and the runner demo (minutes)

Each case trains from committed data (tests/fixtures/golden-*.npz) with a config that states
every key it relies on, then records in ``tests/golden/CASE/``:

- ``expected.json``: the machine's fingerprint, the summary's figures, metrics.jsonl's rows,
  and the sha256 of every array of ``ratios.npz`` and every tensor of ``policies.pt``;
- ``expected.npz``: those arrays, for the looser comparison on another CPU (float32 results
  differ in the last bits between CPUs; on the recording machine they must be identical);
- ``resume.pt`` (where the case says): the checkpoint written at an early boundary, which a
  later trainer must resume to the same end.

Recording is for a deliberate change of behaviour only: say why in the commit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
FIXTURES = HERE.parent / "fixtures"
REPO = HERE.parent.parent

EVERY_KEY: dict[str, Any] = {
    "algorithm": "doi", "skills": 5, "epsilon": 1.0, "seed": 0, "character": None,
    "expert_features": None, "diversity_features": None, "policy_features": None, "history": 1,
    "gamma": 0.99, "hidden": [256, 256], "policy_hidden": None, "batch_size": 512, "lr": 3e-4,
    "discriminator_steps": 1000, "gradient_penalty": 10.0, "expert_value_steps": 1000,
    "skill_init_steps": 200, "outer_iterations": 20, "value_steps": 100, "skill_steps": 50,
    "policy_steps": 2000, "policy_selection_episodes": 0,
    "policy_skip_terminal_episodes": False, "policy_episode_weights": False, "lr_mu": 10.0,
    "mu_kp": 0.0, "mu_kd": 0.0, "mu_init": 0.0, "imitation_weight": None, "disdain_heads": 4,
    "disdain_beta": 0.0, "log_ratio_clip": None, "threads": 1, "chunk_size": 16384,
}
"""The trainer's defaults when the golden files were first recorded (the flat config of
af56c0d), under every case: a later change of a default does not move a case."""

SIZES: dict[str, Any] = {
    "hidden": [32], "batch_size": 256, "discriminator_steps": 30, "expert_value_steps": 30,
    "skill_init_steps": 10, "outer_iterations": 3, "value_steps": 20, "skill_steps": 10,
    "policy_steps": 30, "threads": 1, "chunk_size": 1000,
}
"""Every tiny case's sizes (a chunk below N, so the chunked passes take several chunks)."""


@dataclass(frozen=True)
class Case:
    name: str
    data: str  # tests/fixtures/golden-<data>.npz and golden-<data>-traces.npz
    config: dict[str, Any]
    resume_at: int | None = None  # the checkpoint written at this boundary (1-based) is kept
    slow: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


CASES = (
    Case("doi", "runner", {
        "algorithm": "doi", "skills": 3, "epsilon": 0.5, "seed": 0, "character": "runner",
        "expert_features": ["vx", "goal_dx"], "diversity_features": ["y"],
        "disdain_heads": 2, "disdain_beta": 0.1, **SIZES,
    }, resume_at=5),
    Case("doi-walker", "walker", {
        "algorithm": "doi", "skills": 3, "epsilon": 1.0, "seed": 1, "character": "walker",
        "expert_features": ["torso_vx", "torso_vy"],
        "diversity_features": ["torso_height", "torso_pitch"],
        "policy_features": ["torso_height", "torso_pitch", "torso_vx", "front_left_hip_angle",
                            "hind_left_knee_angle"],
        "history": 3, "policy_hidden": [16, 16], "policy_skip_terminal_episodes": True,
        "log_ratio_clip": 3.0, "mu_kp": 0.5, "mu_kd": 0.5, "policy_selection_episodes": 1,
        **SIZES,
    }, resume_at=6),
    Case("doi-episode", "runner", {
        "algorithm": "doi", "skills": 2, "epsilon": 0.3, "seed": 2, "character": None,
        "expert_features": ["vx"], "diversity_features": ["y", "vy"],
        "policy_episode_weights": True, "imitation_weight": 0.7, "gradient_penalty": 0.0,
        **{**SIZES, "batch_size": 5000, "skill_init_steps": 0, "value_steps": 0},
    }),
    Case("smodice", "runner", {
        "algorithm": "smodice", "skills": 3, "epsilon": 0.5, "seed": 0, "character": "runner",
        "expert_features": ["vx", "goal_dx"], "diversity_features": ["y"], **SIZES,
    }, resume_at=1),
    Case("bc", "walker", {
        "algorithm": "bc", "skills": 2, "epsilon": 0.5, "seed": 3, "character": "walker",
        "expert_features": ["torso_vx"], "diversity_features": ["torso_height"], **SIZES,
    }),
    Case("runner-demo", "", {}, slow=True),
)


def fingerprint() -> dict[str, str]:
    """What decides the last bits of float32 training: the CPU (its model and the kernels
    torch picks for it) and the numeric libraries' versions."""
    import torch

    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": model,
        "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "machine": platform.machine(),
        "torch": torch.__version__,
        "numpy": np.__version__,
    }


def config_for(case: Case, cache: Path) -> dict[str, Any]:
    """The case's whole config, its data paths absolute."""
    if case.name == "runner-demo":
        raw = yaml.safe_load((REPO / "demos" / "runner.yaml").read_text())
        raw.setdefault("data", {})["cache_dir"] = str(cache)
        # recorded at af56c0d, when the demo trained at the default sizes and cloned every
        # weighted episode (it has stated its own since; the golden files check the trainer,
        # not the demo's choices)
        raw["networks"] = {"hidden": [128, 128], "policy_hidden": [256, 256]}
        raw["extraction"]["focus"] = "none"
        return dict(raw)
    data = {
        "dataset": str(FIXTURES / f"golden-{case.data}.npz"),
        "traces": str(FIXTURES / f"golden-{case.data}-traces.npz"),
    }
    return {**EVERY_KEY, **case.config, "data": data}


def sha(array: Any) -> str:
    a = np.ascontiguousarray(np.asarray(array))
    return hashlib.sha256(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes()).hexdigest()


def outcome(run_dir: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A finished run's figures and arrays, as the golden files keep them."""
    from npcskills import rundir

    summary = rundir.read_summary(run_dir)
    figures = {k: v for k, v in summary.items() if k not in ("wall_seconds", "run_id", "data")}
    metrics = [json.loads(line) for line in (run_dir / rundir.METRICS).read_text().splitlines()]
    arrays: dict[str, np.ndarray] = {}
    with np.load(run_dir / rundir.RATIOS, allow_pickle=False) as ratios:
        for key in sorted(ratios.files):
            arrays[f"ratios/{key}"] = np.asarray(ratios[key])
    payload = rundir.torch_load(run_dir / rundir.POLICIES)
    for key, tensor in sorted(payload["policies"].items()):
        arrays[f"policies/{key}"] = tensor.numpy()
    for key in ("obs_mean", "obs_std", "parity_observations", "data_low", "data_high"):
        arrays[f"policies/{key}"] = np.asarray(payload[key])
    record = {
        "summary": figures,
        "metrics": metrics,
        "sha256": {key: sha(value) for key, value in arrays.items()},
    }
    return record, arrays


@contextmanager
def keeping_checkpoint(boundary: int | None, into: Path) -> Iterator[None]:
    """While training, copy the checkpoint written at the ``boundary``-th save to ``into``."""
    from npcskills import rundir

    if boundary is None:
        yield
        return
    original = rundir.save_checkpoint
    count = {"n": 0}

    def save(run_dir: Path, checkpoint: Any) -> None:
        original(run_dir, checkpoint)
        count["n"] += 1
        if count["n"] == boundary:
            shutil.copyfile(run_dir / rundir.CHECKPOINT, into)

    rundir.save_checkpoint = save  # type: ignore[assignment]
    try:
        yield
    finally:
        rundir.save_checkpoint = original  # type: ignore[assignment]


def train_case(case: Case, work: Path, resume_copy: Path | None = None) -> Path:
    """Train ``case`` in ``work``/run; the config file is written there too."""
    from npcskills.train.lifecycle import train

    try:  # the selector given since training stopped importing the evaluation
        from npcskills.evaluate.selection import select_policies as selector
    except ImportError:
        selector = None
    config_path = work / "config.yaml"
    config_path.write_text(yaml.safe_dump(config_for(case, work / "cache")))
    run_dir = work / "run"
    at = case.resume_at if resume_copy is not None else None
    with keeping_checkpoint(at, resume_copy or work / "unused.pt"):
        train(config_path, out=run_dir, quiet=True,
              **({"selector": selector} if selector is not None else {}))
    return run_dir


def make_fixtures() -> None:
    """The committed tiny datasets (made once; their bytes are then the test's input)."""
    from npcskills.data.collect import collect, dataset_to_traces

    for name, character, episodes, seed in (("runner", "runner", 12, 3),
                                            ("walker", "walker", 4, 0)):
        path = FIXTURES / f"golden-{name}.npz"
        if not path.exists():
            collect(character, "mixed", episodes, seed, progress=False)[0].save(path)
        traces = FIXTURES / f"golden-{name}-traces.npz"
        if not traces.exists():
            expert, _ = collect(character, "expert", 3 if name == "runner" else 2, seed + 1,
                                progress=False)
            dataset_to_traces(expert).save(traces)


def record(case: Case) -> None:
    out = HERE / case.name
    out.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        resume = out / "resume.pt" if case.resume_at is not None else None
        run_dir = train_case(case, Path(tmp), resume)
        result, arrays = outcome(run_dir)
    result = {"fingerprint": fingerprint(), **result}
    (out / "expected.json").write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    if not case.slow:
        np.savez_compressed(out / "expected.npz", **{k.replace("/", "__"): v
                                                     for k, v in arrays.items()})
    print(f"{case.name}: recorded in {out}", file=sys.stderr)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", action="store_true", help="also the runner demo (minutes)")
    parser.add_argument("cases", nargs="*", help="only these cases")
    args = parser.parse_args()
    make_fixtures()
    for case in CASES:
        if (case.slow and not args.demo) or (args.cases and case.name not in args.cases):
            continue
        record(case)


if __name__ == "__main__":
    main()
