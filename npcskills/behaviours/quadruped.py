"""Scripted trot gaits for the quadruped.

One parametrised controller, :class:`TrotController`: diagonal leg pairs (FL+HR, FR+HL)
alternate in antiphase. Each foot follows a cycle in its leg's sagittal plane: in stance it
slides backwards at constant speed from ``+stride/2`` to ``-stride/2`` (ahead of/behind the
hip) at the body height; in swing it returns forwards along a smooth curve, raised by up to
``lift``. Two-link inverse kinematics turns foot positions into hip-flexion and knee
targets, and those into actions.

The foot cycle is fixed for an episode, so it is tabulated once per episode (joint
actions over one gait cycle); ``act`` only looks the table up at the current phase and adds
a heading correction (a differential stride between the left and right legs, also
tabulated), so that it costs a few microseconds.

``EXPERT`` is a steady trot; ``STYLES`` are trots with a different body height, stride,
cadence or posture, moving forward at about the expert's speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import NDArray

from npcskills.behaviours.base import BehaviourFactory
from npcskills.envs.base import Action, CharacterEnv, Obs
from npcskills.envs.quadruped import ACTION_SCALE, NOMINAL_POSE, QuadrupedEnv

# Leg geometry of the model (assets/quadruped.xml).
THIGH = 0.16
SHANK = 0.16
FOOT_RADIUS = 0.016
HIP_X = 0.19
"""Distance of the hips ahead of/behind the torso centre."""

# Phase offset of each leg (fl, fr, hl, hr): diagonal pairs in antiphase.
_LEG_OFFSET = np.array([0.0, math.pi, math.pi, 0.0])
_LEFT = np.array([1.0, -1.0, 1.0, -1.0])  # +1 for left legs
_FRONT = np.array([1.0, 1.0, -1.0, -1.0])  # +1 for front legs
_TABLE_SIZE = 512
_LOW = np.full(12, -1.0, dtype=np.float32)
_HIGH = np.full(12, 1.0, dtype=np.float32)
_NOISE_BLOCK = 500
_YAW_RATE_INDEX = QuadrupedEnv.observation_names.index("yaw_rate")


@dataclass(frozen=True)
class TrotParams:
    """A trot's shape. Lengths in metres, angles in radians."""

    height: float = 0.22
    """Hip height above the floor (torso axis height)."""
    stride: float = 0.14
    """Foot travel relative to the hip during stance."""
    frequency: float = 2.5
    """Gait cycles per second."""
    lift: float = 0.05
    """Foot clearance at mid-swing."""
    pitch: float = 0.0
    """Nose-down body pitch, made by lowering the front hips and raising the hind ones."""
    foot_x: float = 0.0
    """Neutral foot position ahead of the hip."""
    duty: float = 0.5
    """Fraction of the cycle each foot is on the ground."""
    ramp_time: float = 0.6
    """Seconds over which the gait grows from standing to full stride."""
    heading_gain: float = 0.8
    """Differential stride (fraction of the stride) per radian of heading error."""
    param_noise: float = 0.03
    """Relative per-episode jitter of height and stride."""
    frequency_noise: float = 0.0
    """Relative per-episode jitter of the cadence. None by default, so that a gait whose
    frequency matches the env's ``gait_period`` stays in step with its phase clock."""
    action_noise: float = 0.01
    """Standard deviation of the per-step noise added to the actions (truncated at 3 sigma)."""


def leg_ik(x: NDArray[np.float64], z: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Hip-flexion and knee angles putting the foot centre at (x, z) from the hip (z < 0).

    Knees bend backwards (negative knee angle); out-of-reach targets are clamped.
    """
    d2 = x * x + z * z
    cos_knee = (d2 - THIGH * THIGH - SHANK * SHANK) / (2.0 * THIGH * SHANK)
    knee = -np.arccos(np.clip(cos_knee, -1.0, 0.995))
    alpha = np.arctan2(-x, -z)
    hip = alpha - np.arctan2(SHANK * np.sin(knee), THIGH + SHANK * np.cos(knee))
    return hip, knee


def gait_table(
    p: TrotParams, steer: NDArray[np.float64] | float = 0.0, n: int = _TABLE_SIZE
) -> NDArray[np.float64]:
    """Actions (n, 12) over one cycle, row i at phase 2 pi i / n (FL's cycle).

    ``steer`` scales each leg's stride by ``1 + steer`` (a (4,) array or a number).
    """
    phase = 2.0 * math.pi * np.arange(n)[:, None] / n + _LEG_OFFSET[None, :]
    s = np.mod(phase, 2.0 * math.pi) / (2.0 * math.pi)
    stride = p.stride * (1.0 + np.asarray(steer, dtype=np.float64))
    stance = s < p.duty
    u_st = s / p.duty
    u_sw = (s - p.duty) / (1.0 - p.duty)
    x = np.where(
        stance,
        stride * (0.5 - u_st),
        stride * (-0.5 + 0.5 * (1.0 - np.cos(math.pi * u_sw))),
    )
    hip_h = p.height - _FRONT * (HIP_X * math.sin(p.pitch))
    z = -(hip_h - FOOT_RADIUS) + np.where(stance, 0.0, p.lift * np.sin(math.pi * u_sw))
    hip, knee = leg_ik(x + p.foot_x, z)
    q = np.zeros((n, 12))
    q[:, 1::3] = hip - p.pitch  # joint angles are measured from the tilted torso
    q[:, 2::3] = knee
    return np.asarray((q - NOMINAL_POSE) / ACTION_SCALE)


class TrotController:
    """A trot from a gait table, with heading hold (yaw integrated from ``yaw_rate``)."""

    def __init__(self, env: CharacterEnv, rng: np.random.Generator, params: TrotParams) -> None:
        u = rng.uniform(-1.0, 1.0, 3)
        p = replace(
            params,
            height=params.height * (1.0 + params.param_noise * u[0]),
            stride=params.stride * (1.0 + params.param_noise * u[1]),
            frequency=params.frequency * (1.0 + params.frequency_noise * u[2]),
        )
        self._rng = rng
        self._dt = env.control_dt
        self._steps = 0
        self._yaw = 0.0
        self.yaw_target = 0.0
        """Heading held (rad, + = left); 0 is the start heading. ``npcskills record`` turns it."""
        self._noise = np.empty((0, 12), dtype=np.float32)
        self.retune(p)

    def retune(self, p: TrotParams) -> None:
        """Take the gait ``p`` from the next step on, in phase (``npcskills record`` steers a
        trot live this way); the tables are rebuilt, the step count and heading kept."""
        self.params = p
        table = gait_table(p)
        # Action change per unit of steer (left legs longer, right shorter: turn right).
        eps = 0.05
        steer_table = (gait_table(p, steer=eps * _LEFT) - table) / eps
        self._table = table.astype(np.float32)
        self._steer_table = steer_table.astype(np.float32)
        self._stand = gait_table(replace(p, stride=0.0, lift=0.0), n=1)[0].astype(np.float32)
        self._cycles_per_step = p.frequency * self._dt
        self._ramp_steps = max(1, round(p.ramp_time / self._dt))
        # The per-step noise is truncated at 3 sigma, so |action| has a known bound (the
        # start-up ramp blends gait and standing pose, so stays within the larger of theirs);
        # when the bound is within [-1, 1] (every gait here) act() can skip clipping.
        gait_bound = np.abs(self._table).max() + 0.5 * np.abs(self._steer_table).max()
        bound = max(gait_bound, np.abs(self._stand).max()) + 3.0 * p.action_noise
        self._needs_clip = bool(bound > 0.999)

    def act(self, obs: Obs) -> Action:
        """The gait table's row at this step's phase, steered, with noise, in [-1, 1]."""
        k = self._steps
        self._steps = k + 1
        # Heading: integrate the yaw rate (level-torso approximation) and steer against it.
        self._yaw += float(obs[_YAW_RATE_INDEX]) * self._dt
        steer = min(max(self.params.heading_gain * (self._yaw - self.yaw_target), -0.5), 0.5)
        i = int(k * self._cycles_per_step * _TABLE_SIZE) % _TABLE_SIZE
        # float32 throughout and few ufunc calls: a numpy call on a 12-vector is mostly call
        # overhead (measured: docs/results/2026-12-14-engine-side-timings.md).
        out: Action = self._table[i] + steer * self._steer_table[i]
        if k < self._ramp_steps:
            w = k / self._ramp_steps
            out = w * out + (1.0 - w) * self._stand
        j = k % _NOISE_BLOCK
        if j == 0:  # noise drawn in blocks: one generator call per 500 steps, not per step
            noise = self._rng.standard_normal((_NOISE_BLOCK, 12), dtype=np.float32)
            self._noise = self.params.action_noise * np.clip(noise, -3.0, 3.0)
        out += self._noise[j]
        if self._needs_clip:
            out = np.minimum(np.maximum(out, _LOW), _HIGH)
        return out


def trot(params: TrotParams) -> BehaviourFactory:
    """The behaviour factory of a trot with ``params``."""
    factory: BehaviourFactory = partial(TrotController, params=params)
    return factory


EXPERT_PARAMS = TrotParams()
STYLE_PARAMS: dict[str, TrotParams] = {
    "low_crouch": TrotParams(height=0.17, stride=0.14, lift=0.04),
    "tall": TrotParams(height=0.26, stride=0.14, lift=0.05),
    "long_stride": TrotParams(stride=0.20, frequency=1.8, lift=0.06),
    "quick_steps": TrotParams(stride=0.11, frequency=3.6, lift=0.035),
    "pitched": TrotParams(pitch=0.15),
}

EXPERT: BehaviourFactory = trot(EXPERT_PARAMS)
STYLES: dict[str, BehaviourFactory] = {k: trot(v) for k, v in STYLE_PARAMS.items()}
