"""The walker: a side-view articulated four-legged character on flat ground (pymunk, SI units).

Its sections (description, spaces, reward, start, end, arguments, version history) are in
:class:`WalkerEnv`'s docstring, in the layout of Gymnasium's own MuJoCo environments.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import pymunk
from PIL import Image, ImageDraw

from npcskills.envs.base import Action, CharacterEnv, Obs

# The setter itself: ``body.torque = t`` passes through pymunk's ``__setattr__`` hook, which
# more than doubles its cost, and torques are set for every body at every substep.
_set_torque: Callable[[pymunk.Body, float], None] = vars(pymunk.Body)["torque"].fset

GROUP = 1  # ShapeFilter group of the character's shapes: they never collide with each other


class JointSpec(NamedTuple):
    """A motorised joint: its range (rad), PD gains and torque limit (N m)."""

    name: str
    lo: float
    hi: float
    kp: float
    kd: float
    max_torque: float


LEGS: tuple[tuple[str, float], ...] = (
    ("front_left", 1.0),
    ("front_right", 1.0),
    ("hind_left", -1.0),
    ("hind_right", -1.0),
)
"""The legs, each with the side of the torso's centre its hip is on (+1 front, -1 hind)."""

HIP = (-1.3, 1.3, 250.0, 6.0, 60.0)
KNEE = (-2.4, 0.0, 250.0, 3.0, 50.0)


class WalkerEnv(CharacterEnv):
    """Walk forward (+x) on flat ground without falling.

    ## Description

    A planar quadruped seen from the side (pymunk, gravity 9.81 m/s^2). A box torso
    (0.7 m x 0.12 m, 8 kg) carries a hip 0.28 m from its centre at each end; two legs hang
    from each hip, a *left* (near) and a *right* (far) one, which move in the same plane but
    never touch each other. Each leg is a thigh and a shin (0.26 m each, 0.8 kg and 0.4 kg)
    ending in a round foot (radius 0.03 m, friction 1); the knees point forward (a bent knee
    moves the foot back from the thigh's line). Four legs rather than two because a planar
    body on one front and one hind leg has only one foot down whenever it steps, and tips
    over it; with four, a trot keeps a front and a hind foot on the ground at all times.
    The character's shapes share a ``ShapeFilter`` group, so its parts never collide with
    each other, only with the ground (a static segment from x = -20 m to 180 m whose top is
    y = 0). Angles are in radians, counter-clockwise positive; the character faces +x, so a
    positive pitch raises the nose.

    ## Action Space

    ``Box(-1, 1, (8,), float32)``, one per joint, in ``action_names`` order:
    ``front_left_hip, front_left_knee, front_right_hip, front_right_knee, hind_left_hip,
    hind_left_knee, hind_right_hip, hind_right_knee``. Each is clipped to [-1, 1] and
    mapped linearly onto its joint's range as the target angle of a PD torque
    ``kp (target - angle) - kd rate``, clipped to the joint's torque limit and recomputed at
    every physics substep (5 substeps per 0.02 s control step: 250 Hz physics, 50 Hz
    control); a ``RotaryLimitJoint`` bounds each joint to its range:

    | joint | range (rad) | kp (N m/rad) | kd (N m s/rad) | torque limit (N m) |
    |---|---|---|---|---|
    | hip | [-1.3, 1.3] | 250 | 6 | 60 |
    | knee | [-2.4, 0] | 250 | 3 | 50 |

    ## Observation Space

    ``Box(-inf, inf, (27,), float32)``, in ``observation_names`` order:

    | index | name | meaning | unit |
    |---|---|---|---|
    | 0 | ``torso_height`` | torso centre above the ground | m |
    | 1 | ``torso_pitch`` | torso angle | rad |
    | 2 | ``torso_vx`` | torso centre's forward velocity | m/s |
    | 3 | ``torso_vy`` | torso centre's vertical velocity | m/s |
    | 4 | ``torso_pitch_rate`` | torso angular velocity | rad/s |
    | 5, 7, ..., 19 | ``<joint>_angle`` | child body relative to parent | rad |
    | 6, 8, ..., 20 | ``<joint>_vel`` | that angle's rate | rad/s |
    | 21-24 | ``<leg>_foot_contact`` | 1 when the foot is on the ground, else 0 | 1 |
    | 25 | ``phase_sin`` | sin(2 pi time / ``gait_period``), a gait clock | 1 |
    | 26 | ``phase_cos`` | cos of the same | 1 |

    The joints come in action order, each as ``<joint>_angle, <joint>_vel``
    (``front_left_hip_angle, front_left_hip_vel, front_left_knee_angle, ...``); the legs in
    the order ``front_left, front_right, hind_left, hind_right``. A joint angle of 0 is a
    thigh at right angles below the torso, or a straight knee. A foot is on the ground when
    its centre is at most its radius + 4 mm above it.

    ## Rewards

    The reward of a step is ``torso_vx`` (m/s; also ``info["reward_forward"]`` and
    ``info["forward_speed"]``). The task metric is ``forward_speed``:
    ``info["task_metric"]`` is the torso's x displacement since the reset over the elapsed
    time (m/s), the mean forward speed so far; ``info["torso_x"]`` is the torso's x (m).

    ## Starting State

    Standing level on all four feet: each leg's hip at 0.55 rad and knee at -1.1 rad, each
    angle plus noise uniform in [-0.05, 0.05] rad, the torso raised until the lowest foot is
    1 mm above the ground, and every body moving forward at one speed drawn uniformly from
    [-0.05, 0.05] m/s (``self.np_random``).

    ## Episode End

    - Termination (a fall): ``torso_height`` below 0.15 m, ``|torso_pitch|`` above 0.9 rad,
      or the bottom of the torso's bounding box within 2 mm of the ground (y = 0).
    - Truncation: after 500 steps (10 s), by Gymnasium's ``TimeLimit`` wrapper
      (``max_episode_steps`` of the registered id, ``npcskills.envs``).

    ## Arguments

    ``gymnasium.make("npcskills/Walker-v0", **kwargs)`` (after ``import npcskills.envs``):

    | argument | default | meaning |
    |---|---|---|
    | ``gait_period`` | ``0.5`` | seconds per cycle of the phase clock |
    | ``render_mode`` | ``None`` | ``"rgb_array"``: 320 x 240 px frames that follow the torso |

    The phase clock is in the observation only: the physics does not read it.

    ## Version History

    - v0: the first version (commit bd6c260, 2026-12-14); unchanged since apart from class
      attributes that name its style and speed features (6a48066, 2026-12-14).
    """

    name = "walker"
    leg_names: tuple[str, ...] = tuple(leg for leg, _ in LEGS)
    joint_specs: tuple[JointSpec, ...] = tuple(
        JointSpec(f"{leg}_{joint}", *spec)
        for leg, _ in LEGS
        for joint, spec in (("hip", HIP), ("knee", KNEE))
    )
    action_names = tuple(j.name for j in joint_specs)
    observation_names = (
        "torso_height",
        "torso_pitch",
        "torso_vx",
        "torso_vy",
        "torso_pitch_rate",
        *(f"{j.name}_{q}" for j in joint_specs for q in ("angle", "vel")),
        *(f"{leg}_foot_contact" for leg, _ in LEGS),
        "phase_sin",
        "phase_cos",
    )
    control_dt = 0.02
    task_metric_name = "forward_speed"
    style_features = ("torso_height", "torso_pitch")
    speed_feature = "torso_vx"
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    # body, m and kg
    torso_size = (0.7, 0.12)
    torso_mass = 8.0
    hip_x = 0.28  # hips at +-hip_x along the torso from its centre
    hip_y = -0.04
    thigh_length = 0.26
    shin_length = 0.26
    thigh_mass = 0.8
    shin_mass = 0.4
    foot_radius = 0.03
    foot_friction = 1.0
    # standing pose (hip, knee) the episode starts from
    stand_angles = (0.55, -1.1)
    # falls
    min_torso_height = 0.15
    max_abs_pitch = 0.9
    _substeps = 5

    def __init__(self, gait_period: float = 0.5, render_mode: str | None = None) -> None:
        super().__init__(render_mode=render_mode)
        if gait_period <= 0.0:
            raise ValueError("gait_period must be positive")
        self.gait_period = float(gait_period)
        self._space: pymunk.Space | None = None
        self._torso: pymunk.Body | None = None
        self._torso_shape: pymunk.Poly | None = None
        self._bodies: list[pymunk.Body] = []
        self._shins: list[pymunk.Body] = []  # in the order of LEGS
        # per joint: (parent index, child index) into self._bodies
        self._pairs: list[tuple[int, int]] = []
        self._gains = [(j.kp, j.kd, j.max_torque) for j in self.joint_specs]
        self._lo = np.array([j.lo for j in self.joint_specs])
        self._hi = np.array([j.hi for j in self.joint_specs])
        self._steps = 0
        self._x0 = 0.0

    @property
    def time(self) -> float:
        """Simulated seconds since the reset."""
        return self._steps * self.control_dt

    # -- building -----------------------------------------------------------------------------
    def _build(self, angles: list[float], vx: float) -> None:
        """A new space with the character standing on the ground, joints at ``angles``
        (hip and knee of each leg, in the order of ``LEGS``)."""
        space = pymunk.Space()
        space.gravity = (0.0, -9.81)
        space.collision_slop = 0.0005
        space.iterations = 20
        ground = pymunk.Segment(space.static_body, (-20.0, -0.05), (180.0, -0.05), 0.05)
        ground.friction = 1.0
        space.add(ground)
        flt = pymunk.ShapeFilter(group=GROUP)

        # leg kinematics in the torso frame (torso level): the lowest foot decides the height
        l1, l2, r = self.thigh_length, self.shin_length, self.foot_radius
        feet_y = []
        for leg in range(len(LEGS)):
            q1, q2 = angles[2 * leg], angles[2 * leg + 1]
            feet_y.append(self.hip_y - l1 * math.cos(q1) - l2 * math.cos(q1 + q2))
        torso_y = r + 0.001 - min(feet_y)

        w, h = self.torso_size
        torso = pymunk.Body(self.torso_mass, pymunk.moment_for_box(self.torso_mass, (w, h)))
        torso.position = (0.0, torso_y)
        torso.velocity = (vx, 0.0)
        torso_shape = pymunk.Poly.create_box(torso, (w, h), 0.005)
        torso_shape.friction = 0.5
        torso_shape.filter = flt
        space.add(torso, torso_shape)
        bodies = [torso]
        pairs: list[tuple[int, int]] = []
        shins: list[pymunk.Body] = []
        for leg, (_, side) in enumerate(LEGS):
            q1, q2 = angles[2 * leg], angles[2 * leg + 1]
            hip = pymunk.Vec2d(side * self.hip_x, self.hip_y + torso_y)
            knee = hip + pymunk.Vec2d(l1 * math.sin(q1), -l1 * math.cos(q1))
            foot = knee + pymunk.Vec2d(l2 * math.sin(q1 + q2), -l2 * math.cos(q1 + q2))
            thigh = self._limb(space, flt, hip, knee, self.thigh_mass, q1, 0.025, vx)
            shin = self._limb(space, flt, knee, foot, self.shin_mass, q1 + q2, 0.02, vx)
            foot_shape = pymunk.Circle(shin, r, (0.0, -l2 / 2))
            foot_shape.friction = self.foot_friction
            foot_shape.filter = flt
            space.add(foot_shape)
            for parent, child, point, spec in (
                (torso, thigh, hip, self.joint_specs[2 * leg]),
                (thigh, shin, knee, self.joint_specs[2 * leg + 1]),
            ):
                space.add(pymunk.PivotJoint(parent, child, point))
                space.add(pymunk.RotaryLimitJoint(parent, child, spec.lo, spec.hi))
            bodies += [thigh, shin]
            pairs += [(0, len(bodies) - 2), (len(bodies) - 2, len(bodies) - 1)]
            shins.append(shin)
        self._space, self._torso, self._torso_shape = space, torso, torso_shape
        self._bodies, self._pairs, self._shins = bodies, pairs, shins

    @staticmethod
    def _limb(
        space: pymunk.Space,
        flt: pymunk.ShapeFilter,
        top: pymunk.Vec2d,
        bottom: pymunk.Vec2d,
        mass: float,
        angle: float,
        radius: float,
        vx: float,
    ) -> pymunk.Body:
        """A rod body from ``top`` to ``bottom``, its local y axis pointing up the rod."""
        length = abs(top - bottom)
        a, b = (0.0, length / 2), (0.0, -length / 2)
        body = pymunk.Body(mass, pymunk.moment_for_segment(mass, a, b, radius))
        body.position = (top + bottom) / 2
        body.angle = angle
        body.velocity = (vx, 0.0)
        shape = pymunk.Segment(body, a, b, radius)
        shape.friction = 0.5
        shape.filter = flt
        space.add(body, shape)
        return body

    # -- observations -----------------------------------------------------------------------
    def _foot_contacts(self) -> list[float]:
        """1 where a foot is on the ground (the ground is flat: a height test suffices)."""
        lim = self.foot_radius + 0.004
        tip = (0.0, -self.shin_length / 2)
        return [1.0 if shin.local_to_world(tip).y <= lim else 0.0 for shin in self._shins]

    def _obs(self) -> Obs:
        torso = self._torso
        assert torso is not None
        vals = [
            torso.position.y,
            torso.angle,
            torso.velocity.x,
            torso.velocity.y,
            torso.angular_velocity,
        ]
        bodies = self._bodies
        for p, c in self._pairs:
            bp, bc = bodies[p], bodies[c]
            vals.append(bc.angle - bp.angle)
            vals.append(bc.angular_velocity - bp.angular_velocity)
        vals += self._foot_contacts()
        phase = self.time * 2.0 * math.pi / self.gait_period
        vals += [math.sin(phase), math.cos(phase)]
        return np.array(vals, dtype=np.float32)

    def _info(self, obs: Obs) -> dict[str, Any]:
        assert self._torso is not None
        t = self.time
        speed = (self._torso.position.x - self._x0) / t if t > 0.0 else 0.0
        return {
            "task_metric": speed,
            "forward_speed": float(obs[2]),
            "reward_forward": float(obs[2]),
            "torso_x": self._torso.position.x,
        }

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        angles = [float(a + rng.uniform(-0.05, 0.05)) for _ in LEGS for a in self.stand_angles]
        self._build(angles, float(rng.uniform(-0.05, 0.05)))
        self._steps = 0
        assert self._torso is not None
        self._x0 = self._torso.position.x
        obs = self._obs()
        return obs, self._info(obs)

    def simulate(self, action: Action) -> None:
        assert self._space is not None and self._torso_shape is not None, "call reset() first"
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        targets = (self._lo + (a + 1.0) * 0.5 * (self._hi - self._lo)).tolist()
        space, bodies = self._space, self._bodies
        joints = [
            (p, c, target, kp, kd, tmax)
            for (p, c), target, (kp, kd, tmax) in zip(self._pairs, targets, self._gains)
        ]
        dt = self.control_dt / self._substeps
        for _ in range(self._substeps):
            # read each body once: pymunk's property access dominates the cost of a step
            angle = [b.angle for b in bodies]
            rate = [b.angular_velocity for b in bodies]
            torques = [0.0] * len(bodies)
            for p, c, target, kp, kd, tmax in joints:
                tau = kp * (target - angle[c] + angle[p]) - kd * (rate[c] - rate[p])
                tau = tmax if tau > tmax else -tmax if tau < -tmax else tau
                torques[c] += tau
                torques[p] -= tau
            for body, tau in zip(bodies, torques):
                _set_torque(body, tau)
            space.step(dt)

    def step(self, action: Action) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        self.simulate(action)
        self._steps += 1
        obs = self._obs()
        height, pitch = float(obs[0]), float(obs[1])
        terminated = (
            height < self.min_torso_height
            or abs(pitch) > self.max_abs_pitch
            or (self._torso_shape is not None and self._torso_shape.bb.bottom < 0.002)
        )
        info = self._info(obs)
        return obs, float(obs[2]), bool(terminated), False, info

    # -- rendering --------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        assert self._torso is not None
        width, height, scale = 320, 240, 200.0  # pixels per metre
        cx = self._torso.position.x
        ground_px = 200

        def px(x: float, y: float) -> tuple[float, float]:
            return (width / 2 + (x - cx) * scale, ground_px - y * scale)

        img = Image.new("RGB", (width, height), (200, 220, 240))
        draw = ImageDraw.Draw(img)
        draw.rectangle((0, ground_px, width, height), fill=(110, 150, 90))
        first = math.floor(cx - width / (2 * scale))
        for k in range(4 * first, 4 * (first + 3)):  # a tick every 0.25 m shows the motion
            x0, _ = px(k * 0.25, 0.0)
            tick = 10 if k % 4 == 0 else 5
            draw.line((x0, ground_px, x0, ground_px + tick), fill=(60, 90, 50))
        hw, hh = self.torso_size[0] / 2, self.torso_size[1] / 2
        torso_poly = [
            px(*self._torso.local_to_world(v)) for v in ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh))
        ]
        far = [i for i, (leg, _) in enumerate(LEGS) if leg.endswith("right")]
        near = [i for i in range(len(LEGS)) if i not in far]
        for i in far:
            self._draw_leg(draw, px, i, (95, 62, 40), scale)
        draw.polygon(torso_poly, fill=(180, 120, 70), outline=(80, 50, 30))
        for i in near:
            self._draw_leg(draw, px, i, (175, 120, 80), scale)
        nose = px(*self._torso.local_to_world((hw - 0.05, hh / 3)))
        draw.ellipse((nose[0] - 3, nose[1] - 3, nose[0] + 3, nose[1] + 3), fill=(20, 20, 20))
        return np.asarray(img, dtype=np.uint8)

    def _draw_leg(
        self,
        draw: Any,
        px: Callable[[float, float], tuple[float, float]],
        leg: int,
        colour: tuple[int, int, int],
        scale: float,
    ) -> None:
        thigh, shin = self._bodies[1 + 2 * leg], self._bodies[2 + 2 * leg]
        for body, half, width in (
            (thigh, self.thigh_length / 2, 9),
            (shin, self.shin_length / 2, 7),
        ):
            a, b = body.local_to_world((0.0, half)), body.local_to_world((0.0, -half))
            draw.line((*px(*a), *px(*b)), fill=colour, width=width)
        fx, fy = px(*shin.local_to_world((0.0, -self.shin_length / 2)))
        rr = self.foot_radius * scale
        draw.ellipse((fx - rr, fy - rr, fx + rr, fy + rr), fill=(50, 40, 30))
