"""Wrappers that join the environment to a smoother.

:class:`SpeedSmoothingWrapper` plays waypoints at a speed multiplier and smooths them tick by tick
(the paper's MPC or any other smoother of :mod:`dpl_aug_env.smoothing`); a
:class:`SpeedGovernor` gives it a speed per step instead (per-segment time scaling).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dpl_aug_env.validation import SPEED_RANGE
from dpl_aug_env.wrappers.governor import SpeedGovernor
from dpl_aug_env.wrappers.speed_smoothing import (
    TICK_LOG_KEYS,
    SpeedSmoothingWrapper,
    make_smoothed_env,
)


def stack_tick_logs(logs: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate the ``info["ticks"]`` logs of several steps along time.

    Parameters
    ----------
    logs : sequence of dict
        Per-step logs with the keys :data:`TICK_LOG_KEYS`, in step order.

    Returns
    -------
    dict of numpy.ndarray
        The same keys, each array of length ``sum(n_ticks)`` along its first axis.

    Raises
    ------
    ValueError
        If ``logs`` is empty or a log lacks a key.
    """
    if not logs:
        raise ValueError("no tick logs to stack")
    for i, log in enumerate(logs):
        missing = [key for key in TICK_LOG_KEYS if key not in log]
        if missing:
            raise ValueError(f"tick log {i} lacks {missing}")
    return {key: np.concatenate([log[key] for log in logs]) for key in TICK_LOG_KEYS}


__all__ = [
    "SPEED_RANGE",
    "TICK_LOG_KEYS",
    "SpeedGovernor",
    "SpeedSmoothingWrapper",
    "make_smoothed_env",
    "stack_tick_logs",
]
