"""Scripted gaits for the walker (``npcskills.envs.walker``), a planar quadruped.

One controller, :class:`GaitController`, makes every gait, a trot: the diagonal pairs (front
left with hind right, front right with hind left) step half a cycle apart, so a front and a
hind foot are on the ground at all times. Each foot follows a periodic path relative to its
hip: a straight backward sweep along the ground during stance, then a raised forward return
during swing. Two-link inverse kinematics turns the path into hip and knee targets, and the
inverse of the environment's linear action map turns those into actions. The path is drawn
in the torso's frame (tilted by the pitch aimed at), not a level one, so the stance hips
hold the torso's pitch; light feedback on the measured pitch also lengthens the front legs
and shortens the hind ones (or the reverse) to keep the body level.

:data:`EXPERT` is one steady gait; :data:`STYLES` vary body height, stride length, cadence
and foot lift at a similar forward speed, each at its own body height but high step. Each
episode draws small variations of height, stride and cadence, a random starting phase and
small action noise from the controller's ``rng``; the stride and lift ramp up over the
first half second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from npcskills.behaviours.base import BehaviourFactory, Controller
from npcskills.envs.base import Action, CharacterEnv, Obs
from npcskills.envs.walker import WalkerEnv


@dataclass(frozen=True)
class GaitParams:
    """A gait. Lengths in metres, cadence in cycles per second."""

    height: float = 0.47
    """Hip height above the ground during stance (the torso's centre is 0.04 m higher)."""
    stride: float = 0.24
    """Length of a foot's backward sweep relative to the hip."""
    cadence: float = 2.0
    lift: float = 0.06
    """Peak foot clearance during swing."""
    duty: float = 0.6
    """Fraction of a cycle each foot is on the ground."""
    offsets: tuple[float, ...] = (0.0, 0.5, 0.5, 0.0)
    """Phase of each leg (front left, front right, hind left, hind right): a trot."""
    foot_x: float = 0.0
    """Centre of the sweep, forward of the hip."""
    pitch: float = 0.0
    """Torso pitch aimed at (rad, positive nose up)."""
    pitch_gain: float = 0.3
    """Leg length change per radian of pitch error (m/rad)."""
    pitch_rate_gain: float = 0.0
    """Leg length change per rad/s of pitch rate (m s/rad)."""
    max_correction: float = 0.06
    """Bound of the pitch feedback's leg length change (m)."""
    ramp_time: float = 0.5
    """Seconds over which stride and lift grow from zero at the start of an episode."""
    param_jitter: float = 0.03
    """Relative random variation of height, stride and cadence, drawn once per episode."""
    action_noise: float = 0.02
    """Standard deviation of the noise added to each action."""


class GaitController:
    """Phase-based trotting gait; see the module docstring."""

    def __init__(self, env: CharacterEnv, rng: np.random.Generator, params: GaitParams) -> None:
        self._rng = rng
        j = params.param_jitter
        jitter = rng.uniform(-j, j, 3) if j > 0.0 else np.zeros(3)
        self.params = replace(
            params,
            height=params.height * (1.0 + jitter[0]),
            stride=params.stride * (1.0 + jitter[1]),
            cadence=params.cadence * (1.0 + jitter[2]),
        )
        self._phase0 = float(rng.uniform(0.0, 1.0))
        if not isinstance(env, WalkerEnv):
            raise TypeError(f"a walker gait needs the unwrapped WalkerEnv, not {type(env)}")
        self._lo = np.array([s.lo for s in env.joint_specs])
        self._hi = np.array([s.hi for s in env.joint_specs])
        self._l1, self._l2, self._r = env.thigh_length, env.shin_length, env.foot_radius
        # +1 for a front leg, -1 for a hind one
        self._signs = [1.0 if n.startswith("front") else -1.0 for n in env.leg_names]
        self._dt = env.control_dt
        self._index = {n: i for i, n in enumerate(env.observation_names)}
        self._steps = 0

    def _foot(self, phase: float, height: float, amp: float) -> tuple[float, float]:
        """Foot position relative to the hip, level frame, at ``phase`` in [0, 1); ``amp``
        scales the stride and the lift."""
        p = self.params
        if phase < p.duty:
            u = phase / p.duty
            x = amp * p.stride * (0.5 - u)
            y = -height
        else:
            u = (phase - p.duty) / (1.0 - p.duty)
            x = amp * p.stride * (0.5 * -math.cos(math.pi * u))
            y = -height + amp * p.lift * math.sin(math.pi * u)
        return x + p.foot_x, y

    def _ik(self, x: float, y: float) -> tuple[float, float]:
        """Hip and knee angles that put the foot centre at (x, y) from the hip (torso frame)."""
        l1, l2 = self._l1, self._l2
        d2 = x * x + y * y
        d_max = 0.999 * (l1 + l2)
        if d2 > d_max * d_max:
            s = d_max / math.sqrt(d2)
            x, y, d2 = x * s, y * s, d_max * d_max
        c = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        knee = -math.acos(max(-1.0, min(1.0, c)))
        hip = math.atan2(x, -y) - math.atan2(l2 * math.sin(knee), l1 + l2 * math.cos(knee))
        return hip, knee

    def act(self, obs: Obs) -> Action:
        p = self.params
        pitch = float(obs[self._index["torso_pitch"]])
        rate = float(obs[self._index["torso_pitch_rate"]])
        t = self._steps * self._dt
        self._steps += 1
        cycle = t * p.cadence + self._phase0
        err = p.pitch_gain * (pitch - p.pitch) + p.pitch_rate_gain * rate
        err = max(-p.max_correction, min(p.max_correction, err))
        amp = min(1.0, t / p.ramp_time) if p.ramp_time > 0.0 else 1.0
        # the foot's centre is one radius above the ground
        leg_height = p.height - self._r
        targets: list[float] = []
        # the path is drawn in a frame tilted by the pitch aimed at, not the measured one: a
        # stance hip then holds the torso's pitch instead of following it
        cp, sp = math.cos(p.pitch), math.sin(p.pitch)
        for offset, sign in zip(p.offsets, self._signs, strict=True):
            phase = (cycle + offset) % 1.0
            x, y = self._foot(phase, leg_height - sign * err, amp)
            # level frame -> torso frame
            xt, yt = x * cp + y * sp, -x * sp + y * cp
            targets += self._ik(xt, yt)
        a = 2.0 * (np.asarray(targets) - self._lo) / (self._hi - self._lo) - 1.0
        if p.action_noise > 0.0:
            a = a + self._rng.normal(0.0, p.action_noise, a.shape)
        out: Action = np.clip(a, -1.0, 1.0).astype(np.float32)
        return out


def gait(params: GaitParams) -> BehaviourFactory:
    """A behaviour factory for the gait ``params``."""

    def factory(env: CharacterEnv, rng: np.random.Generator) -> Controller:
        return GaitController(env, rng, params)

    return factory


EXPERT_PARAMS = GaitParams()
EXPERT: BehaviourFactory = gait(EXPERT_PARAMS)

STYLES: dict[str, BehaviourFactory] = {
    # Each style rides at its own height where it can (crouched lowest, then long stride, the
    # expert and high step, quick steps, tall; the heights measured in the demo's data:
    # docs/results/2026-12-15-walker-demo-config.md), so the diversity features (torso
    # height and pitch) can tell the styles apart. With long stride and quick steps at the
    # expert's height, the skills blended four gaits of one posture, which the features could
    # not separate and, without the phase clock, the policies could not follow
    # (docs/results/2026-12-15-policy-extraction.md).
    "crouched": gait(replace(EXPERT_PARAMS, height=0.38, stride=0.22, cadence=2.2)),
    "tall": gait(replace(EXPERT_PARAMS, height=0.51, stride=0.22, cadence=2.4)),
    "long_stride": gait(replace(EXPERT_PARAMS, height=0.43, stride=0.34, cadence=1.4)),
    "quick_steps": gait(replace(EXPERT_PARAMS, height=0.50, stride=0.16, cadence=3.0)),
    "high_step": gait(replace(EXPERT_PARAMS, lift=0.11, stride=0.28, cadence=1.7)),
}
