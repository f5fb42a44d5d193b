"""Damped-least-squares inverse kinematics of the arm on MuJoCo's Jacobians."""

from __future__ import annotations

import mujoco
import numpy as np

from dpl_aug_env.robot import ARM_JOINT_NAMES


def _rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation vector taking ``current`` to ``target`` (both 3x3), in the world frame [rad]."""
    quat_target = np.empty(4)
    quat_current = np.empty(4)
    mujoco.mju_mat2Quat(quat_target, target.reshape(-1))
    mujoco.mju_mat2Quat(quat_current, current.reshape(-1))
    quat_current_inv = np.empty(4)
    mujoco.mju_negQuat(quat_current_inv, quat_current)
    difference = np.empty(4)
    mujoco.mju_mulQuat(difference, quat_target, quat_current_inv)
    velocity = np.empty(3)
    mujoco.mju_quat2Vel(velocity, difference, 1.0)
    return velocity


class ArmIK:
    """Inverse kinematics of a site on the arm by damped least squares.

    The solver runs on its own ``MjData``, so it never disturbs a simulation in progress.

    Parameters
    ----------
    model : mujoco.MjModel
        A model that contains the arm of ``robot.xml``.
    site : str
        The site to place (default: the gripper's pinch point).
    damping : float
        Damping of the least-squares step [m], trading accuracy for robustness near
        singularities.
    rotation_weight : float
        Weight of the orientation error against the position error [m/rad].
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site: str = "pinch",
        damping: float = 0.03,
        rotation_weight: float = 0.25,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if self.site_id < 0:
            raise ValueError(f"site {site!r} not found in the model")
        joint_ids = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINT_NAMES
        ]
        self.qpos_index = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self.dof_index = np.array([model.jnt_dofadr[j] for j in joint_ids])
        self.lower = model.jnt_range[joint_ids, 0].copy()
        self.upper = model.jnt_range[joint_ids, 1].copy()
        self.damping = damping
        self.rotation_weight = rotation_weight
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def forward(self, arm_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the site's position (3,) [m] and rotation matrix (3, 3) for joint angles (8,)."""
        self.data.qpos[self.qpos_index] = arm_q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        return (
            self.data.site_xpos[self.site_id].copy(),
            self.data.site_xmat[self.site_id].reshape(3, 3).copy(),
        )

    def solve(
        self,
        position: np.ndarray,
        rotation: np.ndarray | None,
        initial: np.ndarray,
        posture: np.ndarray | None = None,
        posture_weight: float = 0.02,
        iterations: int = 60,
        tolerance: float = 1e-4,
    ) -> tuple[np.ndarray, float]:
        """Find joint angles that put the site at ``position`` with ``rotation``.

        Parameters
        ----------
        position : numpy.ndarray
            Target position (3,) [m].
        rotation : numpy.ndarray or None
            Target rotation matrix (3, 3); or a unit vector (3,), the world direction the
            site's z axis must point along, leaving the rotation about it free; or None,
            which leaves the orientation free.
        initial : numpy.ndarray
            Starting joint angles (8,) [rad].
        posture : numpy.ndarray, optional
            Joint angles (8,) [rad] the null-space step pulls towards.
        posture_weight : float
            Gain of the null-space pull [1/iteration].
        iterations : int
            Maximum number of Gauss-Newton steps.
        tolerance : float
            Stop when the weighted task error falls below this [m].

        Returns
        -------
        q : numpy.ndarray
            Joint angles (8,) [rad], within the joint ranges.
        error : float
            Remaining weighted task error [m].
        """
        q = np.clip(np.asarray(initial, dtype=float).copy(), self.lower, self.upper)
        error_norm = np.inf
        for _ in range(iterations):
            site_pos, site_rot = self.forward(q)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site_id)
            jac_p = self._jacp[:, self.dof_index]
            if rotation is None:
                jac = jac_p
                error = position - site_pos
            elif rotation.shape == (3,):
                axis = site_rot[:, 2]
                free = np.eye(3) - np.outer(rotation, rotation)
                jac = np.vstack(
                    [jac_p, self.rotation_weight * free @ self._jacr[:, self.dof_index]]
                )
                error = np.concatenate(
                    [position - site_pos, self.rotation_weight * np.cross(axis, rotation)]
                )
            else:
                jac = np.vstack([jac_p, self.rotation_weight * self._jacr[:, self.dof_index]])
                error = np.concatenate(
                    [
                        position - site_pos,
                        self.rotation_weight * _rotation_error(rotation, site_rot),
                    ]
                )
            error_norm = float(np.linalg.norm(error))
            if error_norm < tolerance:
                break
            gram = jac @ jac.T + (self.damping**2) * np.eye(jac.shape[0])
            step = jac.T @ np.linalg.solve(gram, error)
            if posture is not None:
                pinv = jac.T @ np.linalg.solve(gram, jac)
                step += posture_weight * (np.eye(len(q)) - pinv) @ (posture - q)
            q = np.clip(q + step, self.lower, self.upper)
        return q, error_norm
