"""``GarmentPickPlace-v1``: the garment task with what a camera must see varying per reset.

v0 varies the garment's pose by a few centimetres, so one memorised trajectory solves it (an
open-loop replay of one demonstration succeeds as often as the learned policy). v1 draws, per
reset and from the seed, the garment's place on the drum floor, its yaw, fold and crumple, its
colour, size, mass and stiffness, the basket's position, the drum's rotation and the lighting
(:class:`TaskVariation`); the drawn values are in the reset ``info["task"]``. Everything else
(the robot, the time bases, the reward, success) is v0's. v0 stays registered unchanged so
that its published figures stay reproducible.

The variation changes the compiled model in place (vertex rest positions and masses, the edge
constraints' rest lengths through ``mj_setConst``, colours, geom and body positions, lights):
no recompilation, and the garment keeps its vertex count, so the spaces do not change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from dpl_aug_env.envs import appearance as room
from dpl_aug_env.envs import scene
from dpl_aug_env.envs.garment_pick_place import (
    HOME_POSTURE,
    GarmentPickPlaceConfig,
    GarmentPickPlaceEnv,
)
from dpl_aug_env.robot import GRIPPER_OPENING_RANGE

GARMENT_COLOURS = (
    (0.85, 0.30, 0.35),  # red (v0's)
    (0.25, 0.45, 0.85),  # blue
    (0.30, 0.68, 0.35),  # green
    (0.92, 0.78, 0.25),  # yellow
    (0.93, 0.93, 0.88),  # off-white
    (0.28, 0.28, 0.32),  # charcoal
    (0.58, 0.36, 0.75),  # purple
)
"""RGB of the garments v1 draws from."""

BASKET_DRAWS = 200
"""Draws of the basket's offset tried per reset before the variation is called infeasible."""


@dataclass(frozen=True)
class HeadCamera:
    """Where v1's head camera sits and looks (the policy's 64 x 64 input is unchanged).

    v0's camera, 10 cm in front of the head, sees the drum's opening at a grazing angle past the
    door ring: the garment deep in the drum is hidden. v1 raises it above the right shoulder,
    from where the drum's floor, the gripper and the basket are in view together.

    Attributes
    ----------
    position : tuple of float
        In the head's frame [m] (the head does not move: its frame is the world's, shifted).
    look_at : tuple of float
        World point on the optical axis [m], between the drum's floor and the basket.
    fovy : float
        Vertical field of view [deg].
    """

    position: tuple[float, float, float] = (-0.11, -0.30, 0.18)
    look_at: tuple[float, float, float] = (0.36, -0.36, 0.52)
    fovy: float = 62.0

    def __post_init__(self) -> None:
        for name in ("position", "look_at"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.isfinite(value).all():
                raise ValueError(f"{name} must be 3 finite coordinates [m], got {value.tolist()}")
        if not (isinstance(self.fovy, int | float) and 0 < self.fovy < 180):
            raise ValueError(f"fovy must be in (0, 180) degrees, got {self.fovy!r}")


def look_at_quaternion(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Return the camera quaternion (w, x, y, z) that looks from ``eye`` to ``target``, +Z up.

    A MuJoCo camera looks along its frame's -Z with +Y up.
    """
    forward = np.asarray(target, dtype=float) - np.asarray(eye, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, -forward]).flatten())
    return quat


def _check_range(name: str, value: tuple[float, float], low: float = -math.inf) -> None:
    if (
        len(value) != 2
        or not all(isinstance(v, int | float) and math.isfinite(v) for v in value)
        or value[0] > value[1]
        or value[0] < low
    ):
        raise ValueError(
            f"{name} must be a (low, high) pair of finite numbers >= {low}, got {value}"
        )


@dataclass(frozen=True)
class TaskVariation:
    """What ``GarmentPickPlace-v1`` draws per reset (uniform in each range).

    Attributes
    ----------
    garment_offset_x : tuple of float
        Offset of the garment's drop point along the drum axis from v0's [m] (negative: towards
        the door). The span is the floor the hand reaches (pinch points up to x = 0.59 m); a
        drop that would put cloth into the drum's front or back wall is moved along the axis
        until the cloth clears both by 1 cm (``info["task"]`` records the offset used).
    garment_offset_y : tuple of float
        Sideways offset of the drop point [m]; on the curved floor the cloth slides part of it
        back.
    fold_probability : float
        Probability that the garment is dropped folded over once.
    crumple : tuple of float
        Amplitude of the random waves laid over the garment before it drops [m].
    garment_size : tuple of float
        Side of the square garment [m] (v0: 0.22).
    garment_mass : tuple of float
        Total mass of the garment [kg] (v0: 0.12).
    garment_stiffness : tuple of float
        Time constant of the edge-length constraints [s] (MuJoCo ``solref``; larger is softer,
        more stretchable; v0: 0.02).
    colours : tuple of RGB
        Garment colours, one drawn per reset.
    basket_inner_size : tuple of float
        Inner length (along x) and width (along y) of the basket [m], fixed (v0: 0.44 x 0.36).
        Smaller than v0's so that a drop at a memorised place misses it once it has moved.
    basket_offset_x, basket_offset_y : tuple of float
        Offset of the basket's centre from v0's place [m] (x: towards the washer's front; y:
        towards the washer's side). The box spans the place the arm reaches over (measured with
        the demonstrator's inverse kinematics: the hand reaches 0.60 m above the floor
        everywhere in it); draws that bring the basket within ``basket_clearance`` of the
        washer or of the robot in its home posture are drawn again, so the basket's centre
        covers an L-shaped part of the box.
    basket_clearance : float
        Smallest distance between the basket and the washer or the robot at reset [m].
    basket_reach : float
        Largest horizontal distance between the basket's centre and the right shoulder [m];
        draws beyond it are drawn again (the hand, tilted, reaches 0.55 m at the release height).
    drum_angle : tuple of float
        Rotation of the drum about its axis [rad]; its 16 panels repeat every 2π/16.
    light_scale : tuple of float
        Factor on the diffuse and ambient light.
    """

    garment_offset_x: tuple[float, float] = (-0.10, 0.02)
    garment_offset_y: tuple[float, float] = (-0.06, 0.06)
    fold_probability: float = 0.5
    crumple: tuple[float, float] = (0.0, 0.03)
    garment_size: tuple[float, float] = (0.18, 0.26)
    garment_mass: tuple[float, float] = (0.06, 0.14)
    garment_stiffness: tuple[float, float] = (0.01, 0.03)
    colours: tuple[tuple[float, float, float], ...] = field(default=GARMENT_COLOURS)
    basket_inner_size: tuple[float, float] = (0.30, 0.26)
    basket_offset_x: tuple[float, float] = (-0.28, 0.07)
    basket_offset_y: tuple[float, float] = (-0.10, 0.17)
    basket_clearance: float = 0.02
    basket_reach: float = 0.52
    drum_angle: tuple[float, float] = (0.0, 2 * math.pi / 16)
    light_scale: tuple[float, float] = (0.75, 1.25)

    def __post_init__(self) -> None:
        for name in ("garment_offset_x", "garment_offset_y", "basket_offset_x", "basket_offset_y",
                     "drum_angle"):  # fmt: skip
            _check_range(name, getattr(self, name))
        for name in ("crumple", "garment_stiffness", "light_scale"):
            _check_range(name, getattr(self, name), 0.0)
        _check_range("garment_size", self.garment_size, 0.1)
        if len(self.basket_inner_size) != 2 or not all(
            isinstance(v, int | float) and 0.1 <= v < math.inf for v in self.basket_inner_size
        ):
            raise ValueError(
                "basket_inner_size must be (length, width), each >= 0.1 m, "
                f"got {self.basket_inner_size}"
            )
        for name in ("basket_clearance", "basket_reach"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 <= value < math.inf):
                raise ValueError(f"{name} must be a distance >= 0 [m], got {value!r}")
        _check_range("garment_mass", self.garment_mass, 1e-3)
        if not 0 <= self.fold_probability <= 1:
            raise ValueError(f"fold_probability must be in [0, 1], got {self.fold_probability}")
        if not self.colours or any(
            len(c) != 3 or not all(0 <= v <= 1 for v in c) for c in self.colours
        ):
            raise ValueError(f"colours must be RGB triples in [0, 1], got {self.colours}")


V1_CONFIG = GarmentPickPlaceConfig(noslip_only_in_grasp=True, sleep_at_rest=True)
"""v1's physics: v0's step (2.5 ms, two per control tick), the noslip iterations only while a
finger pad touches the garment, and sleep for bodies at rest; docs/physics_speed.md has the
measured effect of each setting on speed, grasp and penetration (and of the 5 ms step, not
adopted)."""


class GarmentPickPlaceV1Env(GarmentPickPlaceEnv):
    """v0's task with the garment, the basket, the drum and the light varied per reset.

    Registered as ``dpl_aug_env/GarmentPickPlace-v1``, the default of every command and of
    every function that takes an ``env_id``.

    Description
    -----------
    The robot, the washing machine and the goal are v0's
    (:class:`~dpl_aug_env.envs.GarmentPickPlaceEnv`). What a memorised trajectory could rely
    on there is drawn from the seed at every reset (:class:`TaskVariation`, each range with its
    unit): the garment's drop point (12 cm along the drum, from 10 cm nearer the door than v0's
    to 2 cm deeper, and 6 cm either side), yaw, fold and crumple, its colour (7), size (0.18 to
    0.26 m), mass (60 to 140 g) and the softness of its edge constraints; the basket's place
    (its centre over the patch the hand reaches, within 0.52 m of the right shoulder and 2 cm
    clear of the washer and of the arm at rest; 30 x 26 cm inside); the drum's rotation and the
    lighting (0.75 to 1.25 times). The head camera sits above the right shoulder
    (:class:`HeadCamera`), from where the drum's floor is seen past the door ring. The physics
    (``V1_CONFIG``) runs MuJoCo's noslip pass only while a finger pad touches the cloth and
    lets resting bodies sleep. A demonstration replayed open loop succeeds on 7 % of seeds
    0-99 (v0: 89 %): the task needs the camera.

    Action Space
    ------------
    v0's: ``Box(float32, (9,))``, absolute targets for the 8 arm joints [rad] and the gripper
    opening [m, 0 to 0.12], clipped to their ranges.

    Observation Space
    -----------------
    v0's ``Dict`` (``obs_mode`` ``"pixels"``, ``"privileged"`` or ``"state"``): ``pixels``
    uint8 (64, 64, 3) from the v1 head camera, ``agent_pos`` float32 (9,) [rad, m], and in the
    privileged modes ``garment_pos``, ``gripper_pos`` float32 (3,) [m] and ``arm_vel`` float32
    (8,) [rad/s].

    Rewards
    -------
    v0's five shaped terms (:class:`~dpl_aug_env.envs.garment_pick_place.RewardConfig`), with
    the basket's drawn place as the goal. ``info`` holds v0's entries and, after
    :meth:`reset`, ``info["task"]``: every value the reset drew.

    Starting State
    --------------
    The arm in its home posture, the gripper open; the task drawn from the seed as described
    above; the garment dropped at its drawn place and settled for 0.8 s of simulated time.

    Episode End
    -----------
    As v0: terminated on success (at least 90 % of the garment's vertices inside the basket,
    at rest, touching neither finger pad). Truncated after the registered 600 steps (60 s), time
    for a person's pace and three grasps.

    Arguments
    ---------
    ``gym.make("dpl_aug_env/GarmentPickPlace-v1", variation=None, camera=None,
    appearance=None, **kwargs)``:

    variation : TaskVariation, optional
        What is drawn per reset (default: :class:`TaskVariation`).
    camera : HeadCamera, optional
        The head camera's place and aim (default: :class:`HeadCamera`).
    appearance : {None, "default", "train", "heldout"} or Appearance, optional
        The room around the task (:mod:`dpl_aug_env.envs.appearance`): the default draws
        nothing; ``"train"`` and ``"heldout"`` draw the floor, the housing's colour, the light
        and a head-camera jitter per reset from two disjoint sets, with a generator of their
        own, so that a seed's task and states are the same in every room.
    **kwargs
        As :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv` (``render_mode``, ``obs_mode``,
        ``image_size``, ``garment_resolution``, ``render_size``; ``config`` defaults to
        ``V1_CONFIG``).

    Version History
    ---------------
    * v1, first registered (commit bf5d4d6): the per-reset draws of garment, drum and light,
      the head camera; the basket kept v0's size (44 x 36 cm inside), its place drawn within
      4 x 10 cm around v0's. The physics settings of ``V1_CONFIG`` came next (commit 7f7e8d2).
    * v1, the basket's range enlarged and the basket moved (commit c192ebc), after v1 was
      first registered: its centre drawn over the whole patch the arm reaches instead of
      4 x 10 cm, and the basket itself made smaller (30 x 26 cm inside instead of v0's 44 x 36),
      so that a drop at a memorised place misses it. Figures made on v1 before this change are
      dated as such in the documentation (the open-loop replay then succeeded on 80 % of seeds
      0-49).
    * v1 is frozen as of now: a test pins its reset states, and any further change to what a
      seed gives is registered under a new id. (A v2 with a 20 N grip was registered in commit
      368711d and withdrawn in 8216ff7.)
    * v1 gained the ``appearance`` option, off by default (the default room's episodes are
      the pinned ones).
    """

    def __init__(
        self,
        variation: TaskVariation | None = None,
        camera: HeadCamera | None = None,
        appearance: str | room.Appearance | None = None,
        **kwargs: Any,
    ) -> None:
        variation = variation or TaskVariation()
        if not isinstance(variation, TaskVariation):
            raise ValueError(f"variation must be a TaskVariation, got {type(variation).__name__}")
        camera = camera or HeadCamera()
        if not isinstance(camera, HeadCamera):
            raise ValueError(f"camera must be a HeadCamera, got {type(camera).__name__}")
        self.variation = variation
        self.camera = camera
        self.appearance = room.resolve(appearance)
        if kwargs.get("config") is None:
            kwargs["config"] = V1_CONFIG
        super().__init__(**kwargs)
        m = self.model
        self._head_cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "head_camera")
        mujoco.mj_kinematics(m, self.data)  # the head's pose (it has no joint)
        body = m.cam_bodyid[self._head_cam]
        self._head_pose = (self.data.xpos[body].copy(), self.data.xquat[body].copy(),
                           self.data.xmat[body].reshape(3, 3).copy())  # fmt: skip
        self._aim_camera(np.asarray(camera.position), np.asarray(camera.look_at))
        m.cam_fovy[self._head_cam] = camera.fovy
        self._compiled_rest = m.body_pos[self._garment_bodies].copy()
        self._compiled_size = self.config.garment.size
        self._flex_edge_eq = np.flatnonzero(m.eq_type == mujoco.mjtEq.mjEQ_FLEX)
        self._basket_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "basket")
        self._basket_pos0 = m.body_pos[self._basket_body].copy()
        self._resize_basket(*variation.basket_inner_size)
        self._basket_geoms = scene.subtree_geoms(m, "basket")
        self._basket_neighbours = np.concatenate(
            [scene.subtree_geoms(m, "torso"), scene.subtree_geoms(m, "washing_machine")]
        )
        self._home_data = mujoco.MjData(m)  # the robot in its home posture, for the basket draw
        shoulder = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "r_shoulder_pitch_link")
        self._shoulder_xy = self.data.xpos[shoulder, :2].copy()
        self._drum_geoms = np.array(
            [i for i in range(m.ngeom) if (m.geom(i).name or "").startswith("drum_panel")]
        )
        self._drum_pos0 = m.geom_pos[self._drum_geoms].copy()
        self._drum_quat0 = m.geom_quat[self._drum_geoms].copy()
        self._light_diffuse0 = m.light_diffuse.copy()
        self._light_ambient0 = m.light_ambient.copy()
        self._headlight0 = (m.vis.headlight.diffuse.copy(), m.vis.headlight.ambient.copy())
        self._task: dict[str, Any] = {}
        self._crumple = 0.0
        self._room: dict[str, Any] = {}
        self._room_rng: np.random.Generator | None = None
        if self.appearance is not None:
            self._keep_room_defaults()

    def _aim_camera(self, position: np.ndarray, look_at: np.ndarray) -> None:
        """Place the head camera at ``position`` (head frame) [m] looking at ``look_at`` [m]."""
        m, cam = self.model, self._head_cam
        head_pos, head_quat, head_mat = self._head_pose
        world = look_at_quaternion(head_pos + head_mat @ position, look_at)
        inverse = np.zeros(4)
        mujoco.mju_negQuat(inverse, head_quat)
        mujoco.mju_mulQuat(m.cam_quat[cam], inverse, world)
        m.cam_pos[cam] = position

    def _keep_room_defaults(self) -> None:
        """Find what an appearance changes: the floor texture, two materials, the ceiling light."""
        m = self.model
        self._floor_tex = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "grid")
        self._room_materials = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)
            for name in ("housing_white", "door_grey")
        ]
        self._ceiling = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, "ceiling")
        self._ceiling_dir0 = m.light_dir[self._ceiling].copy()

    def _resize_basket(self, length: float, width: float) -> None:
        """Give the basket an inner ``length`` x ``width`` [m], keeping v0's walls and height."""
        m = self.model
        wall = 0.005  # half thickness of the walls and the floor [m]
        outer = (0.5 * length + 2 * wall, 0.5 * width + 2 * wall)
        height = scene.BASKET_INNER_HALF_SIZE[2]
        layout = {
            "basket_stand": (None, (outer[0], outer[1], None)),
            "basket_floor": (None, (outer[0], outer[1], None)),
            "basket_wall_front": ((0.5 * length + wall, 0.0), (wall, outer[1], height)),
            "basket_wall_back": ((-0.5 * length - wall, 0.0), (wall, outer[1], height)),
            "basket_wall_left": ((0.0, 0.5 * width + wall), (outer[0], wall, height)),
            "basket_wall_right": ((0.0, -0.5 * width - wall), (outer[0], wall, height)),
        }
        for name, (position, size) in layout.items():
            geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if position is not None:
                m.geom_pos[geom, :2] = position
            for axis, half in enumerate(size):
                if half is not None:
                    m.geom_size[geom, axis] = half
            m.geom_rbound[geom] = float(np.linalg.norm(m.geom_size[geom]))
            m.geom_aabb[geom] = [0.0, 0.0, 0.0, *m.geom_size[geom]]
        self._basket_inner_half = np.array([0.5 * length, 0.5 * width, height])

    def _basket_clear(self, offset: tuple[float, float]) -> bool:
        """Whether the basket at ``offset`` [m] is in reach and clear of the washer and robot."""
        m, d = self.model, self._home_data
        centre = self._basket_pos0[:2] + np.asarray(offset)
        if np.linalg.norm(centre - self._shoulder_xy) > self.variation.basket_reach:
            return False
        m.body_pos[self._basket_body] = self._basket_pos0 + np.array([offset[0], offset[1], 0.0])
        # A reset, because mj_kinematics places bodies fixed to the world only once per reset.
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qpos] = HOME_POSTURE
        d.qpos[self._finger_qpos] = GRIPPER_OPENING_RANGE[1] / 2
        mujoco.mj_kinematics(m, d)
        clearance = self.variation.basket_clearance
        limit = clearance + 0.01
        for a in self._basket_geoms:
            for b in self._basket_neighbours:
                if mujoco.mj_geomDistance(m, d, int(a), int(b), limit, None) < clearance:
                    return False
        return True

    def _draw_basket(self, draw) -> tuple[float, float]:
        """Draw the basket's offset [m] until it clears the washer and the robot."""
        v = self.variation
        for _ in range(BASKET_DRAWS):
            offset = (draw(v.basket_offset_x), draw(v.basket_offset_y))
            if self._basket_clear(offset):
                return offset
        raise ValueError(
            f"no basket offset in x {v.basket_offset_x}, y {v.basket_offset_y} within "
            f"{v.basket_reach} m of the shoulder kept {v.basket_clearance} m from the washer "
            f"and the robot in {BASKET_DRAWS} draws; move the ranges, raise basket_reach or "
            "lower basket_clearance"
        )

    def _vary_task(self) -> None:
        rng = self.np_random
        v = self.variation
        m = self.model

        def draw(bounds: tuple[float, float]) -> float:
            return float(rng.uniform(bounds[0], bounds[1]))

        size = draw(v.garment_size)
        mass = draw(v.garment_mass)
        stiffness = draw(v.garment_stiffness)
        colour = v.colours[int(rng.integers(len(v.colours)))]
        basket = self._draw_basket(draw)
        angle = draw(v.drum_angle)
        light = draw(v.light_scale)
        self._crumple = draw(v.crumple)
        # The garment: rest positions scaled about their centre, then the constraints' rest
        # lengths follow (mj_setConst reads them from the rest configuration).
        rest = self._compiled_rest
        centre = rest.mean(axis=0)
        scaled = centre + (size / self._compiled_size) * (rest - centre)
        m.body_pos[self._garment_bodies] = scaled
        m.body_mass[self._garment_bodies] = mass / len(self._garment_bodies)
        m.eq_solref[self._flex_edge_eq, 0] = stiffness
        m.flex_rgba[self._garment_flex, :3] = colour
        m.body_pos[self._basket_body] = self._basket_pos0 + np.array([basket[0], basket[1], 0.0])
        self._basket_centre = np.asarray(scene.BASKET_CENTRE) + np.array([*basket, 0.0])
        self._rotate_drum(angle)
        m.light_diffuse[:] = np.clip(self._light_diffuse0 * light, 0, 1)
        m.light_ambient[:] = np.clip(self._light_ambient0 * light, 0, 1)
        m.vis.headlight.diffuse[:] = np.clip(self._headlight0[0] * light, 0, 1)
        m.vis.headlight.ambient[:] = np.clip(self._headlight0[1] * light, 0, 1)
        if self.appearance is not None:
            self._draw_room()
        mujoco.mj_setConst(m, self.data)
        self._garment_rest = scaled.copy()
        self._task = {
            "garment_size_m": size,
            "garment_mass_kg": mass,
            "garment_stiffness_s": stiffness,
            "garment_colour": list(colour),
            "garment_crumple_m": self._crumple,
            "basket_offset_m": list(basket),
            "drum_angle_rad": angle,
            "light_scale": light,
        }

    def _draw_room(self) -> None:
        """Draw the room from :attr:`appearance` with its own generator and apply it."""
        if self._room_rng is None:
            self._room_rng = np.random.default_rng()
        drawn = self.appearance.draw(self._room_rng)
        m = self.model
        tex = self._floor_tex
        adr, h, w = int(m.tex_adr[tex]), int(m.tex_height[tex]), int(m.tex_width[tex])
        m.tex_data[adr : adr + h * w * 3] = room.floor_texture(drawn, h, w).reshape(-1)  # RGB
        housing, door = self._room_materials
        m.mat_rgba[housing, :3] = drawn["housing_colour"]
        m.mat_rgba[door, :3] = 0.6 * np.asarray(drawn["housing_colour"])
        light = drawn["light_factor"] * np.asarray(drawn["light_tint"])
        m.light_diffuse[:] = np.clip(m.light_diffuse * light, 0, 1)
        m.light_ambient[:] = np.clip(m.light_ambient * light, 0, 1)
        m.vis.headlight.diffuse[:] = np.clip(m.vis.headlight.diffuse * light, 0, 1)
        m.vis.headlight.ambient[:] = np.clip(m.vis.headlight.ambient * light, 0, 1)
        m.light_dir[self._ceiling] = room.tilted(
            self._ceiling_dir0, drawn["light_tilt_rad"], drawn["light_azimuth_rad"]
        )
        self._aim_camera(
            np.asarray(self.camera.position) + drawn["camera_shift_m"],
            np.asarray(self.camera.look_at) + drawn["camera_aim_shift_m"],
        )
        for renderer in (self._camera_renderer, self._scene_renderer):
            if renderer is not None:  # a renderer made later uploads the texture itself
                renderer._gl_context.make_current()
                mujoco.mjr_uploadTexture(m, renderer._mjr_context, self._floor_tex)
        self._room = drawn

    def _rotate_drum(self, angle: float) -> None:
        """Turn the drum's panels by ``angle`` [rad] about the drum's axis (x)."""
        c, s = math.cos(angle), math.sin(angle)
        rotation = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        axis = np.array([0.0, scene.DRUM_AXIS_Y, scene.DRUM_AXIS_Z])
        m = self.model
        m.geom_pos[self._drum_geoms] = axis + (self._drum_pos0 - axis) @ rotation.T
        turn = np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])
        for row, geom in enumerate(self._drum_geoms):
            mujoco.mju_mulQuat(m.geom_quat[geom], turn, self._drum_quat0[row])

    def _place_garment(self) -> None:
        """Drop the garment at a drawn place, yaw, fold and crumple above the drum floor."""
        rng = self.np_random
        v = self.variation
        rest = self._garment_rest
        centre = rest.mean(axis=0)
        local = rest - centre
        size = self._task["garment_size_m"]
        folded = bool(rng.random() < v.fold_probability)
        if folded:
            fold_line = rng.uniform(-0.3, 0.3) * size
            over = local[:, 0] > fold_line if fold_line > 0 else local[:, 0] < fold_line
            local[over, 0] = 2 * fold_line - local[over, 0]
            local[over, 2] += 2.5 * self.config.garment.radius
        yaw = float(rng.uniform(-np.pi, np.pi))
        c, s = np.cos(yaw), np.sin(yaw)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        offset = np.array(
            [float(rng.uniform(*v.garment_offset_x)), float(rng.uniform(*v.garment_offset_y)), 0.0]
        )
        waves = rng.uniform(5.0, 14.0, size=2)
        phases = rng.uniform(0.0, 2 * np.pi, size=2)
        amplitude = self._crumple * rng.uniform(0.5, 1.0, size=2)
        local[:, 2] += amplitude[0] * np.sin(waves[0] * local[:, 0] + phases[0])
        local[:, 2] += amplitude[1] * np.sin(waves[1] * local[:, 1] + phases[1])
        world = local @ rotation.T + centre + offset
        front = scene.DRUM_X_RANGE[0] + 0.01 - world[:, 0].min()
        back = scene.DRUM_X_RANGE[1] - 0.01 - world[:, 0].max()
        if front <= back:
            shift = min(max(0.0, front), back)
            world[:, 0] += shift
            offset[0] += shift
        self.data.qpos[self._garment_qpos_index] = (world - rest).reshape(-1)
        self._task.update(
            {
                "garment_offset_m": offset[:2].tolist(),
                "garment_yaw_rad": yaw,
                "garment_folded": folded,
            }
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Draw the task, reset as v0 does; ``info["task"]`` holds what was drawn.

        With an :attr:`appearance`, the room is drawn too, from a generator of its own seeded
        by ``seed`` (the task's draws stay those of the default room), and
        ``info["appearance"]`` holds what was drawn.
        """
        if self.appearance is not None and seed is not None:
            self._room_rng = np.random.default_rng([seed, room.APPEARANCE_STREAM])
        obs, info = super().reset(seed=seed, options=options)
        info["task"] = dict(self._task)
        if self.appearance is not None:
            info["appearance"] = dict(self._room)
        return obs, info

    @property
    def task(self) -> dict[str, Any]:
        """What the last reset drew (a copy)."""
        return dict(self._task)


__all__ = [
    "GARMENT_COLOURS",
    "V1_CONFIG",
    "GarmentPickPlaceV1Env",
    "HeadCamera",
    "TaskVariation",
    "look_at_quaternion",
]
