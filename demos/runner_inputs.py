"""Write the input log of a scripted keyboard player who runs the runner to its goal.

A stand-in for a person at the keys, so that the record -> train path is reproducible:
each step it holds the arrow keys a player would (only -1, 0 or 1 on each axis, like a
keyboard): right until the runner would coast into the goal, then taps to stay in it; up
or down while it is more than 0.3 m off the goal's line. The log is the documented input
log (docs/data-formats.md), so `npcskills record runner --inputs` re-simulates it:

    python demos/runner_inputs.py -o runner-player.inputs.json --episodes 20 --seed 1
    npcskills record runner -o runner-player.csv --inputs runner-player.inputs.json
    npcskills train demos/runner.yaml --set data.traces=runner-player.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path

from npcskills.data.inputlog import InputLog, LoggedEpisode
from npcskills.record import EpisodeSim

COAST_SECONDS = 1.0 / 3.0  # the runner's drag time constant (mass 1 kg / drag 3 N s/m)


def keys(obs: tuple[float, ...]) -> tuple[float, float]:
    """The arrows held for one step: -1, 0 or 1 on each axis."""
    _, _, vx, vy, dx, dy = obs
    # where the runner would stop if every key were released now
    ahead_x, ahead_y = dx - vx * COAST_SECONDS, dy - vy * COAST_SECONDS
    push_x = 1.0 if ahead_x > 0.15 else -1.0 if ahead_x < -0.15 else 0.0
    push_y = 1.0 if ahead_y > 0.3 else -1.0 if ahead_y < -0.3 else 0.0
    return push_x, push_y


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("-o", "--out", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    sim = EpisodeSim("runner", render=False)
    episodes = []
    for index in range(args.episodes):
        obs, end, steps = sim.reset(args.seed, index), None, []
        while end is None:
            axes = keys(tuple(float(v) for v in obs))
            obs, end = sim.step(axes)
            steps.append(axes)
        episodes.append(LoggedEpisode(index, end, tuple(steps)))
    sim.close()
    axes_names = tuple(a.name for a in sim.steering.axes)
    InputLog("runner", args.seed, 0.05, axes_names, tuple(episodes)).save(args.out)
    print(f"wrote {args.out}: {len(episodes)} episodes")


if __name__ == "__main__":
    main()
