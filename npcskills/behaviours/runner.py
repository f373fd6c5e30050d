"""Scripted runner behaviours: follow a route from the start position to the goal.

A route is a quadratic Bezier curve whose control point sits ``bend`` metres to the left
(positive) or right (negative) of the straight line's midpoint, so the path's widest
deviation from the straight line is ``bend / 2``. The expert runs straight (``bend = 0``)
with a slowly wandering lateral offset; the styles are arcs of different widths. The
controller is pure pursuit: aim at a point ``lookahead`` metres further along the route
and push towards the velocity that gets there at ``speed``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from npcskills.behaviours.base import BehaviourFactory
from npcskills.envs.base import Action, CharacterEnv, Obs
from npcskills.envs.runner import RunnerEnv


@dataclass(frozen=True)
class Route:
    """How a runner controller moves: the route's bend and the speed along it."""

    bend: float  # m, lateral offset of the Bezier control point (+ = left of travel)
    speed: float = 1.6  # m/s
    wander: float = 0.0  # m, standard deviation of the slowly varying lateral offset
    lookahead: float = 0.8  # m


class RouteFollower:
    """Pure-pursuit controller along one route, built for one episode."""

    def __init__(self, env: CharacterEnv, rng: np.random.Generator, route: Route) -> None:
        assert isinstance(env, RunnerEnv), "runner behaviours drive the runner"
        self._env = env
        self._rng = rng
        self._route = route
        self._speed = route.speed * rng.uniform(0.9, 1.1)
        self._offset = 0.0
        self._points = np.empty((0, 2))
        self._normals = np.empty((0, 2))
        self._spacing = 0.05

    def _plan(self, start: np.ndarray) -> None:
        goal = np.asarray(self._env.goal_center)
        line = goal - start
        normal = np.array([-line[1], line[0]]) / np.linalg.norm(line)
        control = start + 0.5 * line + self._route.bend * normal
        t = np.linspace(0.0, 1.0, 400)[:, None]
        curve = (1 - t) ** 2 * start + 2 * (1 - t) * t * control + t**2 * goal  # (400, 2)
        # resample at even spacing so that "lookahead metres" means metres
        seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        even = np.arange(0.0, s[-1], self._spacing)
        self._points = np.stack([np.interp(even, s, curve[:, i]) for i in range(2)], axis=1)
        tangents = np.gradient(self._points, axis=0)
        tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
        self._normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)

    def act(self, obs: Obs) -> Action:
        pos, vel = obs[0:2].astype(np.float64), obs[2:4].astype(np.float64)
        if len(self._points) == 0:
            self._plan(pos)
        nearest = int(np.argmin(np.sum((self._points - pos) ** 2, axis=1)))
        ahead = min(nearest + int(self._route.lookahead / self._spacing), len(self._points) - 1)
        if self._route.wander > 0.0:  # Ornstein-Uhlenbeck lateral offset, ~1 s correlation
            self._offset += -0.05 * self._offset + self._route.wander * 0.3 * self._rng.normal()
        target = self._points[ahead] + self._offset * self._normals[ahead]
        goal = np.asarray(self._env.goal_center)
        if ahead == len(self._points) - 1:
            target = goal
        direction = target - pos
        # arrive: slow down within 1 m of the goal and wait there
        speed = self._speed * min(1.0, float(np.linalg.norm(goal - pos)))
        desired = speed * direction / max(float(np.linalg.norm(direction)), 1e-6)
        force = self._env.drag * desired + 4.0 * (desired - vel)
        action: Action = np.clip(force / self._env.max_force, -1.0, 1.0).astype(np.float32)
        return action


def _route_behaviour(route: Route) -> BehaviourFactory:
    return partial(RouteFollower, route=route)


EXPERT: BehaviourFactory = _route_behaviour(Route(bend=0.0, wander=0.15))
STYLES: dict[str, BehaviourFactory] = {
    "arc_left_wide": _route_behaviour(Route(bend=4.5, wander=0.1)),
    "arc_left_narrow": _route_behaviour(Route(bend=2.2, wander=0.1)),
    "arc_right_narrow": _route_behaviour(Route(bend=-2.2, wander=0.1)),
    "arc_right_wide": _route_behaviour(Route(bend=-4.5, wander=0.1)),
}
