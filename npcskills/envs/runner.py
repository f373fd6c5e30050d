"""The runner: a top-down character that crosses an arena from a start region to a goal.

Its sections (description, spaces, reward, start, end, arguments, version history) are in
:class:`RunnerEnv`'s docstring, in the layout of Gymnasium's own MuJoCo environments.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pymunk
from PIL import Image, ImageDraw

from npcskills.envs.base import Action, CharacterEnv, Obs

Circle = tuple[float, float, float]  # (x, y, radius) in metres


class RunnerEnv(CharacterEnv):
    """Cross the arena from the start region (left) to the goal disc (right).

    ## Description

    A disc (radius 0.25 m, mass 1 kg) in a walled 12 m x 8 m arena seen from above
    (pymunk, no gravity), pushed by a force (the action) against linear drag, so its top
    speed is ``max_force / drag`` (2 m/s by default). It starts in a region on the left,
    centred at (1.2, 4.0) m, and the goal is a disc of radius 0.5 m centred at (11.0, 4.0) m.
    Static circular obstacles are a constructor argument, and ``blocked=True`` puts one more
    (the *blocker*) on the straight line from the centre of the start region to the goal:
    the robustness experiment (``npcskills eval --blocked``, docs/evaluation.md) needs it.
    Observations do not show obstacles (neither did the expert's).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, in ``action_names`` order:

    | index | name | meaning | unit |
    |---|---|---|---|
    | 0 | ``force_x`` | force along x, as a fraction of ``max_force`` | 1 |
    | 1 | ``force_y`` | force along y, as a fraction of ``max_force`` | 1 |

    Each component is clipped to [-1, 1], and an action longer than 1 is scaled to length
    1, so the force's magnitude is at most ``max_force`` (N) whatever its direction. The
    force minus ``drag`` x velocity acts over 4 physics substeps per 0.05 s control step
    (20 Hz).

    ## Observation Space

    ``Box(-inf, inf, (6,), float32)``, in ``observation_names`` order:

    | index | name | meaning | unit |
    |---|---|---|---|
    | 0 | ``x`` | position, arena frame, origin at the lower-left corner | m |
    | 1 | ``y`` | position | m |
    | 2 | ``vx`` | velocity | m/s |
    | 3 | ``vy`` | velocity | m/s |
    | 4 | ``goal_dx`` | goal centre's x minus ``x`` | m |
    | 5 | ``goal_dy`` | goal centre's y minus ``y`` | m |

    ## Rewards

    The reward of a step is the progress towards the goal (the decrease of the distance
    from the centre to the goal's centre, m; ``info["reward_progress"]``) plus 1 on the
    step the centre first enters the goal disc. The task metric is ``goal_reached``:
    ``info["task_metric"]`` is 1.0 from the first arrival on (``info["goal_reached"]``
    True), 0.0 before; ``info["time_to_goal"]`` is the time of the first arrival in s (inf
    until then).

    ## Starting State

    At rest, at the start region's centre plus an offset drawn uniformly from
    [-0.4, 0.4] m x [-0.6, 0.6] m (``self.np_random``).

    ## Episode End

    - Termination: never. The runner has no failure, and a character that has reached the
      goal may stay there. A terminal at the goal would cut an episode's discounted
      occupancy short, and the DICE ratios (docs/method.md) then move weight from
      goal-reaching episodes to the endless random ones (measured:
      docs/results/2026-12-14-early-design-measurements.md). A game's NPC that reaches its
      goal also waits there rather than vanishing.
    - Truncation: after 200 steps (10 s), by Gymnasium's ``TimeLimit`` wrapper
      (``max_episode_steps`` of the registered id, ``npcskills.envs``).

    ## Arguments

    ``gymnasium.make("npcskills/Runner-v0", **kwargs)`` (after ``import npcskills.envs``):

    | argument | default | meaning |
    |---|---|---|
    | ``obstacles`` | ``()`` | static discs ``(x, y, radius)`` in m |
    | ``blocked`` | ``False`` | add the blocker on the start-goal line |
    | ``blocker_position`` | ``0.5`` | where on that line, as a fraction in (0, 1) |
    | ``blocker_radius`` | ``0.8`` | the blocker's radius (m) |
    | ``max_force`` | ``6.0`` | force at action length 1 (N) |
    | ``drag`` | ``3.0`` | linear drag (N s/m) |
    | ``render_mode`` | ``None`` | ``"rgb_array"``: 320 x 220 px frames with the recent path |

    ## Version History

    - v0: the first version (commit 8de45aa, 2026-12-14). Changed since without a new id:
      the episode no longer terminates at the goal, and the +1 is paid on the first arrival
      only (00fef69, 2026-12-14); frames draw the recent path (18732ad, 2026-12-14). The
      observation and action names and their order have not changed.
    """

    name = "runner"
    observation_names = ("x", "y", "vx", "vy", "goal_dx", "goal_dy")
    action_names = ("force_x", "force_y")
    control_dt = 0.05
    task_metric_name = "goal_reached"
    style_features = ("y",)
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    arena_size = (12.0, 8.0)
    start_center = (1.2, 4.0)
    start_half_extent = (0.4, 0.6)
    goal_center = (11.0, 4.0)
    goal_radius = 0.5
    body_radius = 0.25
    _substeps = 4

    def __init__(
        self,
        obstacles: Sequence[Circle] = (),
        blocked: bool = False,
        blocker_position: float = 0.5,
        blocker_radius: float = 0.8,
        max_force: float = 6.0,
        drag: float = 3.0,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode=render_mode)
        if not 0.0 < blocker_position < 1.0:
            raise ValueError("blocker_position is a fraction of the start-goal line, in (0, 1)")
        self.obstacles: list[Circle] = [tuple(map(float, o)) for o in obstacles]  # type: ignore[misc]
        if blocked:
            (sx, sy), (gx, gy) = self.start_center, self.goal_center
            self.obstacles.append(
                (
                    sx + blocker_position * (gx - sx),
                    sy + blocker_position * (gy - sy),
                    float(blocker_radius),
                )
            )
        self.max_force = max_force
        self.drag = drag
        self._space: pymunk.Space | None = None
        self._body: pymunk.Body | None = None
        self._t = 0
        self._time_to_goal = math.inf
        self._last_dist = 0.0
        self._trail: list[tuple[float, float]] = []  # positions drawn by render()

    @classmethod
    def trace_task_metric(cls, names: tuple[str, ...], states: np.ndarray) -> float | None:
        if "goal_dx" not in names or "goal_dy" not in names:
            return None
        dx, dy = states[:, names.index("goal_dx")], states[:, names.index("goal_dy")]
        return float(np.any(np.hypot(dx, dy) < cls.goal_radius))

    # -- simulation -------------------------------------------------------------------------
    def _build_space(self, x: float, y: float) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.collision_slop = 0.001
        w, h = self.arena_size
        corners = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
        for a, b in zip(corners, corners[1:] + corners[:1]):
            wall = pymunk.Segment(space.static_body, a, b, 0.05)
            wall.elasticity, wall.friction = 0.2, 0.5
            space.add(wall)
        for ox, oy, r in self.obstacles:
            disc = pymunk.Circle(space.static_body, r, (ox, oy))
            disc.elasticity, disc.friction = 0.2, 0.5
            space.add(disc)
        mass = 1.0
        body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0.0, self.body_radius))
        body.position = (x, y)
        shape = pymunk.Circle(body, self.body_radius)
        shape.elasticity, shape.friction = 0.2, 0.5
        space.add(body, shape)
        self._space, self._body = space, body

    def _obs(self) -> Obs:
        assert self._body is not None
        (x, y), (vx, vy) = self._body.position, self._body.velocity
        gx, gy = self.goal_center
        return np.array([x, y, vx, vy, gx - x, gy - y], dtype=np.float32)

    def _goal_distance(self) -> float:
        assert self._body is not None
        x, y = self._body.position
        return math.hypot(self.goal_center[0] - x, self.goal_center[1] - y)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        super().reset(seed=seed)
        offset = self.np_random.uniform(-1.0, 1.0, 2) * np.array(self.start_half_extent)
        self._build_space(self.start_center[0] + offset[0], self.start_center[1] + offset[1])
        self._t = 0
        self._time_to_goal = math.inf
        self._last_dist = self._goal_distance()
        self._trail = []
        return self._obs(), self._info(0.0)

    def _info(self, progress: float) -> dict[str, Any]:
        reached = math.isfinite(self._time_to_goal)
        return {
            "task_metric": float(reached),
            "goal_reached": reached,
            "time_to_goal": self._time_to_goal,
            "reward_progress": progress,
        }

    def simulate(self, action: Action) -> None:
        assert self._space is not None and self._body is not None, "call reset() first"
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        norm = math.hypot(a[0], a[1])
        if norm > 1.0:  # the force's magnitude is bounded, whatever its direction
            a = a / norm
        fx, fy = a[0] * self.max_force, a[1] * self.max_force
        body, dt = self._body, self.control_dt / self._substeps
        for _ in range(self._substeps):
            vx, vy = body.velocity
            body.force = (fx - self.drag * vx, fy - self.drag * vy)
            self._space.step(dt)

    def step(self, action: Action) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        self.simulate(action)
        if self.render_mode is not None and self._body is not None:
            self._trail.append((self._body.position.x, self._body.position.y))
        self._t += 1
        dist = self._goal_distance()
        progress, self._last_dist = self._last_dist - dist, dist
        arrived = dist < self.goal_radius and not math.isfinite(self._time_to_goal)
        if arrived:
            self._time_to_goal = self._t * self.control_dt
        reward = progress + (1.0 if arrived else 0.0)
        return self._obs(), float(reward), False, False, self._info(progress)

    # -- pictures ---------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode != "rgb_array":
            return None
        scale, margin = 25.0, 10
        w, h = self.arena_size
        size = (int(w * scale) + 2 * margin, int(h * scale) + 2 * margin)
        image = Image.new("RGB", size, (245, 245, 240))
        draw = ImageDraw.Draw(image)

        def px(x: float, y: float) -> tuple[float, float]:
            return margin + x * scale, size[1] - margin - y * scale

        def disc(x: float, y: float, r: float, fill: tuple[int, int, int]) -> None:
            (x0, y0), (x1, y1) = px(x - r, y + r), px(x + r, y - r)
            draw.ellipse((x0, y0, x1, y1), fill=fill)

        draw.rectangle((*px(0, h), *px(w, 0)), outline=(60, 60, 60), width=2)
        (sx, sy), (ex, ey) = self.start_center, self.start_half_extent
        draw.rectangle((*px(sx - ex, sy + ey), *px(sx + ex, sy - ey)), fill=(210, 225, 250))
        disc(*self.goal_center, self.goal_radius, (180, 230, 180))
        for ox, oy, r in self.obstacles:
            disc(ox, oy, r, (120, 120, 120))
        if len(self._trail) > 1:
            draw.line([px(x, y) for x, y in self._trail], fill=(240, 150, 110), width=2)
        if self._body is not None:
            disc(*self._body.position, self.body_radius, (220, 80, 40))
        return np.asarray(image, dtype=np.uint8)
