"""``dpl_aug_env/GarmentPickPlace-v0``: take a garment out of a washing machine, put it in a basket.

Time bases (see :class:`GarmentPickPlaceConfig`): MuJoCo steps every ``physics_timestep``; the
joint servo receives a new setpoint every ``control_period`` (one *tick*); one :meth:`step` is
one ``policy_period`` (one waypoint of the 10 Hz imitation data).

Two ways to drive the robot:

* :meth:`GarmentPickPlaceEnv.step` takes absolute joint targets (8 arm joints + gripper
  opening) and reaches them by linear interpolation at the control period, the paper's
  baseline;
* the **tick API** (:meth:`GarmentPickPlaceEnv.tick`, :meth:`~GarmentPickPlaceEnv.measured_state`,
  :meth:`~GarmentPickPlaceEnv.finish_step`) lets a wrapper send its own setpoint
  (theta, theta_dot) every control period, which is how
  :class:`dpl_aug_env.wrappers.SpeedSmoothingWrapper` plays motions faster and smoother.
"""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from dpl_aug_env.envs import scene
from dpl_aug_env.robot import (
    ARM_JOINT_NAMES,
    GRIPPER_OPENING_RANGE,
    N_ARM_JOINTS,
    arm_limits,
)

OBS_MODES = ("pixels", "privileged", "state")
"""``pixels``: head-camera image + ``agent_pos``; ``privileged``: those plus the garment and
gripper state; ``state``: ``agent_pos`` and the privileged state, no image (fast, for RL)."""

FORK_AFTER_RENDERING = (
    "this process was forked from one that had already rendered with MuJoCo (EGL): a "
    "rendering context cannot be created in such a child (Mesa's EGL hangs). Start the worker "
    "processes with the 'spawn' context: gymnasium.vector.AsyncVectorEnv(env_fns, "
    "context='spawn'), or multiprocessing.get_context('spawn'); or render nothing in the "
    "parent before forking (obs_mode='state' renders nothing)"
)
_RENDERED_IN: int | None = None
"""Process id of the process that created this module's first renderer (None: none yet)."""

HOME_POSTURE = np.array([-0.4, 0.25, 0.0, 1.7, 0.0, -1.3, 0.0, 0.0])
"""Arm posture at the start and end of an episode [rad]: hand down, clear of the machine."""


def _is_real(value: object) -> bool:
    """Whether ``value`` is a real number (bools are not)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the shaped reward terms; every term is reported separately in ``info``.

    Attributes
    ----------
    reach : float
        Pinch point close to the garment: ``1 - tanh(d / reach_scale)``, d the distance from
        the pinch point to the nearest garment vertex [m].
    grasp : float
        Garment held between both finger pads (1 or 0).
    lift : float
        Fraction of the garment's vertices out of the drum, while held.
    place : float
        Garment centroid above the basket: ``1 - tanh(d_xy / place_scale)`` once it is out of
        the drum, d_xy the horizontal distance to the basket centre [m].
    success : float
        Bonus on the step the garment comes to rest in the basket.
    reach_scale : float
        Length scale of the reach term [m].
    place_scale : float
        Length scale of the place term [m].
    """

    reach: float = 0.1
    grasp: float = 0.25
    lift: float = 0.5
    place: float = 0.5
    success: float = 10.0
    reach_scale: float = 0.10
    place_scale: float = 0.20

    def __post_init__(self) -> None:
        for name in ("reach", "grasp", "lift", "place", "success"):
            value = getattr(self, name)
            if not (_is_real(value) and np.isfinite(value)):
                raise ValueError(f"reward weight {name} must be a finite number, got {value!r}")
        for name in ("reach_scale", "place_scale"):
            value = getattr(self, name)
            if not (_is_real(value) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive length [m], got {value!r}")


@dataclass(frozen=True)
class GarmentPickPlaceConfig:
    """Configuration of the garment pick-and-place task.

    Attributes
    ----------
    physics_timestep : float
        MuJoCo timestep [s]. The control period must be an integer multiple of it.
    control_period : float
        Period of the joint-servo setpoint, one tick [s] (200 Hz).
    policy_period : float
        Period of one :meth:`GarmentPickPlaceEnv.step`, one waypoint [s] (10 Hz).
    image_size : tuple of int
        Height and width of the head-camera image [px].
    render_size : tuple of int
        Height and width of ``render()`` frames from the scene camera [px].
    garment : scene.GarmentConfig
        The cloth.
    settle_time : float
        Simulated time the garment falls and settles in the drum at reset [s].
    spawn_offset : tuple of float
        Half range of the random offset of the garment along x and y at reset [m].
    spawn_fold_probability : float
        Probability that the garment starts folded over once.
    success_fraction : float
        Fraction of the garment's vertices that must lie inside the basket for success.
    rest_speed : float
        Largest vertex speed of a garment "at rest" [m/s].
    reward : RewardConfig
        Weights of the reward terms.
    noslip_only_in_grasp : bool
        Run MuJoCo's noslip iterations (``scene.xml``: 3) only on ticks that start with a finger
        pad touching the garment, where they stop the pinched cloth creeping out of the
        fingers; elsewhere they cost as much as the rest of the step and change little.
    sleep_at_rest : bool
        Let MuJoCo put bodies at rest to sleep (``mjENBL_SLEEP``; ``sleep_tolerance`` from
        ``scene.xml``): a garment lying still in the drum or the basket then costs almost
        nothing until something touches it.
    """

    physics_timestep: float = 0.0025
    control_period: float = 0.005
    policy_period: float = 0.1
    image_size: tuple[int, int] = (64, 64)
    render_size: tuple[int, int] = (480, 640)
    garment: scene.GarmentConfig = field(default_factory=scene.GarmentConfig)
    settle_time: float = 0.8
    spawn_offset: tuple[float, float] = (0.02, 0.02)
    spawn_fold_probability: float = 0.5
    success_fraction: float = 0.9
    rest_speed: float = 0.25
    reward: RewardConfig = field(default_factory=RewardConfig)
    noslip_only_in_grasp: bool = False
    sleep_at_rest: bool = False

    def __post_init__(self) -> None:
        for name in ("physics_timestep", "control_period", "policy_period", "rest_speed"):
            value = getattr(self, name)
            if not (_is_real(value) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (_is_real(self.settle_time) and np.isfinite(self.settle_time)):
            raise ValueError(
                f"settle_time must be a finite number of seconds, got {self.settle_time}"
            )
        if len(self.spawn_offset) != 2 or not all(
            _is_real(v) and np.isfinite(v) and v >= 0 for v in self.spawn_offset
        ):
            raise ValueError(
                f"spawn_offset must be two finite values >= 0 [m], got {self.spawn_offset}"
            )
        ratio = self.control_period / self.physics_timestep
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"control_period ({self.control_period} s) must be an integer multiple of "
                f"physics_timestep ({self.physics_timestep} s)"
            )
        ratio = self.policy_period / self.control_period
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"policy_period ({self.policy_period} s) must be an integer multiple of "
                f"control_period ({self.control_period} s)"
            )
        for name in ("image_size", "render_size"):
            size = getattr(self, name)
            if len(size) != 2 or not all(isinstance(v, int) and 8 <= v <= 1024 for v in size):
                raise ValueError(f"{name} must be (height, width) with 8..1024 px, got {size!r}")
        if not 0 < self.success_fraction <= 1:
            raise ValueError(f"success_fraction must be in (0, 1], got {self.success_fraction}")
        if not 0 <= self.spawn_fold_probability <= 1:
            raise ValueError(
                f"spawn_fold_probability must be in [0, 1], got {self.spawn_fold_probability}"
            )
        if self.settle_time < 0:
            raise ValueError(f"settle_time must be >= 0 s, got {self.settle_time}")

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return round(self.control_period / self.physics_timestep)

    @property
    def ticks_per_step(self) -> int:
        """Control ticks per policy step."""
        return round(self.policy_period / self.control_period)


class GarmentPickPlaceEnv(gym.Env):
    """A humanoid takes a garment out of a washing machine's drum and drops it in a basket.

    Registered as ``dpl_aug_env/GarmentPickPlace-v0``; ``dpl_aug_env/GarmentPickPlace-v1``
    (:class:`~dpl_aug_env.envs.garment_pick_place_v1.GarmentPickPlaceV1Env`) is this task with
    the garment, the basket, the drum and the light drawn per reset.

    Description
    -----------
    An upper body on a fixed pedestal with a head camera and a right arm of 8 revolute joints
    (shoulder pitch, shoulder roll, upper-arm yaw, elbow, forearm yaw, wrist pitch, wrist yaw,
    wrist roll) and a parallel gripper. A 9 x 9 ``flexcomp`` cloth (0.22 m square, 120 g) lies
    in a drum of 16 steel panels behind the washing machine's door; the arm must pinch it
    between its two finger pads (friction alone, no weld or adhesion), carry it out of the door
    and drop it in the basket beside the body. Each joint is servoed by MuJoCo position and
    velocity actuators on a setpoint (angle, speed) that changes every control tick.

    Time bases (:class:`GarmentPickPlaceConfig`): MuJoCo steps every 2.5 ms; the servo gets a
    new setpoint every 5 ms (200 Hz, one *tick*); one :meth:`step` is 100 ms (10 Hz, one
    waypoint). The tick API (:meth:`measured_state`, :meth:`tick`, :meth:`finish_step`) lets a
    smoother send its own setpoints; :meth:`step` is built on it.

    Action Space
    ------------
    ``Box(float32, (9,))``: absolute targets for the 8 arm joints [rad] (their ranges from
    :func:`dpl_aug_env.robot.arm_limits`) and the gripper opening [m, 0 to 0.12]. A step
    reaches the target by linear interpolation at the control period, with the segment's
    velocity as feed-forward. Out-of-range targets are clipped; NaN, inf or a wrong shape raise
    ``ValueError`` naming the joint.

    Observation Space
    -----------------
    ``Dict``, by ``obs_mode``:

    * ``"pixels"`` (default): ``pixels`` uint8 (H, W, 3), the head camera (64 x 64 by
      default); ``agent_pos`` float32 (9,), the 8 arm joint angles [rad] and the gripper
      opening [m];
    * ``"privileged"``: also ``garment_pos`` and ``gripper_pos``, float32 (3,), the garment's
      centroid and the pinch point [m], and ``arm_vel``, float32 (8,), the joint speeds
      [rad/s];
    * ``"state"``: the privileged entries without the image (fast, for RL).

    Rewards
    -------
    The sum of five shaped terms (weights and scales in :class:`RewardConfig`), each in
    ``info``: ``reward_reach`` (the pinch point near the garment), ``reward_grasp`` (held
    between both pads), ``reward_lift`` (the fraction of the garment out of the drum, while
    held), ``reward_place`` (the centroid above the basket once out of the drum) and
    ``reward_success`` (a bonus on the step of success). ``info`` also holds ``is_success``,
    ``is_grasped``, ``garment_out_of_drum``, ``garment_in_basket`` (fractions of vertices),
    ``task_time`` [s] (simulated since reset) and ``arm_washer_contacts`` (control ticks since
    reset that ended with the arm or the hand touching the washing machine).

    Starting State
    --------------
    The arm in its home posture, the gripper open; the garment spawned from the seed above the
    drum's floor with a random yaw, an offset of up to 2 cm along x and y and, with probability
    0.5, a fold, then settled for 0.8 s of simulated time (``task_time`` starts at 0 after it).

    Episode End
    -----------
    Terminated on success: at least 90 % of the garment's vertices inside the basket, the cloth
    at rest (every vertex slower than 0.25 m/s) and touching neither finger pad. Truncated by
    the registered ``max_episode_steps``: 400 steps (40 s) on v0.

    Arguments
    ---------
    ``gym.make("dpl_aug_env/GarmentPickPlace-v0", render_mode=None, obs_mode="pixels",
    image_size=None, garment_resolution=None, config=None)``:

    render_mode : {None, "rgb_array"}
        ``"rgb_array"``: :meth:`render` returns a 480 x 640 frame of the scene camera.
    obs_mode : {"pixels", "privileged", "state"}
        What the observation holds; see :data:`OBS_MODES`.
    image_size : int or tuple of int, optional
        Head-camera image size [px]; overrides ``config.image_size``.
    garment_resolution : int, optional
        Cloth vertices per side; overrides ``config.garment.resolution``.
    render_size : tuple of int, optional
        Height and width of ``render()`` frames [px]; overrides ``config.render_size`` (the
        physics settings of ``config``, or the env's own, stay).
    config : GarmentPickPlaceConfig, optional
        Everything else (time bases, garment, spawn, success, rewards, physics settings).

    Version History
    ---------------
    * v0: the first version, unchanged since it was registered, so that its published figures
      stay reproducible. One memorised trajectory solves it (a demonstration replayed open
      loop succeeds on 89 % of seeds 0-99), which is why v1 exists.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        obs_mode: str = "pixels",
        image_size: int | tuple[int, int] | None = None,
        garment_resolution: int | None = None,
        config: GarmentPickPlaceConfig | None = None,
        render_size: tuple[int, int] | None = None,
    ) -> None:
        config = config or GarmentPickPlaceConfig()
        if not isinstance(config, GarmentPickPlaceConfig):
            raise ValueError(
                f"config must be a GarmentPickPlaceConfig, got {type(config).__name__}"
            )
        if image_size is not None:
            if isinstance(image_size, numbers.Integral):
                size = (int(image_size), int(image_size))
            else:
                size = tuple(image_size)
            config = replace(config, image_size=size)
        if garment_resolution is not None:
            config = replace(config, garment=replace(config.garment, resolution=garment_resolution))
        if render_size is not None:
            config = replace(config, render_size=tuple(render_size))
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.obs_mode = obs_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / config.policy_period)}

        framebuffer = tuple(map(max, config.image_size, config.render_size))
        self.model = self._build_model(framebuffer)
        if config.sleep_at_rest:
            self.model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        self.data = mujoco.MjData(self.model)
        self._index_model()

        limits = arm_limits()
        self.arm_limits = limits
        self._action_low = np.append(limits.position_min, GRIPPER_OPENING_RANGE[0])
        self._action_high = np.append(limits.position_max, GRIPPER_OPENING_RANGE[1])
        self.action_space = spaces.Box(
            self._action_low.astype(np.float32),
            self._action_high.astype(np.float32),
            dtype=np.float32,
        )
        # Joint and finger limits are soft constraints: leave room for what contacts push through.
        margin = np.append(np.full(N_ARM_JOINTS, 0.5), 0.1)
        obs_spaces: dict[str, spaces.Space] = {}
        if obs_mode in ("pixels", "privileged"):
            obs_spaces["pixels"] = spaces.Box(0, 255, (*config.image_size, 3), dtype=np.uint8)
        obs_spaces["agent_pos"] = spaces.Box(
            (self._action_low - margin).astype(np.float32),
            (self._action_high + margin).astype(np.float32),
            dtype=np.float32,
        )
        if obs_mode in ("privileged", "state"):
            big = np.float32(10.0)
            obs_spaces["garment_pos"] = spaces.Box(-big, big, (3,), dtype=np.float32)
            obs_spaces["gripper_pos"] = spaces.Box(-big, big, (3,), dtype=np.float32)
            obs_spaces["arm_vel"] = spaces.Box(-100.0, 100.0, (N_ARM_JOINTS,), dtype=np.float32)
        self.observation_space = spaces.Dict(obs_spaces)

        self._camera_renderer: mujoco.Renderer | None = None
        self._scene_renderer: mujoco.Renderer | None = None
        self._camera_option = mujoco.MjvOption()
        self._camera_option.geomgroup[3] = 0
        self._camera_option.sitegroup[4] = 0
        self._setpoint_position = HOME_POSTURE.copy()
        self._setpoint_velocity = np.zeros(N_ARM_JOINTS)
        self._gripper_target = GRIPPER_OPENING_RANGE[1]

    # ------------------------------------------------------------------ model indices
    def _build_model(self, framebuffer: tuple[int, int]) -> mujoco.MjModel:
        """Compile the scene (a hook: variants of the task add their own geoms here)."""
        return scene.build_model(self.config.garment, self.config.physics_timestep, framebuffer)

    def _index_model(self) -> None:
        m = self.model

        def joint(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        def actuator(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        def geom(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)

        arm_joints = [joint(n) for n in ARM_JOINT_NAMES]
        self._arm_qpos = np.array([m.jnt_qposadr[j] for j in arm_joints])
        self._arm_dof = np.array([m.jnt_dofadr[j] for j in arm_joints])
        self._pos_actuators = np.array([actuator(f"{n}_p") for n in ARM_JOINT_NAMES])
        self._vel_actuators = np.array([actuator(f"{n}_v") for n in ARM_JOINT_NAMES])
        self._gripper_actuator = actuator("gripper")
        self._finger_qpos = np.array(
            [m.jnt_qposadr[joint("finger_left")], m.jnt_qposadr[joint("finger_right")]]
        )
        self._finger_dof = np.array(
            [m.jnt_dofadr[joint("finger_left")], m.jnt_dofadr[joint("finger_right")]]
        )
        self._pinch_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pinch")
        self._pad_geoms = (geom("r_finger_left_pad"), geom("r_finger_right_pad"))
        flex = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, "garment")
        start, count = m.flex_vertadr[flex], m.flex_vertnum[flex]
        self._garment_flex = flex
        self._garment_bodies = m.flex_vertbodyid[start : start + count].copy()
        self._garment_qpos = np.array(
            [m.jnt_qposadr[m.body_jntadr[b]] for b in self._garment_bodies]
        )
        self._garment_dof = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self._garment_bodies])
        self._garment_rest = m.body_pos[self._garment_bodies].copy()
        self._garment_qpos_index = (self._garment_qpos[:, None] + np.arange(3)).reshape(-1)
        self._garment_dof_index = (self._garment_dof[:, None] + np.arange(3)).reshape(-1)
        arm = self._subtree_geoms("r_shoulder_pitch_link")
        washer = self._subtree_geoms("washing_machine")
        # One extra row and column, False: a flex contact names geom -1.
        pairs = np.zeros((m.ngeom + 1, m.ngeom + 1), dtype=bool)
        pairs[np.ix_(arm, washer)] = True
        pairs[np.ix_(washer, arm)] = True
        self._arm_washer_pairs = pairs
        self._arm_washer_ticks = 0
        self._noslip_iterations = int(m.opt.noslip_iterations)
        self._noslip_only_in_grasp = self.config.noslip_only_in_grasp
        self._substeps = self.config.substeps
        n = self.config.ticks_per_step
        self._tick_fractions = np.arange(1, n + 1) / n  # tick k of a step is k / n of the way
        self._basket_centre = np.asarray(scene.BASKET_CENTRE, dtype=np.float64)
        self._basket_inner_half = np.asarray(scene.BASKET_INNER_HALF_SIZE, dtype=np.float64)

    def _subtree_geoms(self, body_name: str) -> np.ndarray:
        """Geom ids of a body and its descendants (empty if the model has no such body)."""
        return scene.subtree_geoms(self.model, body_name)

    @property
    def basket_centre(self) -> np.ndarray:
        """Centre of the basket's inner floor (3,) [m] (a copy; v1 moves it per reset)."""
        return self._basket_centre.copy()

    @property
    def basket_inner_half_size(self) -> np.ndarray:
        """Half extents of the basket's inner volume along x, y, z (3,) [m] (a copy)."""
        return self._basket_inner_half.copy()

    @property
    def arm_washer_contact_ticks(self) -> int:
        """Control ticks since reset that ended with the arm or hand touching the washer."""
        return self._arm_washer_ticks

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset the robot to the home posture and drop the garment into the drum.

        The garment's pose (offset, yaw, an optional fold) is drawn from the seeded
        ``np_random``, then it falls and settles for ``config.settle_time`` with the arm still.
        """
        super().reset(seed=seed)
        m, d = self.model, self.data
        self._vary_task()
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qpos] = HOME_POSTURE
        d.qpos[self._finger_qpos] = GRIPPER_OPENING_RANGE[1] / 2
        self._place_garment()
        self._arm_washer_ticks = 0
        self._setpoint_position = HOME_POSTURE.copy()
        self._setpoint_velocity[:] = 0.0
        self._gripper_target = GRIPPER_OPENING_RANGE[1]
        self._apply_setpoint()
        if self.config.noslip_only_in_grasp:
            m.opt.noslip_iterations = 0  # nothing is held while the garment settles
        mujoco.mj_forward(m, d)
        for _ in range(round(self.config.settle_time / self.config.physics_timestep)):
            mujoco.mj_step(m, d)
        d.time = 0.0
        return self._observation(), self._info(self._reward_terms())

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Move to the target over one policy period by linear interpolation at the control period.

        Parameters
        ----------
        action : numpy.ndarray
            Shape (9,): 8 arm joint targets [rad] and the gripper opening [m]; clipped to range.
        """
        target = self.validate_action(action)
        arm_target = target[:N_ARM_JOINTS]
        start = self._setpoint_position.copy()
        limits = self.arm_limits
        # The setpoints tick() would be sent one by one (the action is checked and finite, so
        # tick's checks are skipped), all ticks at once.
        positions = start + (arm_target - start) * self._tick_fractions[:, None]
        np.clip(positions, limits.position_min, limits.position_max, out=positions)
        velocity = (arm_target - start) / self.config.policy_period
        np.clip(velocity, -limits.velocity_max, limits.velocity_max, out=self._setpoint_velocity)
        self._gripper_target = float(target[N_ARM_JOINTS])  # in range: validate_action clipped it
        for position in positions:
            self._setpoint_position[:] = position
            self._advance()
        return self.finish_step()

    def render(self) -> np.ndarray | None:
        """Return an RGB frame of the scene camera (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._scene_renderer is None:
            self._scene_renderer = self._make_renderer(*self.config.render_size)
        self._scene_renderer.update_scene(self.data, camera="scene_camera")
        return self._scene_renderer.render()

    def close(self) -> None:
        """Release the renderers."""
        for renderer in (self._camera_renderer, self._scene_renderer):
            if renderer is not None:
                renderer.close()
        self._camera_renderer = None
        self._scene_renderer = None

    # ------------------------------------------------------------------ tick API
    def validate_action(self, action: np.ndarray) -> np.ndarray:
        """Check an action's shape and values and clip it to the joint and gripper ranges.

        Returns
        -------
        numpy.ndarray
            Float64 copy of shape (9,).

        Raises
        ------
        ValueError
            Wrong shape, complex values, or NaN/inf entries (named by index and joint).
        """
        if np.iscomplexobj(action):
            raise ValueError(
                f"action must be real: joint targets [rad] and the gripper opening [m]; got "
                f"dtype {np.asarray(action).dtype}"
            )
        target = np.asarray(action, dtype=np.float64)
        if target.shape != (N_ARM_JOINTS + 1,):
            raise ValueError(
                f"action must have shape ({N_ARM_JOINTS + 1},): 8 arm joint targets [rad] and "
                f"the gripper opening [m]; got shape {target.shape}"
            )
        bad = ~np.isfinite(target)
        if bad.any():
            names = [*ARM_JOINT_NAMES, "gripper"]
            raise ValueError(
                "action has non-finite entries: "
                + ", ".join(f"{names[i]}={target[i]}" for i in np.flatnonzero(bad))
            )
        return np.clip(target, self._action_low, self._action_high)

    def tick(
        self,
        position: np.ndarray,
        velocity: np.ndarray | None = None,
        gripper: float | None = None,
    ) -> None:
        """Send one setpoint to the joint servo and advance one control period.

        Parameters
        ----------
        position : numpy.ndarray
            Arm joint setpoint theta* (8,) [rad]; clipped to the joint ranges.
        velocity : numpy.ndarray, optional
            Velocity feed-forward theta_dot* (8,) [rad/s]; clipped to the velocity limits.
            Zero when omitted.
        gripper : float, optional
            Gripper opening target [m]; unchanged when omitted.

        Raises
        ------
        ValueError
            A setpoint of the wrong shape, with NaN/inf entries or complex values, or a
            non-finite gripper target.

        Notes
        -----
        The servo is MuJoCo's: per joint, ``kp (theta* - theta) + kv (theta_dot* - theta_dot)``
        plus gravity compensation, clamped to the torque limit, evaluated every physics step.
        """
        self._check_setpoint(position, "position")
        if velocity is not None:
            self._check_setpoint(velocity, "velocity")
        np.clip(
            position,
            self.arm_limits.position_min,
            self.arm_limits.position_max,
            out=self._setpoint_position,
        )
        if velocity is None:
            self._setpoint_velocity[:] = 0.0
        else:
            np.clip(
                velocity,
                -self.arm_limits.velocity_max,
                self.arm_limits.velocity_max,
                out=self._setpoint_velocity,
            )
        if gripper is not None:
            opening = float(gripper)
            if not math.isfinite(opening):
                raise ValueError(f"gripper target must be a finite number [m], got {gripper!r}")
            self._gripper_target = min(
                max(opening, GRIPPER_OPENING_RANGE[0]), GRIPPER_OPENING_RANGE[1]
            )
        self._advance()

    def _advance(self) -> None:
        """Send the setpoint held and simulate one control period (one tick).

        Chooses the noslip iterations for the tick (v1: only with a finger pad on the garment),
        runs ``substeps`` physics steps and counts a tick that ends with the arm on the washer.
        """
        self._apply_setpoint()
        model, data = self.model, self.data
        if self._noslip_only_in_grasp:
            model.opt.noslip_iterations = self._noslip_for_tick()
        mujoco.mj_step(model, data, self._substeps)
        ncon = data.ncon
        if ncon and self._arm_washer_pairs[tuple(data.contact.geom[:ncon].T)].any():
            self._arm_washer_ticks += 1

    def _noslip_for_tick(self) -> int:
        """Return the noslip iterations of the tick about to run, from the contacts now.

        With ``config.noslip_only_in_grasp`` (v1): the model's iterations if a finger pad
        touches the garment, else 0; otherwise the model's setting.
        """
        if not self._noslip_only_in_grasp:
            return int(self.model.opt.noslip_iterations)
        left, right = self.garment_contacts()
        return self._noslip_iterations if left or right else 0

    @staticmethod
    def _check_setpoint(value: np.ndarray, name: str) -> None:
        array = np.asarray(value)
        if np.iscomplexobj(array):
            raise ValueError(f"{name} setpoint must be real, got dtype {array.dtype}")
        if array.shape != (N_ARM_JOINTS,):
            raise ValueError(
                f"{name} setpoint must have shape ({N_ARM_JOINTS},), got {array.shape}"
            )
        if not np.isfinite(array).all():
            raise ValueError(f"{name} setpoint has non-finite entries: {array}")

    def measured_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the measured arm joint angles (8,) [rad] and speeds (8,) [rad/s] (copies)."""
        return self.data.qpos[self._arm_qpos].copy(), self.data.qvel[self._arm_dof].copy()

    @property
    def setpoint(self) -> tuple[np.ndarray, np.ndarray]:
        """The arm setpoint last sent to the servo: angles (8,) [rad] and speeds (8,) [rad/s]."""
        return self._setpoint_position.copy(), self._setpoint_velocity.copy()

    @property
    def gripper_opening(self) -> float:
        """Measured distance between the finger pads [m]."""
        return float(self.data.qpos[self._finger_qpos].sum())

    @property
    def gripper_target(self) -> float:
        """Gripper opening target last sent [m]."""
        return self._gripper_target

    @property
    def sim_time(self) -> float:
        """Simulated time since reset [s]."""
        return float(self.data.time)

    def observe(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Return the observation and info of this instant without closing a step.

        What :meth:`finish_step` would return here, less the reward and the episode's end:
        for recording at instants that are not a step's end (see
        :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`'s ``capture_period``).
        """
        return self._observation(), self._info(self._reward_terms())

    def finish_step(self) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Observe, compute the reward and close a step driven through :meth:`tick`.

        Returns
        -------
        tuple
            ``(observation, reward, terminated, truncated, info)`` as from :meth:`step`;
            ``truncated`` is always False here (the TimeLimit wrapper truncates).
        """
        terms = self._reward_terms()
        reward = float(sum(terms[k] for k in terms if k.startswith("reward_")))
        terminated = bool(terms["is_success"])
        return self._observation(), reward, terminated, False, self._info(terms)

    # ------------------------------------------------------------------ internals
    def _make_renderer(self, height: int, width: int) -> mujoco.Renderer:
        global _RENDERED_IN
        if _RENDERED_IN is not None and _RENDERED_IN != os.getpid():
            raise RuntimeError(FORK_AFTER_RENDERING)
        try:
            renderer = mujoco.Renderer(self.model, height, width)
            _RENDERED_IN = os.getpid()
            return renderer
        except mujoco.FatalError as error:
            raise RuntimeError(
                f"MuJoCo could not create an OpenGL context ({error}). Headless rendering needs "
                "MUJOCO_GL=egl set before mujoco is first imported (importing dpl_aug_env first "
                "sets it) and Mesa's EGL installed; obs_mode='state' needs no rendering."
            ) from error

    def _apply_setpoint(self) -> None:
        ctrl = self.data.ctrl
        ctrl[self._pos_actuators] = self._setpoint_position
        ctrl[self._vel_actuators] = self._setpoint_velocity
        ctrl[self._gripper_actuator] = 0.5 * self._gripper_target

    def _vary_task(self) -> None:
        """Change the task per reset before the scene is reset (a hook: v0 changes nothing)."""

    def _place_garment(self) -> None:
        """Put the flat garment at a random offset, yaw and fold above the drum floor."""
        rng = self.np_random
        rest = self._garment_rest
        centre = rest.mean(axis=0)
        local = rest - centre
        if rng.random() < self.config.spawn_fold_probability:
            # Fold the smaller side over, so the folded garment stays where it was spawned.
            fold_line = rng.uniform(-0.3, 0.3) * self.config.garment.size
            over = local[:, 0] > fold_line if fold_line > 0 else local[:, 0] < fold_line
            local[over, 0] = 2 * fold_line - local[over, 0]
            local[over, 2] += 2.5 * self.config.garment.radius
        yaw = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        offset = np.array(
            [
                rng.uniform(-1, 1) * self.config.spawn_offset[0],
                rng.uniform(-1, 1) * self.config.spawn_offset[1],
                0.0,
            ]
        )
        bumps = 0.01 * rng.standard_normal(2)
        local[:, 2] += bumps[0] * np.sin(7 * local[:, 0]) + bumps[1] * np.sin(9 * local[:, 1])
        world = local @ rotation.T + centre + offset
        self.data.qpos[self._garment_qpos_index] = (world - rest).reshape(-1)

    def garment_vertices(self) -> np.ndarray:
        """Positions of the garment's vertices, shape (n, 3) [m] (a copy)."""
        return self.data.xpos[self._garment_bodies].copy()

    @property
    def finger_pad_geoms(self) -> tuple[int, int]:
        """Geom ids of the left and right finger pads (boxes, each tip at local z = -size[2])."""
        return int(self._pad_geoms[0]), int(self._pad_geoms[1])

    def gripper_position(self) -> np.ndarray:
        """Position of the pinch point between the finger pads (3,) [m] (a copy)."""
        return self.data.site_xpos[self._pinch_site].copy()

    def garment_contacts(self) -> tuple[bool, bool]:
        """Whether the left and right finger pads touch the garment."""
        d = self.data
        if d.ncon == 0:
            return False, False
        contacts = d.contact
        flex = contacts.flex
        geom = contacts.geom
        on_garment = (flex == self._garment_flex).any(axis=1)
        touching = geom[on_garment]
        pad_left, pad_right = self._pad_geoms
        return bool((touching == pad_left).any()), bool((touching == pad_right).any())

    def garment_hold_heights(self) -> tuple[np.ndarray, np.ndarray]:
        """Heights of the garment's contacts on the left and right finger pads above their tips.

        Returns
        -------
        tuple of numpy.ndarray
            For the left and the right pad, the height [m] of each of its contacts with the
            garment above the pad's lower end (its tip), along the finger; shape (k,), k >= 0
            contacts per pad. A contact below the tip (negative height) is cloth bulging under
            it: the hold that lets go first.
        """
        d = self.data
        n = d.ncon
        if n == 0:
            return np.empty(0), np.empty(0)
        contacts = d.contact
        on_garment = (contacts.flex[:n] == self._garment_flex).any(axis=1)
        geoms = contacts.geom[:n]
        heights = []
        for pad in self._pad_geoms:
            on_pad = on_garment & (geoms == pad).any(axis=1)
            if not on_pad.any():
                heights.append(np.empty(0))
                continue
            rotation = d.geom_xmat[pad].reshape(3, 3)
            local = (contacts.pos[:n][on_pad] - d.geom_xpos[pad]) @ rotation
            heights.append(local[:, 2] + self.model.geom_size[pad, 2])
        return heights[0], heights[1]

    def _reward_terms(self) -> dict[str, Any]:
        cfg = self.config.reward
        vertices = self.data.xpos[self._garment_bodies]
        pinch = self.data.site_xpos[self._pinch_site]
        nearest = float(np.min(np.linalg.norm(vertices - pinch, axis=1)))
        left, right = self.garment_contacts()
        grasped = left and right
        out_of_drum = float(np.mean(vertices[:, 0] < scene.DRUM_X_RANGE[0] - 0.02))
        centroid = vertices.mean(axis=0)
        basket = self._basket_centre
        half = self._basket_inner_half
        relative = vertices - basket
        inside = (
            (np.abs(relative[:, 0]) < half[0])
            & (np.abs(relative[:, 1]) < half[1])
            & (relative[:, 2] > -0.01)
            & (relative[:, 2] < 2 * half[2])
        )
        speed = float(
            np.max(np.linalg.norm(self.data.qvel[self._garment_dof_index].reshape(-1, 3), axis=1))
        )
        success = bool(
            np.mean(inside) >= self.config.success_fraction
            and not (left or right)
            and speed < self.config.rest_speed
        )
        horizontal = float(np.linalg.norm(centroid[:2] - basket[:2]))
        return {
            "reward_reach": cfg.reach * (1.0 - np.tanh(nearest / cfg.reach_scale)),
            "reward_grasp": cfg.grasp * float(grasped),
            "reward_lift": cfg.lift * out_of_drum * float(grasped),
            "reward_place": cfg.place * out_of_drum * (1.0 - np.tanh(horizontal / cfg.place_scale)),
            "reward_success": cfg.success * float(success),
            "is_success": success,
            "is_grasped": grasped,
            "garment_out_of_drum": out_of_drum,
            "garment_in_basket": float(np.mean(inside)),
        }

    def _info(self, terms: dict[str, Any]) -> dict[str, Any]:
        info = dict(terms)
        info["task_time"] = self.sim_time
        info["arm_washer_contacts"] = self._arm_washer_ticks
        return info

    def _observation(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.obs_mode in ("pixels", "privileged"):
            if self._camera_renderer is None:
                self._camera_renderer = self._make_renderer(*self.config.image_size)
            self._camera_renderer.update_scene(
                self.data, camera="head_camera", scene_option=self._camera_option
            )
            obs["pixels"] = self._camera_renderer.render()
        agent = np.empty(N_ARM_JOINTS + 1, dtype=np.float32)
        agent[:N_ARM_JOINTS] = self.data.qpos[self._arm_qpos]
        agent[N_ARM_JOINTS] = self.gripper_opening
        obs["agent_pos"] = agent
        if self.obs_mode in ("privileged", "state"):
            obs["garment_pos"] = (
                self.data.xpos[self._garment_bodies].mean(axis=0).astype(np.float32)
            )
            obs["gripper_pos"] = self.data.site_xpos[self._pinch_site].astype(np.float32)
            obs["arm_vel"] = self.data.qvel[self._arm_dof].astype(np.float32)
        return obs
