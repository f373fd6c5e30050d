"""Training on a dataset larger than memory: a memory-mapped 10M-transition dataset against
an in-memory 1M-transition ``.npz``, the same short run on each.

Synthetic data of quadruped width (48 features, 12 actions; about 3.8 GB of observation
arrays at 10M rows), written under ``--dir`` (default /tmp) in chunks and deleted at the
end. Each training runs in its own subprocess, which samples its RssAnon (anonymous memory,
what the process itself holds; page cache for the mapped files is not counted) from
/proc/self/status every 50 ms and reports ru_maxrss beside it. Gradient steps/s is the
median over steps of 1 / (time between consecutive steps inside a phase), so the
full-dataset passes (timed apart, as rows/s) do not enter it.

    python benchmarks/big_data.py                  # 10M mapped vs 1M .npz
    python benchmarks/big_data.py --rows 200000 --baseline-rows 100000   # a quick check
    python benchmarks/big_data.py --focus none     # as the runs before 2026-12-21 cloned

Goal (issue 10): peak RssAnon <= 2.5 GB at 10M, gradient steps/s within 25% of the
in-memory run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

D, A = 48, 12
EPISODE = 500
CHUNK_EPISODES = 200  # 100k rows per generated chunk
RSS_GOAL_GB = 2.5
STEPS_GOAL = 0.75  # mapped steps/s >= 0.75 x in-memory

CONFIG: dict[str, Any] = {
    "algorithm": "doi",
    "skills": 5,
    "epsilon": 1.0,
    "seed": 0,
    "character": None,
    "hidden": [64, 64],
    "batch_size": 512,
    "discriminator_steps": 300,
    "expert_value_steps": 300,
    "skill_init_steps": 100,
    "outer_iterations": 1,
    "value_steps": 200,
    "skill_steps": 100,
    "policy_steps": 300,
    "disdain_heads": 2,
    "disdain_beta": 0.1,
}


def metadata() -> dict[str, Any]:
    return {
        "env": None,
        "observation_names": [f"f{i}" for i in range(D)],
        "action_names": [f"a{i}" for i in range(A)],
        "action_low": [-1.0] * A,
        "action_high": [1.0] * A,
        "control_dt": 0.02,
        "behaviour": "synthetic",
        "seed": 0,
    }


def episodes_chunk(rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
    """``count`` episodes of a smooth random walk: next_observations[i] == observations[i+1]
    inside an episode; one episode in 20 ends in a terminal, the rest by the time limit."""
    steps = rng.normal(scale=0.05, size=(count, EPISODE + 1, D)).astype(np.float32)
    states = np.cumsum(steps, axis=1, dtype=np.float32)  # (count, EPISODE + 1, D)
    obs = states[:, :-1].reshape(-1, D)
    nxt = states[:, 1:].reshape(-1, D)
    act = np.tanh(rng.normal(size=(count * EPISODE, A))).astype(np.float32)
    ends = np.zeros((count, EPISODE), bool)
    ends[:, -1] = True
    fall = rng.random(count) < 0.05
    terminals = (ends & fall[:, None]).reshape(-1)
    timeouts = (ends & ~fall[:, None]).reshape(-1)
    return {"observations": obs, "next_observations": nxt, "actions": act,
            "terminals": terminals, "timeouts": timeouts}


def write_dataset(path: Path, rows: int, folder: bool) -> None:
    from npcskills.data.npyfolder import NpyFolderWriter
    from npcskills.data.npz import write_npz

    episodes = rows // EPISODE
    rows = episodes * EPISODE
    rng = np.random.default_rng(1)
    shapes = {"observations": (rows, D), "next_observations": (rows, D), "actions": (rows, A),
              "terminals": (rows,), "timeouts": (rows,), "episode_ids": (rows,)}
    dtypes = {"terminals": bool, "timeouts": bool, "episode_ids": np.int64}
    if folder:
        writer = NpyFolderWriter(path, metadata())
        out = {k: writer.array(k, s, dtypes.get(k, np.float32)) for k, s in shapes.items()}
    else:
        out = {k: np.empty(s, dtypes.get(k, np.float32)) for k, s in shapes.items()}
    for first in range(0, episodes, CHUNK_EPISODES):
        count = min(CHUNK_EPISODES, episodes - first)
        part = episodes_chunk(rng, count)
        lo, hi = first * EPISODE, (first + count) * EPISODE
        for key, value in part.items():
            out[key][lo:hi] = value
        out["episode_ids"][lo:hi] = np.repeat(np.arange(first, first + count), EPISODE)
    if folder:
        writer.commit()
    else:
        write_npz(path, out, metadata())


def write_traces(path: Path) -> None:
    from npcskills.data.traces import ExpertTraces

    part = episodes_chunk(np.random.default_rng(2), 20)
    ids = np.repeat(np.arange(20), EPISODE)
    ExpertTraces.from_arrays(part["observations"][:, :12], [f"f{i}" for i in range(12)],
                             ids).save(path)


def measure(config_path: str) -> dict[str, Any]:
    """In the subprocess: train, sampling RssAnon; step and pass timings."""
    import torch

    from npcskills.train import doi_loop, phase0
    from npcskills.train import trainer as trainer_module
    from npcskills.train.lifecycle import train

    peak = {"anon": 0}
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("RssAnon:"):
                        peak["anon"] = max(peak["anon"], int(line.split()[1]) * 1024)
            time.sleep(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stamps: list[tuple[str, int, float]] = []
    passes: list[tuple[str, int, float]] = []
    cls = trainer_module.SkillTrainer
    count = cls._count
    all_ratios, reward = phase0.all_log_ratios, doi_loop.phase1_reward

    def timed_count(self: Any, loss: float, on_step: Any) -> None:
        count(self, loss, on_step)
        stamps.append((self.state.phase, self.state.iteration, time.perf_counter()))

    def timed_ratios(ctx: Any, module: Any, r: Any) -> Any:
        t = time.perf_counter()
        out = all_ratios(ctx, module, r)
        passes.append(("ratios", out.shape[0] * ctx.data.rows, time.perf_counter() - t))
        return out

    def timed_reward(ctx: Any, state: Any) -> Any:
        t = time.perf_counter()
        out = reward(ctx, state)
        passes.append(("phase1_reward", ctx.data.n, time.perf_counter() - t))
        return out

    cls._count = timed_count  # type: ignore[method-assign]
    phase0.all_log_ratios = doi_loop.all_log_ratios = timed_ratios  # type: ignore[assignment]
    doi_loop.phase1_reward = timed_reward  # type: ignore[assignment]
    started = time.perf_counter()
    out_dir = Path(config_path).parent / f"run-{Path(config_path).stem}"
    result = train(Path(config_path), out=out_dir, quiet=True)
    wall = time.perf_counter() - started
    stop.set()
    sampler.join()
    intervals = [b[2] - a[2] for a, b in zip(stamps, stamps[1:]) if a[:2] == b[:2]]
    return {
        "transitions": result.summary["data"]["transitions"],
        "peak_rss_anon_gb": peak["anon"] / 1e9,
        "ru_maxrss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
        "gradient_steps_per_s_median": 1.0 / statistics.median(intervals),
        "gradient_steps": len(stamps),
        "full_pass_rows_per_s_median": {
            kind: statistics.median(rows / max(t, 1e-9) for k, rows, t in passes if k == kind)
            for kind in {k for k, _, _ in passes}
        },
        "wall_seconds_total": wall,
        "torch_threads": torch.get_num_threads(),
        "z_by_n_float32_gb": CONFIG["skills"] * result.summary["data"]["transitions"] * 4 / 1e9,
    }


def run_child(config: Path) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, __file__, "--child", str(config)], capture_output=True, text=True,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"child failed: {done.stderr[-2000:]}")
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=10_000_000)
    parser.add_argument("--baseline-rows", type=int, default=1_000_000)
    parser.add_argument("--dir", default="/tmp")
    parser.add_argument("--focus", default="auto",
                        help="extraction.focus of both runs (default %(default)s, the trainer's "
                        "default; a flat config alone would mean none, as these runs did until "
                        "2026-12-21)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child)))
        return
    import yaml

    if not Path(args.dir).is_dir():
        parser.error(f"--dir {args.dir}: not a folder (the data is written there)")
    work = Path(tempfile.mkdtemp(prefix="npcskills-big-data-", dir=args.dir))
    try:
        t = time.perf_counter()
        write_dataset(work / "big", args.rows, folder=True)
        write_big = time.perf_counter() - t
        write_dataset(work / "small.npz", args.baseline_rows, folder=False)
        write_traces(work / "traces.npz")
        results = {}
        for name, dataset in (("in_memory_npz", "small.npz"), ("memory_mapped", "big")):
            config = work / f"{name}.yaml"
            config.write_text(yaml.safe_dump(
                CONFIG | {"data": {"dataset": dataset, "traces": "traces.npz"},
                          "expert_features": [f"f{i}" for i in range(12)],
                          "extraction": {"focus": args.focus}}))
            results[name] = run_child(config)
        mapped, memory = results["memory_mapped"], results["in_memory_npz"]
        ratio = mapped["gradient_steps_per_s_median"] / memory["gradient_steps_per_s_median"]
        print(json.dumps({
            "benchmark": "big_data",
            "memory_mapped": mapped,
            "in_memory_npz": memory,
            "observation_arrays_gb": 2 * (args.rows // EPISODE) * EPISODE * D * 4 / 1e9,
            "write_memory_mapped_seconds": write_big,
            "steps_per_s_mapped_over_in_memory": ratio,
            "goal": {"peak_rss_anon_gb_max": RSS_GOAL_GB, "steps_ratio_min": STEPS_GOAL},
            "met": {"rss": mapped["peak_rss_anon_gb"] <= RSS_GOAL_GB,
                    "steps": ratio >= STEPS_GOAL},
            "focus": args.focus,
            "cpu_count": os.cpu_count(),
        }, indent=2))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
