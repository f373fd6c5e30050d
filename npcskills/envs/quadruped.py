"""The quadruped: a MuJoCo 12-DOF four-legged robot in the spirit of Solo12.

Its sections (description, spaces, reward, start, end, arguments, version history) are in
:class:`QuadrupedEnv`'s docstring, in the layout of Gymnasium's own MuJoCo environments.
"""

from __future__ import annotations

import importlib.resources
import math
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from npcskills.envs.base import Action, CharacterEnv, Obs

LEGS: tuple[str, ...] = ("fl", "fr", "hl", "hr")
JOINTS: tuple[str, ...] = ("haa", "hfe", "kfe")
_JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINTS)

NOMINAL_POSE: NDArray[np.float64] = np.tile(np.array([0.0, 0.8, -1.6]), 4)
"""Standing joint angles (rad), in action order; action 0 targets this pose."""
ACTION_SCALE: NDArray[np.float64] = np.tile(np.array([0.5, 1.2, 1.2]), 4)
"""Joint target offset (rad) for action +-1."""

FALL_HEIGHT = 0.12
"""Base height (m) below which the robot counts as fallen (standing is about 0.24)."""
_MIN_UPRIGHT = math.cos(math.radians(60.0))
"""Fallen when the torso's up axis makes more than 60 degrees with the vertical."""

_LOW = np.full(12, -1.0, dtype=np.float32)
_HIGH = np.full(12, 1.0, dtype=np.float32)


class QuadrupedEnv(CharacterEnv):
    """Solo12-like quadruped; reward and task metric: forward speed (m/s).

    ## Description

    Model ``npcskills/assets/quadruped.xml``: a capsule torso (1.4 kg) on a free joint and
    four legs, FL, FR, HL, HR (front/hind, left/right), each with hip abduction (``haa``),
    hip flexion (``hfe``) and knee (``kfe``) hinges driven by position actuators (kp 20 N
    m/rad, kv 0.5 N m s/rad, torque limit 4 N m). Only feet and torso touch the floor.
    Physics runs at 4 ms, five substeps per 20 ms control step (50 Hz). ``simulate`` is the
    physics alone (what the throughput benchmark times); ``step`` adds a cheap observation
    and info (what that costs: docs/results/2026-12-14-engine-side-timings.md).

    ## Action Space

    ``Box(-1, 1, (12,), float32)``, in ``action_names`` order ``fl_haa, fl_hfe, fl_kfe,
    fr_haa, ..., hr_kfe`` (legs fl, fr, hl, hr). Each is clipped to [-1, 1] and sets its
    joint's target ``nominal + action * action_scale`` (rad), around the standing pose:

    | joint | nominal (rad) | action_scale (rad) |
    |---|---|---|
    | ``haa`` | 0.0 | 0.5 |
    | ``hfe`` | 0.8 | 1.2 |
    | ``kfe`` | -1.6 | 1.2 |

    ## Observation Space

    ``Box(-inf, inf, (48,), float32)``, in ``observation_names`` order:

    | index | name | meaning | unit |
    |---|---|---|---|
    | 0 | ``base_height`` | torso height above the floor | m |
    | 1 | ``base_vx`` | torso velocity, forward in the heading frame | m/s |
    | 2 | ``base_vy`` | torso velocity, sideways in the heading frame | m/s |
    | 3 | ``base_vz`` | torso vertical velocity | m/s |
    | 4-6 | ``roll_rate``, ``pitch_rate``, ``yaw_rate`` | torso frame | rad/s |
    | 7-9 | ``gravity_x``, ``gravity_y``, ``gravity_z`` | unit gravity, torso frame | 1 |
    | 10-21 | ``<leg>_<joint>_pos`` | joint angles, in action order | rad |
    | 22-33 | ``<leg>_<joint>_vel`` | joint velocities | rad/s |
    | 34-45 | ``<leg>_<joint>_act`` | the previous step's action (clipped; 0 after a reset) | 1 |
    | 46 | ``phase_sin`` | sin(2 pi time / ``gait_period``), a gait clock | 1 |
    | 47 | ``phase_cos`` | cos of the same | 1 |

    The heading frame is the world frame turned by the torso's yaw, so ``base_vx`` is forward
    speed whatever the heading. The gravity vector is (0, 0, -1) when the torso is level.

    ## Rewards

    The reward of a step is ``base_vx`` (m/s; also ``info["reward_forward"]`` and
    ``info["forward_speed"]``). The task metric is ``forward_speed``:
    ``info["task_metric"]`` is the torso's world x displacement since the reset over the
    elapsed time (m/s), the mean forward speed so far.

    ## Starting State

    The torso level at 0.25 m (feet just above the floor), at rest; the joints at the
    standing pose plus noise uniform in [-``reset_noise``, ``reset_noise``] rad, their
    velocities uniform in the same range in rad/s (``self.np_random``); the actuators'
    targets at the standing pose.

    ## Episode End

    - Termination (a fall): ``base_height`` below ``FALL_HEIGHT`` (0.12 m; standing is
      about 0.24 m) or the torso's up axis more than 60 degrees from the vertical.
    - Truncation: after 500 steps (10 s), by Gymnasium's ``TimeLimit`` wrapper
      (``max_episode_steps`` of the registered id, ``npcskills.envs``).

    ## Arguments

    ``gymnasium.make("npcskills/Quadruped-v0", **kwargs)`` (after ``import npcskills.envs``):

    | argument | default | meaning |
    |---|---|---|
    | ``render_mode`` | ``None`` | ``"rgb_array"``: 320 x 240 px, the ``track`` camera |
    | ``gait_period`` | ``0.4`` | seconds per cycle of the phase clock |
    | ``reset_noise`` | ``0.05`` | half-width of the reset's noise (rad, rad/s) |

    Frames are drawn with shadows and reflections off. The phase clock is in the
    observation only: the physics does not read it.

    ## Version History

    - v0: the first version (commit bd6c260, 2026-12-14); unchanged since apart from class
      attributes that name its style and speed features (6a48066, 2026-12-14).
    """

    name: ClassVar[str] = "quadruped"
    observation_names: ClassVar[tuple[str, ...]] = (
        "base_height",
        "base_vx",
        "base_vy",
        "base_vz",
        "roll_rate",
        "pitch_rate",
        "yaw_rate",
        "gravity_x",
        "gravity_y",
        "gravity_z",
        *(f"{j}_pos" for j in _JOINT_NAMES),
        *(f"{j}_vel" for j in _JOINT_NAMES),
        *(f"{j}_act" for j in _JOINT_NAMES),
        "phase_sin",
        "phase_cos",
    )
    action_names: ClassVar[tuple[str, ...]] = _JOINT_NAMES
    control_dt: ClassVar[float] = 0.02
    task_metric_name: ClassVar[str] = "forward_speed"
    style_features: ClassVar[tuple[str, ...]] = ("base_height", "gravity_x")
    speed_feature: ClassVar[str | None] = "base_vx"

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}

    render_width: ClassVar[int] = 320
    render_height: ClassVar[int] = 240

    nominal_pose: ClassVar[NDArray[np.float64]] = NOMINAL_POSE
    action_scale: ClassVar[NDArray[np.float64]] = ACTION_SCALE

    def __init__(
        self,
        render_mode: str | None = None,
        gait_period: float = 0.4,
        reset_noise: float = 0.05,
    ) -> None:
        """``gait_period``: seconds per cycle of the phase clock; ``reset_noise``: half-width
        (rad, and rad/s for velocities) of the uniform perturbation of the reset pose."""
        super().__init__(render_mode=render_mode)
        if gait_period <= 0.0:
            raise ValueError("gait_period must be positive")
        self.gait_period = float(gait_period)
        self.reset_noise = float(reset_noise)

        xml = importlib.resources.files("npcskills.assets") / "quadruped.xml"
        self.model = mujoco.MjModel.from_xml_string(xml.read_text())
        self.data = mujoco.MjData(self.model)
        self.n_substeps = max(1, round(self.control_dt / self.model.opt.timestep))

        # Every joint is one qpos and one qvel; check the model matches the names.
        for i, jname in enumerate(_JOINT_NAMES):
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, jname)
            aid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, jname)
            if self.model.jnt_qposadr[jid] != 7 + i or self.model.jnt_dofadr[jid] != 6 + i:
                raise RuntimeError(f"joint {jname} is not at the expected qpos/qvel address")
            if aid != i:
                raise RuntimeError(f"actuator {jname} is not actuator {i}")
        self._init_qpos = self.model.qpos0.copy()
        self._init_qpos[2] = 0.25  # feet just above the floor in the standing pose
        self._init_qpos[7:] = NOMINAL_POSE

        # Views into MuJoCo's state (no copies) and preallocated work arrays.
        self._qpos: NDArray[np.float64] = self.data.qpos
        self._qvel: NDArray[np.float64] = self.data.qvel
        self._ctrl: NDArray[np.float64] = self.data.ctrl
        self._action: NDArray[np.floating[Any]] = np.zeros(12, dtype=np.float32)
        self._phase_rate = 2.0 * math.pi / self.gait_period
        self._x0 = 0.0
        self._t0 = 0.0
        self._renderer: mujoco.Renderer | None = None

    # -- state read by controllers -----------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated seconds since reset."""
        return float(self.data.time) - self._t0

    @property
    def phase(self) -> float:
        """The gait clock's angle (rad, unwrapped)."""
        return self.time * self._phase_rate

    # -- gymnasium API ------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        rng = self.np_random
        noise = self.reset_noise
        qpos = self._init_qpos.copy()
        qpos[7:] += rng.uniform(-noise, noise, 12)
        qvel = np.zeros(self.model.nv)
        qvel[6:] = rng.uniform(-noise, noise, 12)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.data.ctrl[:] = NOMINAL_POSE
        mujoco.mj_forward(self.model, self.data)
        self._action = np.zeros(12, dtype=np.float32)
        self._x0 = float(self.data.qpos[0])
        self._t0 = float(self.data.time)
        obs, _ = self._observe()
        return obs, {"task_metric": 0.0, "forward_speed": float(obs[1])}

    def simulate(self, action: Action) -> None:
        # minimum/maximum with array bounds rather than np.clip, whose Python wrapper costs
        # a few microseconds (a step's Python overhead is meant to stay small next to physics)
        act = np.minimum(np.maximum(action, _LOW), _HIGH)
        self._action = act
        np.multiply(act, ACTION_SCALE, out=self._ctrl)
        self._ctrl += NOMINAL_POSE
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)

    def step(self, action: Action) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        self.simulate(action)
        obs, upright = self._observe()
        vx = float(obs[1])
        qpos = self._qpos
        terminated = bool(qpos[2] < FALL_HEIGHT or upright < _MIN_UPRIGHT)
        info = {
            "task_metric": float(qpos[0] - self._x0) / (self.data.time - self._t0),
            "forward_speed": vx,
            "reward_forward": vx,
        }
        return obs, vx, terminated, False, info

    def _observe(self) -> tuple[Obs, float]:
        """The observation (a new array) and the torso's up-axis z (1 when level).

        Uses qpos/qvel directly: after ``mj_step`` the derived quantities (xmat, sensors)
        describe the state before the last substep. Scalar maths on Python floats and one
        array construction is the cheapest way to build it (a few microseconds).
        """
        q = self._qpos.tolist()
        v = self._qvel.tolist()
        qw, qx, qy, qz = q[3], q[4], q[5], q[6]
        # Third row of the torso rotation matrix = world z axis in the torso frame.
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = v[0], v[1]
        phase = (self.data.time - self._t0) * self._phase_rate
        obs = np.fromiter(
            (
                q[2],
                c * vx + s * vy,
                c * vy - s * vx,
                *v[2:6],
                -r20,
                -r21,
                -r22,
                *q[7:19],
                *v[6:18],
                *self._action.tolist(),
                math.sin(phase),
                math.cos(phase),
            ),
            dtype=np.float32,
        )
        return obs, r22

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(
                self.model, height=self.render_height, width=self.render_width
            )
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._renderer.update_scene(self.data, camera="track")
        frame: NDArray[np.uint8] = self._renderer.render()
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
