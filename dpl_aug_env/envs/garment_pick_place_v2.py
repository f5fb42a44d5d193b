"""``GarmentPickPlace-v2``: v1's task with a gripper that squeezes hard enough to keep the cloth.

v1's gripper squeezes with at most 8 N. The cloth's contact layer is 13 mm thick and lies
mostly flat, so the pads often close on it only a few millimetres from their tips; squeezed
there with 8 N, the cloth works its way out of the pads on the way to the basket, and the
demonstrator, with the simulator's state, succeeds on 86 % of v1's seeds 0-299 (README,
"v1's default against the goals"). Seven changes of its motion did not make those holds rarer or
its success higher (``benchmarks/grasp_variants.py``); with the same motion and a grip of up to
20 N it succeeds on 95 of the development seeds 4000-4099 against v1's 88
(``benchmarks/grasp_physics.py``). v2 is v1 with that grip (:class:`GripperPhysics`); everything
else (what is drawn per reset, the camera, the time bases, the reward, success, the spaces) is
v1's, and v1 stays registered unchanged so that its figures stay reproducible.

The firmer grip is not better for every policy: squeezed with up to 20 N, a single layer can
slip out from between the pads as they close. The demonstrator checks each close and grasps
again; a SARNN trained on v2's demonstrations succeeds less often on v2 than v1's SARNN on v1
(README, the SARNN section), so v1 stays the default env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

V1_GRIP_FORCE = 8.0
"""v1's (and v0's) largest squeeze of the gripper (``robot.xml``, ``gripper`` actuator) [N]."""


@dataclass(frozen=True)
class GripperPhysics:
    """How hard v2's gripper squeezes.

    Attributes
    ----------
    force_limit : float
        Largest force of the gripper's position actuator [N] (its ``forcerange`` is
        ``[-force_limit, force_limit]``; v1: 8). The actuator's gain is v1's, 3000 N/m on each
        finger's travel: closed on a single layer of the cloth (12 mm between the pads) it
        squeezes with 18 N, on a fold with the limit.
    """

    force_limit: float = 20.0

    def __post_init__(self) -> None:
        value = self.force_limit
        if not (
            isinstance(value, int | float)
            and not isinstance(value, bool)
            and math.isfinite(value)
            and 0 < value <= 200
        ):
            raise ValueError(f"force_limit must be a force in (0, 200] N, got {value!r}")


class GarmentPickPlaceV2Env(GarmentPickPlaceV1Env):
    """v1's task (:class:`GarmentPickPlaceV1Env`) with a firmer gripper.

    Parameters
    ----------
    gripper : GripperPhysics, optional
        The gripper's force limit (default 20 N).
    **kwargs
        Those of :class:`GarmentPickPlaceV1Env` (``variation``, ``camera``, ``config``,
        ``obs_mode``, ...).
    """

    def __init__(self, gripper: GripperPhysics | None = None, **kwargs: Any) -> None:
        gripper = gripper or GripperPhysics()
        if not isinstance(gripper, GripperPhysics):
            raise ValueError(f"gripper must be a GripperPhysics, got {type(gripper).__name__}")
        self.gripper = gripper
        super().__init__(**kwargs)
        limit = float(gripper.force_limit)
        self.model.actuator_forcerange[self._gripper_actuator] = np.array([-limit, limit])


__all__ = ["V1_GRIP_FORCE", "GarmentPickPlaceV2Env", "GripperPhysics"]
