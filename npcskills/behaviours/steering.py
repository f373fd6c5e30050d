"""What a person's sticks and keys do to a character in ``npcskills record``.

The runner is driven directly: two axes are its action. A person cannot drive the walker's 8
or the quadruped's 12 joints, so, as a game's animation controller would, the axes steer the
scripted gait live (``npcskills.behaviours.walker.GaitController`` and
``npcskills.behaviours.quadruped.TrotController``) through its parameters: forward speed
(stride length), body height, and step height (walker) or heading (quadruped). What is
recorded are the states.

An axis is a number in [-1, 1] held for one control step (keys give -1, 0 or 1; a stick any
value, rounded to :data:`AXIS_STEP`). A gait parameter follows its axis through a first-order
filter of :data:`BLEND_SECONDS`, so a key press blends into the gait instead of jerking it.
Everything here is a pure function of the axes, the observations and the episode's
generator, so a session re-simulated from its logged axes gives the same states.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from npcskills.behaviours import quadruped, walker
from npcskills.envs.base import Action, CharacterEnv, Obs

AXIS_STEP = 0.01
"""Resolution of a logged axis value (a stick's reading is rounded to it)."""
BLEND_SECONDS = 0.3
"""Time constant with which a gait parameter follows its axis."""


@dataclass(frozen=True)
class Axis:
    """One control: its name, the keys that push it down and up, and its gamepad axis."""

    name: str
    meaning: str
    keys_down: tuple[str, ...]
    keys_up: tuple[str, ...]
    pad_axis: int
    pad_sign: float  # +1, or -1 where the stick's "up" reads negative


def quantize(value: float) -> float:
    """An axis value as it is logged: clipped to [-1, 1], rounded to :data:`AXIS_STEP`."""
    return round(max(-1.0, min(1.0, value)) / AXIS_STEP) * AXIS_STEP


class Steering(Protocol):
    """Turns axes into the character's action, one control step at a time."""

    axes: tuple[Axis, ...]

    def start(self, env: CharacterEnv, rng: np.random.Generator) -> None:
        """A new episode, right after ``env.reset``."""

    def act(self, obs: Obs, axes: tuple[float, ...]) -> Action: ...

    def status(self) -> str:
        """One line for the screen: what the gait is doing now."""


_SPEED = Axis("speed", "faster / slower", ("down", "s"), ("up", "w"), 1, -1.0)
_HEIGHT = Axis("height", "taller / lower", ("q",), ("e",), 3, -1.0)


class RunnerSteering:
    """Direct control: the axes are the push (the runner bounds its magnitude to 1)."""

    axes = (
        Axis("move_x", "push right / left", ("left", "a"), ("right", "d"), 0, 1.0),
        Axis("move_y", "push up / down", ("down", "s"), ("up", "w"), 1, -1.0),
    )

    def start(self, env: CharacterEnv, rng: np.random.Generator) -> None:
        pass

    def act(self, obs: Obs, axes: tuple[float, ...]) -> Action:
        return np.asarray(axes, dtype=np.float32)

    def status(self) -> str:
        return "direct control"


class _Blend:
    """Axis values filtered towards their targets (see :data:`BLEND_SECONDS`)."""

    def __init__(self, size: int, dt: float) -> None:
        self.value = np.zeros(size)
        self._alpha = min(1.0, dt / BLEND_SECONDS)

    def follow(self, axes: tuple[float, ...]) -> np.ndarray:
        self.value = self.value + self._alpha * (np.asarray(axes, dtype=np.float64) - self.value)
        return self.value


class WalkerSteering:
    """The walker's expert trot with live stride (speed), body height and step height."""

    axes = (
        _SPEED,
        _HEIGHT,
        Axis("lift", "higher / lower steps", ("left", "a"), ("right", "d"), 0, 1.0),
    )
    stride_range = 0.4  # relative change of the stride at full speed axis
    height_range = 0.04  # m: 0.51 m at full axis, the "tall" style; legs reach 0.52 m
    lift_range = 0.6  # relative

    def start(self, env: CharacterEnv, rng: np.random.Generator) -> None:
        self._gait = walker.GaitController(env, rng, walker.EXPERT_PARAMS)
        self._base = self._gait.params  # with this episode's jitter
        self._blend = _Blend(len(self.axes), env.control_dt)

    def act(self, obs: Obs, axes: tuple[float, ...]) -> Action:
        speed, height, lift = self._blend.follow(axes)
        b = self._base
        self._gait.params = replace(
            b,
            stride=b.stride * (1.0 + self.stride_range * speed),
            height=b.height + self.height_range * height,
            lift=b.lift * (1.0 + self.lift_range * lift),
        )
        return self._gait.act(obs)

    def status(self) -> str:
        p = self._gait.params
        return f"stride {p.stride:.3f} m  height {p.height:.3f} m  lift {p.lift:.3f} m"


class QuadrupedSteering:
    """The quadruped's expert trot with live stride (speed), body height and heading."""

    axes = (
        _SPEED,
        _HEIGHT,
        Axis("turn", "turn left / right", ("right", "d"), ("left", "a"), 0, -1.0),
    )
    stride_range = 0.4  # relative
    height_range = 0.04  # m
    turn_rate = 0.8  # rad/s of heading target at full turn axis
    retune_below = 1e-4  # smallest parameter change that rebuilds the gait tables

    def start(self, env: CharacterEnv, rng: np.random.Generator) -> None:
        self._gait = quadruped.TrotController(env, rng, quadruped.EXPERT_PARAMS)
        self._base = self._gait.params
        self._blend = _Blend(2, env.control_dt)
        self._dt = env.control_dt

    def act(self, obs: Obs, axes: tuple[float, ...]) -> Action:
        speed, height = self._blend.follow(axes[:2])
        b, p = self._base, self._gait.params
        stride = b.stride * (1.0 + self.stride_range * speed)
        body = b.height + self.height_range * height
        if max(abs(stride - p.stride), abs(body - p.height)) > self.retune_below:
            self._gait.retune(replace(p, stride=stride, height=body))
        self._gait.yaw_target += self.turn_rate * axes[2] * self._dt
        return self._gait.act(obs)

    def status(self) -> str:
        p = self._gait.params
        return (
            f"stride {p.stride:.3f} m  height {p.height:.3f} m  "
            f"heading {np.degrees(self._gait.yaw_target):+.0f} deg"
        )


STEERING: dict[str, type[RunnerSteering] | type[WalkerSteering] | type[QuadrupedSteering]] = {
    "runner": RunnerSteering,
    "walker": WalkerSteering,
    "quadruped": QuadrupedSteering,
}
