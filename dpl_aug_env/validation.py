"""Checks of the values users pass in, one home each, with errors that name the valid range.

The library raises ``ValueError`` from these; the ``dpl-aug`` command turns the same checks into
argument errors (:mod:`dpl_aug_env.cli.args`).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

SPEED_RANGE = (0.25, 8.0)
"""Speed multipliers s the package plays a motion at: a waypoint lasts Δt/s, from 4 Δt to Δt/8."""


def check_speed(speed: Any) -> float:
    """Return ``speed`` as a float in :data:`SPEED_RANGE`, or raise ``ValueError``."""
    if (
        isinstance(speed, bool)
        or not isinstance(speed, numbers.Real)
        or not math.isfinite(speed)
        or not SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]
    ):
        raise ValueError(
            f"speed must be a real number in [{SPEED_RANGE[0]}, {SPEED_RANGE[1]}], got {speed!r}"
        )
    return float(speed)


def check_positive_int(value: Any, name: str) -> int:
    """Return ``value`` if it is an int >= 1 (not a bool), else raise ``ValueError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    return int(value)


def check_positive_float(value: Any, name: str) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise ``ValueError`` naming it."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


__all__ = ["SPEED_RANGE", "check_positive_float", "check_positive_int", "check_speed"]
