"""Per-segment time scaling: a speed for each step, from the waypoint it goes to.

A uniform speed-up plays every part of a motion equally faster, so the part that already asks
the most of a joint reaches its limits first while the free stretches could go faster still.
:class:`SpeedGovernor` chooses each step's speed instead: as fast as ``max_speed`` in free
motion, slower where a joint would move fast, and at ``gripper_speed`` while the hand closes or
opens (the fingers and the cloth take their physical time whatever the speed).

Step ``k`` goes from waypoint ``q_{k-1}`` to ``q_k``; played at speed ``s`` it lasts ``Δt / s``
and asks joint ``i`` for a mean velocity ``|q_k,i - q_{k-1},i| s / Δt``. The governor takes the
highest ``s`` in ``[min_speed, max_speed]`` at which no joint's mean velocity exceeds
``velocity_fraction`` of its limit, then caps it at ``gripper_speed`` when the gripper target
moves by more than ``gripper_tolerance``. :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`
applies it before each step (its ``governor`` argument) through
:meth:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper.set_speed`, which keeps the time executed
exact; the smoother then bounds velocity and acceleration tick by tick as at any speed.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dpl_aug_env.robot import N_ARM_JOINTS
from dpl_aug_env.validation import check_speed


@dataclass(frozen=True)
class SpeedGovernor:
    """How fast to play each step (see the module notes).

    Attributes
    ----------
    max_speed : float
        Speed of free motion (the wrapper's speed range).
    min_speed : float
        Slowest speed a step is played at, <= ``max_speed``.
    velocity_fraction : float
        Share of each joint's velocity limit a step's mean velocity may reach, in (0, 1].
    gripper_speed : float or None
        Highest speed of a step whose gripper target moves (in ``[min_speed, max_speed]``);
        None: the gripper sets no limit.
    gripper_tolerance : float
        Change of the gripper target [m] below which the gripper counts as still (>= 0).
    """

    max_speed: float
    min_speed: float = 1.0
    velocity_fraction: float = 0.5
    gripper_speed: float | None = 1.0
    gripper_tolerance: float = 0.002

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_speed", check_speed(self.max_speed))
        object.__setattr__(self, "min_speed", check_speed(self.min_speed))
        if self.min_speed > self.max_speed:
            raise ValueError(
                f"min_speed ({self.min_speed:g}) must not exceed max_speed ({self.max_speed:g})"
            )
        if not (_is_real(self.velocity_fraction) and 0.0 < self.velocity_fraction <= 1.0):
            raise ValueError(f"velocity_fraction must be in (0, 1], got {self.velocity_fraction!r}")
        if self.gripper_speed is not None:
            speed = check_speed(self.gripper_speed)
            if not self.min_speed <= speed <= self.max_speed:
                raise ValueError(
                    f"gripper_speed must be None or in [min_speed, max_speed] = "
                    f"[{self.min_speed:g}, {self.max_speed:g}], got {speed:g}"
                )
            object.__setattr__(self, "gripper_speed", speed)
        if not (_is_real(self.gripper_tolerance) and self.gripper_tolerance >= 0):
            raise ValueError(
                f"gripper_tolerance must be a number >= 0 [m], got {self.gripper_tolerance!r}"
            )

    @classmethod
    def coerce(cls, value: SpeedGovernor | Mapping[str, Any]) -> SpeedGovernor:
        """Return ``value`` as a governor (a mapping gives the keyword arguments).

        Raises
        ------
        ValueError
            For another type, unknown keys or a bad value.
        """
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            unknown = set(value) - set(cls.__dataclass_fields__)
            if unknown:
                raise ValueError(
                    f"unknown governor settings {sorted(unknown)}; valid: "
                    f"{list(cls.__dataclass_fields__)}"
                )
            return cls(**value)
        raise ValueError(f"governor must be a SpeedGovernor or a mapping, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain values (JSON-ready; :meth:`coerce` reads them back)."""
        return asdict(self)

    def speed(
        self,
        previous: np.ndarray,
        waypoint: np.ndarray,
        velocity_limit: np.ndarray,
        policy_period: float,
    ) -> float:
        """Return the speed of the step from ``previous`` to ``waypoint``.

        Parameters
        ----------
        previous, waypoint : numpy.ndarray
            (9,): 8 arm joints [rad] and the gripper target [m]; the step's start and end.
        velocity_limit : numpy.ndarray
            (8,) joint speed limits [rad/s], > 0.
        policy_period : float
            Δt, one waypoint's duration at speed 1 [s].

        Returns
        -------
        float
            In ``[min_speed, max_speed]``.
        """
        demand = np.abs(waypoint[:N_ARM_JOINTS] - previous[:N_ARM_JOINTS]) / velocity_limit
        worst = float(demand.max())
        speed = self.max_speed
        if worst > 0:
            speed = min(speed, self.velocity_fraction * policy_period / worst)
        if (
            self.gripper_speed is not None
            and abs(float(waypoint[N_ARM_JOINTS] - previous[N_ARM_JOINTS])) > self.gripper_tolerance
        ):
            speed = min(speed, self.gripper_speed)
        return max(self.min_speed, speed)


def _is_real(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)
