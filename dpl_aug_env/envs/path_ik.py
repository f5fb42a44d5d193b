"""Collision-free Cartesian paths of the gripper, solved by mink's differential inverse kinematics.

:class:`CollisionFreeIK` follows a straight line of the pinch site (the point between the
finger pads) in small steps; each step is one mink QP (``mink.solve_ik``, backend through
qpsolvers) with a ``CollisionAvoidanceLimit`` that keeps every collision geom of the arm and
the hand a clearance away from the washing machine and the basket. It runs on a model of its
own, the scene without the garment (ten degrees of freedom instead of 250), whose washer and
basket are copied from the simulation at every :meth:`CollisionFreeIK.sync`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from dpl_aug_env.envs import scene
from dpl_aug_env.robot import ARM_JOINT_NAMES, GRIPPER_JOINT_NAMES


@dataclass(frozen=True)
class PoseTarget:
    """A pose of the pinch site to reach.

    Attributes
    ----------
    position : tuple of float
        World position [m].
    rotation : numpy.ndarray or None
        Full orientation (3, 3); None leaves it to ``axis``.
    axis : tuple of float or None
        World direction the site's z axis (from the fingertips to the wrist) points along at
        the end; the orientation is the line's start orientation turned the least to do so.
        Used when ``rotation`` is None.
    orientation_cost : float or None
        Weight of the orientation against the position in the IK (position's weight: 1);
        None keeps :class:`CollisionFreeIK`'s. A small one lets the hand tilt to reach further.
    """

    position: tuple[float, float, float]
    rotation: np.ndarray | None = None
    axis: tuple[float, float, float] | None = None
    orientation_cost: float | None = None

    def __post_init__(self) -> None:
        if (self.rotation is None) == (self.axis is None):
            raise ValueError("a PoseTarget needs exactly one of rotation and axis")
        cost = self.orientation_cost
        if cost is not None and not (isinstance(cost, int | float) and 0 <= cost < np.inf):
            raise ValueError(f"orientation_cost must be a weight >= 0, got {cost!r}")


ORIENTATION_COST = 0.3
"""Default weight of the pinch site's orientation against its position (1) in the IK."""

CLEARANCE_TOLERANCE = 0.001
"""How far a planned point may come inside the clearance [m]."""


def _geoms_of(model: mujoco.MjModel, body_name: str) -> list[str]:
    """Names of the colliding geoms of a body's subtree."""
    geoms = scene.subtree_geoms(model, body_name)
    if len(geoms) == 0:
        raise ValueError(f"body {body_name!r} not found in the model, or it has no geoms")
    return [
        model.geom(int(g)).name for g in geoms if model.geom_contype[g] or model.geom_conaffinity[g]
    ]


def _turn_axis(rotation: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Turn ``rotation`` (3, 3) the least that points its z column along ``axis`` (3,)."""
    axis = axis / np.linalg.norm(axis)
    current = rotation[:, 2]
    cross = np.cross(current, axis)
    cosine = float(np.dot(current, axis))
    if cosine < -1 + 1e-9:
        raise ValueError("cannot turn the site's z axis to its exact opposite")
    skew = np.array(
        [[0.0, -cross[2], cross[1]], [cross[2], 0.0, -cross[0]], [-cross[1], cross[0], 0.0]]
    )
    turn = np.eye(3) + skew + skew @ skew / (1.0 + cosine)
    return turn @ rotation


class CollisionFreeIK:
    """Follow straight lines of the pinch site with the arm clear of the washer and basket.

    Parameters
    ----------
    clearance : float
        Smallest distance kept between the arm's geoms and the obstacles [m].
    detection_distance : float
        Distance at which an obstacle starts to constrain a step [m].
    step_length : float
        Largest distance between consecutive points of a line [m].
    iterations : int
        mink steps per point of a line.
    solver : str
        qpsolvers backend of the per-step QP.
    """

    def __init__(
        self,
        clearance: float = 0.012,
        detection_distance: float = 0.06,
        step_length: float = 0.01,
        iterations: int = 3,
        solver: str = "daqp",
    ) -> None:
        if not (np.isfinite(clearance) and clearance >= 0):
            raise ValueError(f"clearance must be a distance >= 0 [m], got {clearance!r}")
        if not (np.isfinite(detection_distance) and detection_distance > clearance):
            raise ValueError(
                f"detection_distance must exceed the clearance ({clearance} m), "
                f"got {detection_distance!r}"
            )
        if not (np.isfinite(step_length) and step_length > 0):
            raise ValueError(f"step_length must be a positive length [m], got {step_length!r}")
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
        model = mujoco.MjModel.from_xml_path(str(scene.SCENE_FILE))
        self.model = model
        self.configuration = mink.Configuration(model)
        joint = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINT_NAMES]
        self._arm_qpos = np.array([model.jnt_qposadr[j] for j in joint])
        fingers = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in GRIPPER_JOINT_NAMES
        ]
        self._finger_qpos = np.array([model.jnt_qposadr[j] for j in fingers])
        self._finger_dof = np.array([model.jnt_dofadr[j] for j in fingers])
        self.lower = model.jnt_range[joint, 0].copy()
        self.upper = model.jnt_range[joint, 1].copy()
        arm = _geoms_of(model, "r_shoulder_pitch_link")
        self._arm_ids = [model.geom(n).id for n in arm]
        self.obstacles = _geoms_of(model, "washing_machine") + _geoms_of(model, "basket")
        self._obstacle_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in self.obstacles]
        )
        self._basket_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "basket")
        self.limits = [
            mink.ConfigurationLimit(model),
            mink.CollisionAvoidanceLimit(
                model,
                geom_pairs=[(arm, self.obstacles)],
                minimum_distance_from_collisions=clearance,
                collision_detection_distance=detection_distance,
            ),
        ]
        self.orientation_cost = ORIENTATION_COST
        self.frame_task = mink.FrameTask(
            "pinch", "site", position_cost=1.0, orientation_cost=ORIENTATION_COST, lm_damping=1e-3
        )
        self.posture_task = mink.PostureTask(model, cost=1e-2)
        self.step_length = step_length
        self.iterations = iterations
        self.solver = solver
        self.clearance = clearance

    def sync(self, sim_model: mujoco.MjModel) -> None:
        """Copy the obstacles' placement from a simulation's model.

        The drum's rotation and the basket's position and size are read from the geoms and the
        body of the same names.
        """
        for geom, name in zip(self._obstacle_ids, self.obstacles, strict=True):
            other = mujoco.mj_name2id(sim_model, mujoco.mjtObj.mjOBJ_GEOM, name)
            self.model.geom_pos[geom] = sim_model.geom_pos[other]
            self.model.geom_quat[geom] = sim_model.geom_quat[other]
            self.model.geom_size[geom] = sim_model.geom_size[other]
            self.model.geom_rbound[geom] = sim_model.geom_rbound[other]
            self.model.geom_aabb[geom] = sim_model.geom_aabb[other]
        other = mujoco.mj_name2id(sim_model, mujoco.mjtObj.mjOBJ_BODY, "basket")
        self.model.body_pos[self._basket_body] = sim_model.body_pos[other]

    def _set(self, arm_q: np.ndarray, opening: float) -> None:
        q = self.configuration.q.copy()
        q[self._arm_qpos] = arm_q
        q[self._finger_qpos] = 0.5 * opening
        self.configuration.update(q)

    def pose(self, arm_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinch site position (3,) [m] and rotation (3, 3) at joint angles (8,) [rad]."""
        self._set(arm_q, 0.0)
        transform = self.configuration.get_transform_frame_to_world("pinch", "site")
        return transform.translation().copy(), transform.rotation().as_matrix().copy()

    def clearance_of(self, arm_q: np.ndarray, opening: float = 0.0) -> float:
        """Smallest distance between the arm and the obstacles at joint angles (8,) [m]."""
        self._set(arm_q, opening)
        data = self.configuration.data
        best = 0.2
        for a in self._arm_ids:
            for b in self._obstacle_ids:
                best = min(best, mujoco.mj_geomDistance(self.model, data, a, int(b), best, None))
        return float(best)

    def line(
        self,
        start_q: np.ndarray,
        target: PoseTarget,
        posture: np.ndarray,
        opening: float,
        clearance: float | None = None,
    ) -> tuple[np.ndarray, float]:
        """Joint path (n, 8) [rad] moving the pinch site on a straight line to ``target``.

        Parameters
        ----------
        start_q : numpy.ndarray
            Joint angles at the line's start (8,) [rad].
        target : PoseTarget
            Where the line ends; the orientation is interpolated along it.
        posture : numpy.ndarray
            Joint angles (8,) [rad] the redundancy is pulled towards (weakly).
        opening : float
            Gripper opening during the line [m] (the fingers' collision geometry follows it).
        clearance : float, optional
            Clearance to keep on this line [m] (default: the constructor's); a smaller one lets
            the fingertips close in on a garment lying on the drum's floor.

        Returns
        -------
        path : numpy.ndarray
            (n, 8) joint angles, the first row ``start_q``; n >= 2.
        error : float
            Distance between the path's last pinch position and the target's [m].
        """
        start_q = np.clip(np.asarray(start_q, dtype=float), self.lower, self.upper)
        start_pos, start_rot = self.pose(start_q)
        goal = np.asarray(target.position, dtype=float)
        steps = max(1, int(np.ceil(np.linalg.norm(goal - start_pos) / self.step_length)))
        if target.rotation is not None:
            goal_rot = np.asarray(target.rotation, dtype=float)
        else:
            goal_rot = _turn_axis(start_rot, np.asarray(target.axis, dtype=float))
        rot0 = mink.SO3.from_matrix(start_rot)
        relative = (rot0.inverse() @ mink.SO3.from_matrix(goal_rot)).log()
        tasks = [self.frame_task, self.posture_task]
        full_posture = self.configuration.q.copy()
        full_posture[self._arm_qpos] = posture
        full_posture[self._finger_qpos] = 0.5 * opening
        self.posture_task.set_target(full_posture)
        cost = self.orientation_cost if target.orientation_cost is None else target.orientation_cost
        self.frame_task.set_orientation_cost(cost)
        self.limits[1].minimum_distance_from_collisions = (
            self.clearance if clearance is None else clearance
        )
        self._set(start_q, opening)
        path = [start_q.copy()]
        for k in range(1, steps + 1):
            fraction = k / steps
            position = start_pos + fraction * (goal - start_pos)
            rotation = rot0 @ mink.SO3.exp(fraction * relative)
            self.frame_task.set_target(mink.SE3.from_rotation_and_translation(rotation, position))
            for _ in range(self.iterations if k < steps else 4 * self.iterations):
                velocity = mink.solve_ik(
                    self.configuration, tasks, 1.0, self.solver, damping=1e-3, limits=self.limits
                )
                velocity[self._finger_dof] = 0.0
                self.configuration.integrate_inplace(velocity, 1.0)
            path.append(self.configuration.q[self._arm_qpos].copy())
        # The limit works on a linearised distance; where its large steps cut a corner, the
        # line ends at its last point that keeps the clearance.
        wanted = self.limits[1].minimum_distance_from_collisions - CLEARANCE_TOLERANCE
        if self.clearance_of(path[-1], opening) < wanted:
            while len(path) > 2 and self.clearance_of(path[-2], opening) < wanted:
                path.pop()
            good, bad = path[-2], path.pop()
            low, high = 0.0, 1.0  # bisect the last step for the point at the clearance
            for _ in range(6):
                middle = 0.5 * (low + high)
                if self.clearance_of(good + middle * (bad - good), opening) >= wanted:
                    low = middle
                else:
                    high = middle
            path.append(good + low * (bad - good))
        final = np.array(path)
        reached, _ = self.pose(final[-1])
        return final, float(np.linalg.norm(reached - goal))
