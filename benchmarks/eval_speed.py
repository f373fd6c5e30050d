"""Evaluation speed: 5 runner skills x 10 episodes, and MuJoCo frames per second at 320x240.

- ``runner_eval``: wall seconds of the in-simulator figures (``evaluate``) and of the whole
  ``npcskills eval`` (figures plus GIFs and plots), for a run given with ``--run`` or a tiny
  5-skill run trained here first. Target: <= 30 s for the figures.
- ``mujoco_render``: quadruped frames per second through ``env.render()`` as shipped
  (shadows and reflections off) against the same scene with them on, in the same run.
  Target: >= 50 frames/s. Medians of ``--repeats``.

    MUJOCO_GL=egl python benchmarks/eval_speed.py [--run RUN_DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


TINY_STEPS = {
    "ratios": {"discriminator_steps": 200, "expert_value_steps": 300},
    "loop": {"outer_iterations": 3, "value_steps": 100, "skill_steps": 50},
    "extraction": {"steps": 500},
}
"""The tiny run's step counts, each in its section of the runner demo's config."""


def tiny_runner_config(root: Path) -> Path:
    """``demos/runner.yaml`` with :data:`TINY_STEPS` and a fresh cache under ``root``."""
    import yaml

    demo = yaml.safe_load(
        (Path(__file__).resolve().parent.parent / "demos/runner.yaml").read_text()
    )
    for section, keys in TINY_STEPS.items():
        demo.setdefault(section, {}).update(keys)
    demo.setdefault("data", {})["cache_dir"] = str(root / "cache")
    (root / "c.yaml").write_text(yaml.safe_dump(demo))
    return root / "c.yaml"


def tiny_runner_run(root: Path) -> Path:
    from npcskills.train.lifecycle import train

    return train(tiny_runner_config(root), out=root / "run", quiet=True).run_dir


def runner_eval(run_dir: Path, repeats: int, episodes: int = 10) -> dict[str, object]:
    from npcskills.evaluate.command import run_eval
    from npcskills.evaluate.evaluation import evaluate, load_for_eval

    run = load_for_eval(run_dir)
    figures = []
    for _ in range(repeats):
        start = time.perf_counter()
        evaluate(run, episodes, 0, blocked=False)
        figures.append(time.perf_counter() - start)
    start = time.perf_counter()
    run_eval(run_dir, episodes, 0, None, blocked=False)
    whole = time.perf_counter() - start
    return {
        "skills": run.skills,
        "episodes": episodes,
        "figures_seconds_median": round(statistics.median(figures), 2),
        "figures_runs": [round(f, 2) for f in figures],
        "whole_eval_with_pictures_seconds": round(whole, 2),
        "target_seconds": 30,
    }


def render_rate(shadows: bool, frames: int) -> float:
    import mujoco
    import numpy as np

    from npcskills.envs.quadruped import QuadrupedEnv

    env = QuadrupedEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.render()  # creates the renderer
    renderer = env._renderer  # noqa: SLF001 - the benchmark flips the scene flags on purpose
    if shadows and renderer is not None:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = True
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = True
    action = np.zeros(12, np.float32)
    start = time.perf_counter()
    for _ in range(frames):
        env.step(action)
        env.render()
    rate = frames / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--run", type=Path, help="a completed runner run (default: train a tiny one)"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    report: dict[str, object] = {"benchmark": "eval_speed"}
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.run or tiny_runner_run(Path(tmp))
        report["runner_eval"] = runner_eval(run_dir, args.repeats)
    off = [render_rate(False, args.frames) for _ in range(args.repeats)]
    on = [render_rate(True, args.frames) for _ in range(args.repeats)]
    report["mujoco_render"] = {
        "size": "320x240",
        "frames_per_s_shadows_off": round(statistics.median(off), 1),
        "frames_per_s_shadows_on": round(statistics.median(on), 1),
        "runs_off": [round(r, 1) for r in off],
        "runs_on": [round(r, 1) for r in on],
        "includes": "env.step + env.render per frame",
        "target_frames_per_s": 50,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
