"""The robot's joint names and limits, read from its MJCF file (no MuJoCo import needed).

``dpl_aug_env/assets/robot.xml`` is the single source of the arm's limits: position ranges are
the joints' ``range``, torque limits their ``actuatorfrcrange``, and velocity and acceleration
limits the ``<custom>`` numerics ``arm_velocity_limit`` and ``arm_acceleration_limit``. The
smoothers read their bounds from :func:`arm_limits`; the environment reads the same file.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROBOT_XML = Path(__file__).resolve().parent / "assets" / "robot.xml"

ARM_JOINT_NAMES: tuple[str, ...] = (
    "j1_shoulder_pitch",
    "j2_shoulder_roll",
    "j3_upper_arm_yaw",
    "j4_elbow",
    "j5_forearm_yaw",
    "j6_wrist_pitch",
    "j7_wrist_yaw",
    "j8_wrist_roll",
)
"""The 8 arm joints, shoulder side first."""

N_ARM_JOINTS = len(ARM_JOINT_NAMES)
PAPER_MPC_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 4)
"""Indices of the five shoulder-side joints the paper smooths with MPC."""

GRIPPER_JOINT_NAMES: tuple[str, str] = ("finger_left", "finger_right")
GRIPPER_OPENING_RANGE: tuple[float, float] = (0.0, 0.12)
"""Range of the gripper opening, the distance between the finger pads [m]."""


@dataclass(frozen=True)
class ArmLimits:
    """Limits of the arm joints, each an array of shape (8,), shoulder side first.

    Attributes
    ----------
    position_min, position_max : numpy.ndarray
        Joint position range [rad].
    velocity_max : numpy.ndarray
        Joint speed limit, symmetric [rad/s].
    acceleration_max : numpy.ndarray
        Joint acceleration limit, symmetric [rad/s^2].
    torque_max : numpy.ndarray
        Joint torque limit, symmetric, gravity compensation included [N m].
    """

    position_min: np.ndarray
    position_max: np.ndarray
    velocity_max: np.ndarray
    acceleration_max: np.ndarray
    torque_max: np.ndarray

    def select(self, joints: tuple[int, ...] | list[int]) -> ArmLimits:
        """Return the limits of a subset of joints (indices into :data:`ARM_JOINT_NAMES`)."""
        index = np.asarray(joints, dtype=int)
        return ArmLimits(*(getattr(self, f)[index].copy() for f in self.__dataclass_fields__))


def _floats(text: str | None, what: str) -> np.ndarray:
    if text is None:
        raise ValueError(f"{ROBOT_XML}: {what} is missing")
    return np.array([float(v) for v in text.split()], dtype=float)


@functools.cache
def _parse(path: Path) -> ArmLimits:
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.iter("joint") if j.get("name")}
    numerics = {n.get("name"): n for n in root.iter("numeric")}
    ranges, torques = [], []
    for name in ARM_JOINT_NAMES:
        if name not in joints:
            raise ValueError(f"{path}: arm joint {name!r} is missing")
        ranges.append(_floats(joints[name].get("range"), f"range of {name}"))
        torques.append(_floats(joints[name].get("actuatorfrcrange"), f"actuatorfrcrange of {name}"))
    position = np.array(ranges)
    limits = ArmLimits(
        position_min=position[:, 0],
        position_max=position[:, 1],
        velocity_max=_floats(numerics["arm_velocity_limit"].get("data"), "arm_velocity_limit"),
        acceleration_max=_floats(
            numerics["arm_acceleration_limit"].get("data"), "arm_acceleration_limit"
        ),
        torque_max=np.array(torques)[:, 1],
    )
    for field in limits.__dataclass_fields__:
        value = getattr(limits, field)
        if value.shape != (N_ARM_JOINTS,):
            raise ValueError(f"{path}: {field} has shape {value.shape}, expected ({N_ARM_JOINTS},)")
        value.setflags(write=False)
    return limits


def arm_limits() -> ArmLimits:
    """Return the arm's joint limits as declared in ``assets/robot.xml``.

    Returns
    -------
    ArmLimits
        Read-only arrays of shape (8,); use :meth:`ArmLimits.select` for a subset.
    """
    return _parse(ROBOT_XML)
