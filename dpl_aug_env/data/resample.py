"""Resampling an executed motion to the dataset period.

Why resample: a dataset is a sequence of (image, joints) at one fixed period, the dataset period
T_d (0.1 s by default, the paper's 10 Hz). A policy trained on it predicts one such step at a time,
so the period of the data *is* the speed of the learned motion. A motion executed at speed ``s``
through :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` delivers an observation every
``Δt / s`` of simulated time (50 ms at 2x); keeping the observations that fall on the grid
``0, T_d, 2 T_d, ...`` stores the *fast* motion at 10 Hz, and a policy trained on it moves fast
natively (DESIGN.md, "Data flow").

How: every dataset frame is a real observation, never an interpolated one. When
``m = T_d / (Δt / s)`` is a whole number (:func:`observations_per_dataset_period`), the grid
instants ``j T_d`` are observation instants and the dataset keeps every m-th observation (every
2nd at 2x, every 3rd at 3x, each one at 1x). Selection is by simulated time, not by step count
(:func:`grid_indices`), because at a speed whose waypoint period is not a whole number of
control ticks (3x: 6.67 ticks of 5 ms) the wrapper runs steps of 6 or 7 ticks and only every
third observation lands exactly on the 100 ms grid. At any other speed (1.5x: a step every
66.7 ms) the grid instants fall inside steps; since ``T_d`` is a whole number of control ticks,
each of them is the end of a tick, and the wrapper observes the env there
(:class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`'s ``capture_period``): the dataset frames
are those captures. Either way the joints of a dataset frame are the ``agent_pos`` measured at
the instant of its image, so images and joints stay consistent, as the paper asks of augmented
data.

The executed motion between grid instants is not lost: the collector stores the wrapper's dense
per-tick log (setpoints and measured joints every control tick) in the episode's ``infos``.
"""

from __future__ import annotations

import math

import numpy as np

_RATIO_TOLERANCE = 1e-6


def observations_per_dataset_period(
    dataset_period: float, policy_period: float, speed: float, control_period: float
) -> int | None:
    """Return m, the observations per dataset period, or None when it is not a whole number.

    None means the grid instants fall between the wrapper's steps (1.5x: a step every 66.7 ms
    on a 100 ms grid): the collector then records through the wrapper's ``capture_period``,
    an observation taken at the control tick of each grid instant.

    Parameters
    ----------
    dataset_period, policy_period, speed, control_period : float
        As :func:`frames_per_dataset_period`.

    Raises
    ------
    ValueError
        If a value is not a positive finite number, or if the dataset period is not a whole
        number of control ticks (no tick would fall on the grid).
    """
    for name, value in (
        ("dataset_period", dataset_period),
        ("policy_period", policy_period),
        ("speed", speed),
        ("control_period", control_period),
    ):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not (math.isfinite(value) and value > 0)
        ):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    ticks = dataset_period / control_period
    if abs(ticks - round(ticks)) > _RATIO_TOLERANCE * max(1.0, ticks):
        raise ValueError(
            f"dataset_period ({dataset_period} s) must be a whole number of control periods "
            f"({control_period} s)"
        )
    ratio = dataset_period * speed / policy_period
    m = round(ratio)
    if m < 1 or abs(ratio - m) > _RATIO_TOLERANCE * max(1.0, ratio):
        return None
    return m


def frames_per_dataset_period(
    dataset_period: float, policy_period: float, speed: float, control_period: float
) -> int:
    """Return m, the number of observations per dataset period, after checking it is whole.

    Parameters
    ----------
    dataset_period : float
        Period of the dataset T_d [s].
    policy_period : float
        The env's policy period Δt (one waypoint at speed 1) [s].
    speed : float
        Speed multiplier s; an observation arrives every ``policy_period / speed`` [s].
    control_period : float
        The env's control period Δk [s]; the dataset period must be a whole number of ticks.

    Returns
    -------
    int
        ``m = dataset_period * speed / policy_period`` (>= 1).

    Raises
    ------
    ValueError
        If a value is not a positive finite number, if ``m`` is not a whole number >= 1 (some
        dataset frames would fall between two rendered frames), or if the dataset period is not
        a whole number of control ticks.
    """
    m = observations_per_dataset_period(dataset_period, policy_period, speed, control_period)
    if m is None:
        ratio = dataset_period * speed / policy_period
        raise ValueError(
            f"at speed {speed} an observation arrives every {policy_period / speed:.6g} s, which "
            f"does not divide the dataset period {dataset_period} s ({ratio:.4g} observations "
            "per dataset period); every dataset frame must be a rendered frame, so choose "
            f"speed = k * {policy_period / dataset_period:.6g} for a whole k >= 1 "
            "(e.g. 1, 2, 3, 4 with the default periods) or another dataset period"
        )
    return m


def grid_indices(times: np.ndarray, period: float, tolerance: float) -> np.ndarray:
    """Return the indices of the samples that lie on the grid ``0, period, 2 period, ...``.

    Parameters
    ----------
    times : numpy.ndarray
        Sample instants, shape (n,) [s], non-decreasing, the first one at 0 (the reset).
    period : float
        Grid period [s] (the dataset period).
    tolerance : float
        Largest distance between a grid instant and its sample [s]; half a control period
        absorbs the rounding of simulated time.

    Returns
    -------
    numpy.ndarray
        int64, shape (k,): for each grid instant ``j period`` with ``j period <= times[-1]``
        (up to the tolerance), the index of the sample at that instant. The motion after the
        last grid instant (less than one period) has no dataset frame.

    Raises
    ------
    ValueError
        If the times are not a non-empty non-decreasing 1-D array starting at 0, or if a grid
        instant has no sample within the tolerance.
    """
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"times must be a non-empty 1-D array, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("times must be finite")
    if np.any(np.diff(t) < 0):
        raise ValueError("times must be non-decreasing")
    if not (period > 0 and tolerance >= 0 and tolerance < period / 2):
        raise ValueError(
            f"need period > 0 and 0 <= tolerance < period / 2, got {period}, {tolerance}"
        )
    if abs(t[0]) > tolerance:
        raise ValueError(f"the first sample must be at t = 0 (the reset), got {t[0]} s")
    count = math.floor((t[-1] + tolerance) / period) + 1
    instants = np.arange(count) * period
    after = np.clip(np.searchsorted(t, instants), 0, t.size - 1)
    before = np.clip(after - 1, 0, t.size - 1)
    nearest = np.where(np.abs(t[before] - instants) <= np.abs(t[after] - instants), before, after)
    error = np.abs(t[nearest] - instants)
    if np.any(error > tolerance):
        j = int(np.argmax(error > tolerance))
        raise ValueError(
            f"no sample within {tolerance} s of the grid instant {instants[j]:.6g} s (nearest at "
            f"{t[nearest[j]]:.6g} s): the sample period does not divide the grid period"
        )
    return nearest.astype(np.int64)
