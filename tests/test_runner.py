"""The runner's own behaviour: walls, goal, blocker, and what its scripted routes do."""

from __future__ import annotations

import math

import numpy as np

import npcskills.envs as envs
from npcskills.behaviours import behaviour_factory
from npcskills.data.collect import collect
from npcskills.envs.runner import RunnerEnv


def test_blocked_places_a_blocker_on_the_straight_line() -> None:
    env = RunnerEnv(blocked=True, blocker_position=0.25, blocker_radius=0.6)
    (sx, sy), (gx, gy) = env.start_center, env.goal_center
    bx, by, r = env.obstacles[-1]
    assert r == 0.6
    assert math.isclose(bx, sx + 0.25 * (gx - sx)) and math.isclose(by, sy + 0.25 * (gy - sy))


def test_walls_keep_the_character_inside() -> None:
    env = RunnerEnv()
    obs, _ = env.reset(seed=0)
    for _ in range(200):  # push left and down into the corner
        obs, *_ = env.step(np.array([-1.0, -1.0], np.float32))
    assert obs[0] > 0.0 and obs[1] > 0.0


def test_straight_expert_walks_into_the_blocker_and_a_wide_arc_goes_round() -> None:
    def reaches(behaviour: str) -> bool:
        env = envs.make("runner", blocked=True)
        obs, _ = env.reset(seed=0)
        controller = behaviour_factory("runner", behaviour)(env.unwrapped, np.random.default_rng(0))
        while True:
            obs, _, term, trunc, info = env.step(controller.act(obs))
            assert not term  # the runner has no failure
            if trunc:
                return bool(info["goal_reached"])

    assert not reaches("expert")
    assert reaches("arc_left_wide") and reaches("arc_right_wide")


def test_a_character_that_arrives_waits_at_the_goal() -> None:
    dataset, summary = collect("runner", "expert", episodes=1, seed=0, progress=False)
    assert summary.task_metric_mean == 1.0 and not dataset.terminals.any()
    assert dataset.timeouts[-1] and dataset.size == 200
    last = dataset.observations[-20:]
    assert np.all(np.hypot(last[:, 4], last[:, 5]) < RunnerEnv.goal_radius)


def test_arcs_deviate_from_the_straight_line_by_their_width() -> None:
    def max_deviation(behaviour: str) -> float:
        dataset, _ = collect("runner", behaviour, episodes=3, seed=0, progress=False)
        return float(np.abs(dataset.observations[:, 1] - RunnerEnv.goal_center[1]).max())

    straight, narrow, wide = (
        max_deviation(b) for b in ("expert", "arc_left_narrow", "arc_left_wide")
    )
    assert straight < 0.8 < narrow < wide
