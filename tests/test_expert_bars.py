"""The scripted experts meet the measured bars of the foundation issue.

10 seeded episodes of 10 s each (the runner's episodes end at the goal):
- quadruped: mean ``base_vx`` >= 0.4 m/s, no falls;
- walker: mean ``torso_vx`` >= 0.5 m/s, at most one fall;
- runner: reaches the goal every time.
"""

from __future__ import annotations

import pytest

from npcskills.data.collect import collect


@pytest.mark.parametrize(
    "character, feature, min_speed, max_falls",
    [("quadruped", "base_vx", 0.4, 0), ("walker", "torso_vx", 0.5, 1)],
)
def test_legged_expert_walks_fast_enough_without_falling(
    character: str, feature: str, min_speed: float, max_falls: int
) -> None:
    dataset, summary = collect(character, "expert", episodes=10, seed=0, progress=False)
    assert dataset.metadata.control_dt * 500 == pytest.approx(10.0)
    column = dataset.metadata.observation_names.index(feature)
    speed = float(dataset.observations[:, column].mean())
    falls = int(dataset.terminals.sum())
    print(f"{character}: mean {feature} {speed:.3f} m/s, {falls} falls in 10 episodes")
    assert falls == summary.falls <= max_falls
    assert speed >= min_speed
    # the task metric (distance over time) agrees with the velocity feature
    assert summary.task_metric_mean == pytest.approx(speed, rel=0.15)


def test_runner_expert_reaches_the_goal_every_time() -> None:
    _, summary = collect("runner", "expert", episodes=10, seed=0, progress=False)
    assert summary.task_metric_mean == 1.0 and summary.falls == 0


@pytest.mark.parametrize("character", ["walker", "quadruped"])
def test_styles_move_forward_with_other_postures(character: str) -> None:
    """The styles a skill set could rediscover: other heights, still walking forward."""
    from npcskills.behaviours import style_names

    height = {"walker": "torso_height", "quadruped": "base_height"}[character]
    speed = {"walker": "torso_vx", "quadruped": "base_vx"}[character]
    heights = {}
    for behaviour in ["expert", *style_names(character)]:
        dataset, _ = collect(character, behaviour, episodes=2, seed=1, progress=False)
        names = dataset.metadata.observation_names
        heights[behaviour] = float(dataset.observations[:, names.index(height)].mean())
        assert dataset.observations[:, names.index(speed)].mean() > 0.2, behaviour
    spread = max(heights.values()) - min(heights.values())
    assert spread > 0.1 * heights["expert"], heights
