"""``dpl_aug_env/GarmentReachGrasp-v0``: reach a garment hanging on a rail and pinch it.

An easier variant of :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv` for reinforcement learning on a
CPU budget. The robot, its servo, the time bases, the action (absolute joint targets) and the tick
API are the main env's, so :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` wraps it as it is.
What changes:

* the garment is a coarser cloth (5 x 5 vertices instead of 9 x 9) draped over a horizontal rail
  (a towel rail) in front of the washing machine, instead of lying crumpled in the drum: far fewer
  contacts, so a step costs about a quarter of the main env's;
* the rail's position is drawn at every reset (``rail_offset``), and the garment's position along
  it (``spawn_offset``);
* the goal is a *pinch*: both finger pads on the garment while the gripper is closed on it
  (opening below ``pinch_opening``). Lifting the garment off the rail is not required in v0;
* the reward is dense and negative until success (so ending the episode early pays), and the
  episode terminates on success; the registration truncates it after 50 steps (5 s).

The default observation mode is ``state``: no camera, the 9 joint/gripper values, the joint
speeds, the garment's centroid and the pinch point. With ``obs_mode="pixels"`` the head camera
renders as in the main env.

For RL use the registered id, which adds :class:`CartesianDeltaAction` (a 4-D action in
[-1, 1]: pinch-point displacement and gripper opening) around this env, optionally with the
MPC smoother in between; see :func:`make_reach_grasp_env`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from dpl_aug_env.envs import scene
from dpl_aug_env.envs.garment_pick_place import (
    HOME_POSTURE,
    GarmentPickPlaceConfig,
    GarmentPickPlaceEnv,
    _is_real,
)
from dpl_aug_env.envs.kinematics import ArmIK
from dpl_aug_env.robot import GRIPPER_OPENING_RANGE, N_ARM_JOINTS

VERSION = 0
"""Version of the task; bump it (and the registered id) whenever its dynamics or reward change."""

FINGERS_DOWN = np.array([0.0, 0.0, 1.0])
"""World direction of the pinch site's z axis with the fingers pointing down (the site's z axis
points from the fingertips back to the hand)."""


@dataclass(frozen=True)
class ReachGraspReward:
    """Weights of the reward terms of the reach-and-grasp task (per 100 ms step).

    Every term is reported in ``info`` under ``reward_<name>``; the step reward is their sum.

    Attributes
    ----------
    reach : float
        Weight of the distance penalty ``-reach * d / reach_scale``, d the distance from the
        pinch point to the grasp point (the rail's top edge at the garment's centroid, lowered
        by ``RailConfig.grasp_depth``) [m]. Always <= 0, so that dawdling costs.
    reach_scale : float
        Length that costs ``reach`` per step [m].
    touch : float
        Bonus per finger pad touching the garment (0, 1 or 2 pads) [-]; small against the
        success bonus, so that touching without pinching does not pay more than succeeding.
    success : float
        Bonus on the step the pinch succeeds (the episode then terminates) [-].
    """

    reach: float = 1.0
    reach_scale: float = 0.1
    touch: float = 0.25
    success: float = 25.0

    def __post_init__(self) -> None:
        for name in ("reach", "touch", "success"):
            value = getattr(self, name)
            if not (_is_real(value) and np.isfinite(value) and value >= 0):
                raise ValueError(
                    f"reward weight {name} must be a finite number >= 0, got {value!r}"
                )
        if not (
            _is_real(self.reach_scale) and np.isfinite(self.reach_scale) and self.reach_scale > 0
        ):
            raise ValueError(f"reach_scale must be a positive length [m], got {self.reach_scale!r}")


@dataclass(frozen=True)
class RailConfig:
    """The horizontal rail (a box along x) that the garment hangs on.

    Attributes
    ----------
    centre : tuple of float
        Nominal centre of the rail's top face [m].
    half_length : float
        Half length along x [m].
    half_width : float
        Half width along y [m]; the closed fingers stop on the garment around it.
    half_height : float
        Half height along z [m].
    offset : tuple of float
        Half range of the uniform random offset of the rail along y and z at reset [m].
    friction : float
        Sliding friction coefficient of the rail [-].
    grasp_depth : float
        How far below the rail's top the pinch point goes to pinch [m].
    """

    centre: tuple[float, float, float] = (0.27, -0.14, 0.47)
    half_length: float = 0.10
    half_width: float = 0.015
    half_height: float = 0.01
    offset: tuple[float, float] = (0.04, 0.03)
    friction: float = 0.6
    grasp_depth: float = 0.03

    def geom(self) -> dict[str, str]:
        """MJCF attributes of the rail's geom (static world geom, nominal position)."""
        x, y, z = self.centre
        return {
            "name": "rail",
            "class": "world",
            "type": "box",
            "pos": f"{x:.4f} {y:.4f} {z - self.half_height:.4f}",
            "size": f"{self.half_length} {self.half_width} {self.half_height}",
            "friction": f"{self.friction} 0.005 0.0001",
            "rgba": "0.55 0.42 0.30 1",
        }


@dataclass(frozen=True)
class ReachGraspConfig(GarmentPickPlaceConfig):
    """Configuration of the reach-and-grasp variant (the main env's fields, other defaults).

    Attributes
    ----------
    garment : scene.GarmentConfig
        The cloth, 5 x 5 vertices by default.
    settle_time : float
        Simulated time the garment falls onto the rail and settles at reset [s].
    spawn_offset : tuple of float
        Half range of the garment's random offset along the rail (x) and across it (y) [m].
    spawn_fold_probability : float
        0: the garment is spawned flat (it folds over the rail as it falls).
    rail : RailConfig
        The rail.
    pinch_opening : float
        The gripper counts as closed on the garment below this opening [m].
    task_reward : ReachGraspReward
        Weights of this task's reward terms (the main env's ``reward`` is unused).
    """

    garment: scene.GarmentConfig = field(default_factory=lambda: scene.GarmentConfig(resolution=5))
    settle_time: float = 0.5
    spawn_offset: tuple[float, float] = (0.04, 0.0)
    spawn_fold_probability: float = 0.0
    rail: RailConfig = field(default_factory=RailConfig)
    pinch_opening: float = 0.06
    task_reward: ReachGraspReward = field(default_factory=ReachGraspReward)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.pinch_opening <= GRIPPER_OPENING_RANGE[1]:
            raise ValueError(
                f"pinch_opening must be in (0, {GRIPPER_OPENING_RANGE[1]}] m, "
                f"got {self.pinch_opening}"
            )


class GarmentReachGraspEnv(GarmentPickPlaceEnv):
    """Reach a garment hanging on a rail and pinch it between the finger pads.

    The reinforcement-learning variant, registered as ``dpl_aug_env/GarmentReachGrasp-v0``
    through :func:`dpl_aug_env.rl.envs.make_reach_grasp_env`, which wraps this class in
    :class:`CartesianDeltaAction` (and, with ``smoother=...``, a
    :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`).

    Description
    -----------
    The robot and washing machine of :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv`, with a
    5 x 5 garment hanging over a horizontal rail in front of the washer (:class:`RailConfig`)
    instead of lying in the drum. The task is the part of the main task RL learns slowest on a
    CPU budget: bring the pinch point to the garment and close the gripper on it.

    Action Space
    ------------
    This class: the main env's ``Box(float32, (9,))``, absolute joint targets [rad] and the
    gripper opening [m]. The registered id (:class:`CartesianDeltaAction`): ``Box(float32,
    (4,))`` in [-1, 1], a displacement of the pinch point of up to 3 cm per axis per step
    (solved to joint targets by inverse kinematics, fingers down) and the gripper opening.

    Observation Space
    -----------------
    The main env's ``Dict``; ``obs_mode`` defaults to ``"state"`` here: ``agent_pos`` float32
    (9,) [rad, m], ``garment_pos`` and ``gripper_pos`` float32 (3,) [m], ``arm_vel`` float32 (8,)
    [rad/s] (``"pixels"`` and ``"privileged"`` add the head camera's image).

    Rewards
    -------
    Per step the sum of three terms (:class:`ReachGraspReward`), each in ``info``:
    ``reward_reach``, minus the distance from the pinch point to the grasp point (under the
    rail's top at the garment's centroid) per 0.1 m; ``reward_touch``, 0.25 per finger pad on
    the garment; ``reward_success``, 25 on the step of the pinch. ``info`` also holds
    ``is_success``, ``is_grasped`` (both pads on the garment), ``grasp_distance`` [m],
    ``gripper_opening`` [m] and ``task_time`` [s].

    Starting State
    --------------
    The arm in its home posture, the gripper open; the rail moved from the seed by up to 4 cm
    along y and 3 cm along z (``RailConfig.offset``); the flat garment spawned just above it
    with a yaw of up to 0.3 rad and an offset of up to 4 cm along the rail, then settled over
    it for 0.5 s.

    Episode End
    -----------
    Terminated on the pinch: both pads on the garment and the gripper closed below
    ``pinch_opening`` (0.06 m). Truncated after the registered 50 steps (5 s).

    Arguments
    ---------
    ``gym.make("dpl_aug_env/GarmentReachGrasp-v0", ...)`` takes the arguments of
    :func:`dpl_aug_env.rl.envs.make_reach_grasp_env`; this class takes:

    render_mode : {None, "rgb_array"}
        As in :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv`.
    obs_mode : {"state", "privileged", "pixels"}, default "state"
        As in the main env.
    image_size, garment_resolution
        As in the main env.
    config : ReachGraspConfig, optional
        Everything else.

    Version History
    ---------------
    * v0: the first and only version.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        obs_mode: str = "state",
        image_size: int | tuple[int, int] | None = None,
        garment_resolution: int | None = None,
        config: ReachGraspConfig | None = None,
    ) -> None:
        config = config or ReachGraspConfig()
        if not isinstance(config, ReachGraspConfig):
            raise ValueError(f"config must be a ReachGraspConfig, got {type(config).__name__}")
        super().__init__(
            render_mode=render_mode,
            obs_mode=obs_mode,
            image_size=image_size,
            garment_resolution=garment_resolution,
            config=config,
        )
        self._rail_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "rail")
        self._rail_nominal = self.model.geom_pos[self._rail_geom].copy()
        self._rail_top = np.asarray(config.rail.centre, dtype=float)

    def _build_model(self, framebuffer: tuple[int, int]) -> mujoco.MjModel:
        config = self.config
        assert isinstance(config, ReachGraspConfig)
        return scene.build_model(
            config.garment, config.physics_timestep, framebuffer, extra_geoms=(config.rail.geom(),)
        )

    # ------------------------------------------------------------------ task
    @property
    def rail_top(self) -> np.ndarray:
        """Centre of the rail's top face in this episode (3,) [m] (a copy)."""
        return self._rail_top.copy()

    def grasp_point(self) -> np.ndarray:
        """Where the pinch point should go (3,) [m]: under the rail's top, at the garment's x."""
        config = self.config
        assert isinstance(config, ReachGraspConfig)
        centroid = self.data.xpos[self._garment_bodies].mean(axis=0)
        return np.array(
            [centroid[0], self._rail_top[1], self._rail_top[2] - config.rail.grasp_depth]
        )

    def _place_garment(self) -> None:
        """Move the rail (random y, z), then spawn the flat garment just above it."""
        config = self.config
        assert isinstance(config, ReachGraspConfig)
        rng = self.np_random
        dy, dz = (rng.uniform(-1, 1) * h for h in config.rail.offset)
        self.model.geom_pos[self._rail_geom] = self._rail_nominal + np.array([0.0, dy, dz])
        self._rail_top = np.asarray(config.rail.centre, dtype=float) + np.array([0.0, dy, dz])
        rest = self._garment_rest
        local = rest - rest.mean(axis=0)
        yaw = rng.uniform(-0.3, 0.3)
        c, s = np.cos(yaw), np.sin(yaw)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        offset = np.array(
            [
                rng.uniform(-1, 1) * config.spawn_offset[0],
                rng.uniform(-1, 1) * config.spawn_offset[1],
                config.garment.radius + 0.004,
            ]
        )
        world = local @ rotation.T + self._rail_top + offset
        self.data.qpos[self._garment_qpos_index] = (world - rest).reshape(-1)

    def _reward_terms(self) -> dict[str, Any]:
        config = self.config
        assert isinstance(config, ReachGraspConfig)
        weights = config.task_reward
        pinch = self.data.site_xpos[self._pinch_site]
        distance = float(np.linalg.norm(pinch - self.grasp_point()))
        left, right = self.garment_contacts()
        opening = self.gripper_opening
        success = bool(left and right and opening < config.pinch_opening)
        return {
            # Distance penalty: -reach per reach_scale metres between pinch and grasp point.
            "reward_reach": -weights.reach * distance / weights.reach_scale,
            # Contact bonus: touch per finger pad on the garment.
            "reward_touch": weights.touch * (float(left) + float(right)),
            # Success bonus, once: the episode terminates on it.
            "reward_success": weights.success * float(success),
            "is_success": success,
            "is_grasped": bool(left and right),
            "grasp_distance": distance,
            "gripper_opening": opening,
        }


class CartesianDeltaAction(gym.ActionWrapper):
    """A 4-D normalised action: displace the pinch point and set the gripper opening.

    The action ``a`` in [-1, 1]^4 moves the *commanded* pinch point by ``max_step * a[:3]`` [m]
    (world x, y, z) within ``workspace``, and sets the gripper opening to
    ``(a[3] + 1) / 2 * 0.12`` m. Damped-least-squares IK (fingers pointing down, pulled towards
    the home posture) turns the commanded point into the 8 absolute joint targets that the
    wrapped env takes, starting from the previous solution, so the targets move continuously.

    Parameters
    ----------
    env : gymnasium.Env
        A :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv` (or a variant), bare, from
        ``gym.make``, or inside a :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`
        (the wrapped env's action must be the absolute (9,) joint-target action).
    max_step : float
        Largest displacement of the commanded point per step and axis [m].
    workspace : tuple of tuple of float
        ``(low, high)`` corners of the box the commanded point stays in [m].

    Notes
    -----
    The commanded point (:attr:`target`) is reset to the pinch point at :meth:`reset`; it is
    the integral of the actions, not the measured pinch point, so contacts that stop the hand do
    not make the command drift.
    """

    def __init__(
        self,
        env: gym.Env,
        max_step: float = 0.03,
        workspace: tuple[tuple[float, float, float], tuple[float, float, float]] = (
            (0.10, -0.35, 0.36),
            (0.40, 0.05, 0.65),
        ),
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, GarmentPickPlaceEnv):
            raise ValueError(
                "CartesianDeltaAction needs a GarmentPickPlaceEnv inside, got "
                f"{type(base).__name__}"
            )
        if env.action_space.shape != (N_ARM_JOINTS + 1,):
            raise ValueError(
                "CartesianDeltaAction needs the absolute (9,) joint-target action inside, got "
                f"shape {env.action_space.shape} (use preview=1 for SpeedSmoothingWrapper)"
            )
        if not (_is_real(max_step) and 0 < max_step < 0.5):
            raise ValueError(f"max_step must be in (0, 0.5) m, got {max_step!r}")
        self.base_env = base
        self.max_step = float(max_step)
        self.workspace = (np.asarray(workspace[0], float), np.asarray(workspace[1], float))
        if not np.all(self.workspace[0] < self.workspace[1]):
            raise ValueError(f"workspace low must be below high on every axis, got {workspace}")
        self.ik = ArmIK(base.model)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self.target = np.zeros(3)
        self.joint_target = HOME_POSTURE.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env, the commanded point (to the pinch point) and the IK's start."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.joint_target = self.base_env.setpoint[0]
        self.target = np.clip(self.base_env.gripper_position(), *self.workspace)
        return obs, info

    def action(self, action: np.ndarray) -> np.ndarray:
        """Map a normalised (4,) action to the absolute (9,) joint + gripper target.

        Raises
        ------
        ValueError
            A wrong shape or NaN/inf entries.
        """
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 4 finite values in [-1, 1], got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        self.target = np.clip(self.target + self.max_step * a[:3], *self.workspace)
        q, _ = self.ik.solve(
            self.target, FINGERS_DOWN, self.joint_target, posture=HOME_POSTURE, iterations=30
        )
        self.joint_target = q
        opening = 0.5 * (a[3] + 1.0) * GRIPPER_OPENING_RANGE[1]
        return np.append(q, opening).astype(np.float32)


__all__ = [
    "FINGERS_DOWN",
    "VERSION",
    "CartesianDeltaAction",
    "GarmentReachGraspEnv",
    "RailConfig",
    "ReachGraspConfig",
    "ReachGraspReward",
]
