"""The MuJoCo environments and the scripted demonstrator.

* :class:`GarmentPickPlaceEnv` (``dpl_aug_env/GarmentPickPlace-v0``) and its configuration
  dataclasses :class:`GarmentPickPlaceConfig`, :class:`RewardConfig`, :class:`GarmentConfig`;
* :class:`GarmentPickPlaceV1Env` (``dpl_aug_env/GarmentPickPlace-v1``), with what it draws per
  reset (:class:`TaskVariation`) and its camera (:class:`HeadCamera`);
* :class:`ScriptedDemonstrator`, the privileged-state expert that stands in for teleoperation;
* :class:`ArmIK`, damped-least-squares inverse kinematics of the arm.
"""

from dpl_aug_env.envs.expert import ScriptedDemonstrator
from dpl_aug_env.envs.garment_pick_place import (
    HOME_POSTURE,
    OBS_MODES,
    GarmentPickPlaceConfig,
    GarmentPickPlaceEnv,
    RewardConfig,
)
from dpl_aug_env.envs.garment_pick_place_v1 import (
    GarmentPickPlaceV1Env,
    HeadCamera,
    TaskVariation,
)
from dpl_aug_env.envs.kinematics import ArmIK
from dpl_aug_env.envs.scene import GarmentConfig

__all__ = [
    "HOME_POSTURE",
    "OBS_MODES",
    "ArmIK",
    "GarmentConfig",
    "GarmentPickPlaceConfig",
    "GarmentPickPlaceEnv",
    "GarmentPickPlaceV1Env",
    "HeadCamera",
    "RewardConfig",
    "ScriptedDemonstrator",
    "TaskVariation",
]
