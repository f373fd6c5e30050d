"""A minimal game loop: 100 runner NPCs in one pymunk space, one onnxruntime call per frame.

This is the example to copy into an engine integration. The bundle asset
(``npcskills export --bundle``) holds everything the NPCs need: observation normalisation,
every skill, action scaling. (An export without the bundle works too: the loop then calls
each skill's file on its own NPCs, one call per skill, and says so on stderr.) Each frame
the loop

1. builds one observation row per NPC, exactly as ``RunnerEnv`` does
   (``x, y, vx, vy, goal_dx, goal_dy``),
2. calls the bundle once for all NPCs, with each NPC's skill index in the ``skill`` input,
3. applies the actions as ``RunnerEnv`` does (force, drag, four physics substeps).

    python demos/embed_loop.py RUN_DIR/onnx [--npcs 100] [--frames 200] [--seed 0]

It prints the policy's milliseconds per frame (median over frames) and how many NPCs
reached the goal.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

import numpy as np
import onnxruntime as ort
import pymunk

from npcskills.envs.runner import RunnerEnv  # only for the arena's constants

MAX_FORCE, DRAG = 6.0, 3.0  # RunnerEnv's defaults (N, N s/m)
SUBSTEPS = RunnerEnv._substeps  # physics steps per control step (RunnerEnv's)


def fail(message: str) -> NoReturn:
    """One line on stderr and exit 2, as the npcskills commands do for a user mistake."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _session(path: Path, threads: int) -> ort.InferenceSession:
    """One intra-op thread by default (the game keeps its own threads)."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map  # see docs/asset-format.md
    names = json.loads(meta.get("obs.names", "null"))
    if meta.get("env.name") == "runner" and names != list(RunnerEnv.observation_names):
        # policy_features or history: feed it through npcskills.runtime's SkillController
        frames, features = meta.get("obs.history", "1"), meta.get("obs.frame_names")
        fail(f"{path}: reads {frames} frame(s) of {features}; this loop feeds one full "
             "runner observation (use npcskills.runtime.SkillController)")
    if names != list(RunnerEnv.observation_names):
        fail(f"{path}: not a runner export (obs.names {meta.get('obs.names')})")
    if [i.name for i in session.get_inputs()][:1] != ["obs"]:
        fail(f"{path}: not a native export; export with --flavor native")
    return session


Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (obs (N, 6), skills (N,)) -> (N, 2)


def load_policy(export_dir: Path, threads: int = 1) -> tuple[Policy, int, str]:
    """The export's policy for every NPC at once, its skill count, and how it is called.

    The bundle (``npcskills export --bundle``) takes every NPC in one call. Without it the
    loop falls back to the per-skill files, one call per skill a frame, and says so.
    """
    if not export_dir.is_dir():
        fail(f"{export_dir}: no such folder; make an export with: "
             "npcskills export --format onnx --bundle --run RUN_DIR")
    bundle_path = export_dir / "bundle.onnx"
    if bundle_path.is_file():
        bundle = _session(bundle_path, threads)
        count = int(bundle.get_modelmeta().custom_metadata_map["skill.count"])

        def run_bundle(obs: np.ndarray, skills: np.ndarray) -> np.ndarray:
            return bundle.run(["action"], {"obs": obs, "skill": skills})[0]

        return run_bundle, count, "one onnxruntime call"
    files = sorted(export_dir.glob("skill_*.onnx"), key=lambda f: int(f.stem.split("_")[1]))
    if not files:
        fail(
            f"{export_dir}: no bundle.onnx or skill_*.onnx here; make an export with: "
            "npcskills export --format onnx --bundle --run RUN_DIR"
        )
    sessions = [_session(f, threads) for f in files]
    count = int(sessions[0].get_modelmeta().custom_metadata_map["skill.count"])
    if len(sessions) != count:
        fail(f"{export_dir}: {len(sessions)} skill files, but the run has {count} skills")
    print(
        f"{export_dir} has no bundle.onnx: one onnxruntime call per skill each frame "
        "(npcskills export --format onnx --bundle makes the one-call bundle)",
        file=sys.stderr,
    )

    def run_skills(obs: np.ndarray, skills: np.ndarray) -> np.ndarray:
        actions = np.empty((len(obs), len(RunnerEnv.action_names)), dtype=np.float32)
        for z, session in enumerate(sessions):
            rows = skills == z
            if rows.any():
                actions[rows] = session.run(["action"], {"obs": obs[rows]})[0]
        return actions

    return run_skills, count, f"{count} onnxruntime calls"


class Crowd:
    """N runner NPCs in one space. They pass through each other (one ShapeFilter group), as
    each skill was trained alone; drop the filter to make them collide."""

    def __init__(self, positions: np.ndarray) -> None:  # (N, 2) start positions, metres
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.collision_slop = 0.001
        w, h = RunnerEnv.arena_size
        corners = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
        for a, b in zip(corners, corners[1:] + corners[:1]):
            wall = pymunk.Segment(self.space.static_body, a, b, 0.05)
            wall.elasticity, wall.friction = 0.2, 0.5
            self.space.add(wall)
        self.bodies: list[pymunk.Body] = []
        for x, y in positions:
            body = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0.0, RunnerEnv.body_radius))
            body.position = (float(x), float(y))
            shape = pymunk.Circle(body, RunnerEnv.body_radius)
            shape.elasticity, shape.friction = 0.2, 0.5
            shape.filter = pymunk.ShapeFilter(group=1)
            self.space.add(body, shape)
            self.bodies.append(body)

    def observe(self) -> np.ndarray:
        """(N, 6) float32: x, y, vx, vy, goal_dx, goal_dy, as RunnerEnv._obs."""
        gx, gy = RunnerEnv.goal_center
        rows = [(b.position.x, b.position.y, b.velocity.x, b.velocity.y,
                 gx - b.position.x, gy - b.position.y) for b in self.bodies]
        return np.array(rows, dtype=np.float32)

    def step(self, actions: np.ndarray) -> None:
        """Advance one control step (50 ms) under ``actions`` (N, 2), as RunnerEnv.simulate."""
        forces = []
        for a in np.clip(actions.astype(np.float64), -1.0, 1.0):
            norm = math.hypot(a[0], a[1])
            if norm > 1.0:  # the force's magnitude is bounded, whatever its direction
                a = a / norm
            forces.append((a[0] * MAX_FORCE, a[1] * MAX_FORCE))
        for _ in range(SUBSTEPS):
            for body, (fx, fy) in zip(self.bodies, forces):
                vx, vy = body.velocity
                body.force = (fx - DRAG * vx, fy - DRAG * vy)
            self.space.step(RunnerEnv.control_dt / SUBSTEPS)


def start_positions(n: int, rng: np.random.Generator) -> np.ndarray:
    """(N, 2): uniform in the start region, as RunnerEnv.reset draws them."""
    offset = rng.uniform(-1.0, 1.0, (n, 2)) * np.array(RunnerEnv.start_half_extent)
    return np.array(RunnerEnv.start_center) + offset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "export_dir", type=Path, help="an export folder (one call a frame if made with --bundle)"
    )
    parser.add_argument("--npcs", type=int, default=100)
    parser.add_argument("--frames", type=int, default=200)  # 10 s of game time at 20 Hz
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    policy, count, calls = load_policy(args.export_dir)
    rng = np.random.default_rng(args.seed)
    crowd = Crowd(start_positions(args.npcs, rng))
    skills = np.arange(args.npcs, dtype=np.int64) % count  # (N,) one skill per NPC
    reached = np.zeros(args.npcs, dtype=bool)
    policy_ms = []
    for _ in range(args.frames):
        obs = crowd.observe()  # (N, 6)
        start = time.perf_counter()
        actions = policy(obs, skills)  # (N, 2)
        policy_ms.append(1000 * (time.perf_counter() - start))
        crowd.step(actions)
        reached |= np.hypot(obs[:, 4], obs[:, 5]) < RunnerEnv.goal_radius
    print(f"{args.npcs} NPCs, {count} skills, {args.frames} frames: policy "
          f"{statistics.median(policy_ms):.3f} ms per frame (median, {calls}, "
          f"1 thread); {int(reached.sum())} NPCs reached the goal")


if __name__ == "__main__":
    main()
