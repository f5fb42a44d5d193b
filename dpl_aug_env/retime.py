"""How fast a recorded motion could physically go: time-optimal retiming with TOPP-RA.

A demonstration fixes a path through joint space and a timing along it. The fastest timing of the
same path that keeps every joint under its velocity and acceleration limits, from rest to rest,
is the time-optimal path parametrisation (Pham & Pham, "A New Approach to Time-Optimal Path
Parameterization Based on Reachability Analysis", IEEE T-RO 34(3), 2018), computed here by
`toppra <https://github.com/hungpham2511/toppra>`_ (``pip install 'dpl-aug-env[retime]'``).

Its duration against the demonstration's is the largest uniform speed-up the path allows, and
its time per waypoint segment says where the limits bind (slow) and where the motion is free
(fast): the baseline for per-segment time scaling of augmented data.

The path is the commanded joint targets (the dataset's actions), interpolated by a cubic spline
through the waypoints. Where the arm holds still the path has no length, and the time-optimal
timing spends no time there: the gripper's closing and opening are not timed, so the speed-up
is an upper bound on what a whole task could run at.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dpl_aug_env.smoothing.base import MissingDependencyError
from dpl_aug_env.validation import check_positive_int

INSTALL_HINT = "pip install 'dpl-aug-env[retime]' (or: pip install toppra)"
"""How to install the optional dependency of this module."""
STILL_TOLERANCE = 1e-6
"""Largest joint change [rad] over a waypoint segment counted as holding still."""


@dataclass(frozen=True)
class TimeOptimalTiming:
    """The time-optimal timing of a waypoint path.

    Attributes
    ----------
    waypoint_times : numpy.ndarray
        (n,) time [s] at which the time-optimal motion passes each waypoint; the first is 0.
    duration : float
        Time-optimal duration [s], rest to rest (``waypoint_times[-1]``).
    original_duration : float
        The recorded duration [s]: ``(n - 1) * period``.
    """

    waypoint_times: np.ndarray
    duration: float
    original_duration: float

    @property
    def speedup(self) -> float:
        """Original over time-optimal duration: the largest uniform speed-up of the path."""
        return self.original_duration / self.duration if self.duration > 0 else float("inf")

    @property
    def segment_durations(self) -> np.ndarray:
        """(n - 1,) time-optimal time [s] spent on each waypoint segment."""
        return np.diff(self.waypoint_times)


def _toppra():
    try:
        import toppra
    except ImportError as error:
        message = f"time-optimal retiming needs toppra: {INSTALL_HINT}"
        raise MissingDependencyError(message) from error
    return toppra


def _limit_vector(value: np.ndarray | float, n: int, name: str) -> np.ndarray:
    limit = np.asarray(value, dtype=float)
    if limit.ndim == 0:
        limit = np.full(n, float(limit))
    if limit.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {limit.shape}")
    if not (np.all(np.isfinite(limit)) and np.all(limit > 0)):
        raise ValueError(f"{name} must be finite and > 0, got {limit.tolist()}")
    return limit


def _grid_times(
    distinct: np.ndarray, vmax: np.ndarray, amax: np.ndarray, subdivisions: int
) -> np.ndarray:
    """Return TOPP-RA's times [s] at the grid points of a path without still segments.

    The grid has ``subdivisions`` points per segment and ends on the last waypoint, so that
    every ``subdivisions``-th time is a waypoint's.

    Raises
    ------
    ValueError
        When TOPP-RA finds no parametrisation, or stops on the path.
    """
    ta = _toppra()
    # Parametrise the path by its cumulative joint-space arc length (a well-scaled s).
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(distinct, axis=0), axis=1))])
    spline = ta.SplineInterpolator(s, distinct, bc_type="not-a-knot")
    grid = np.concatenate(
        [np.linspace(s[i], s[i + 1], subdivisions + 1)[:-1] for i in range(len(s) - 1)] + [s[-1:]]
    )
    constraints = [
        ta.constraint.JointVelocityConstraint(np.column_stack([-vmax, vmax])),
        ta.constraint.JointAccelerationConstraint(np.column_stack([-amax, amax])),
    ]
    solver = ta.algorithm.TOPPRA(constraints, spline, gridpoints=grid)
    _, sd, _ = solver.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise ValueError("TOPP-RA found no time parametrisation of this path under the limits")
    # Constant path acceleration on each grid interval: dt = 2 ds / (sd_i + sd_{i+1}).
    rate = sd[:-1] + sd[1:]
    if np.any(rate <= 0):
        raise ValueError("TOPP-RA stopped on the path (zero path speed inside it)")
    return np.concatenate([[0.0], np.cumsum(2.0 * np.diff(grid) / rate)])


def time_optimal_timing(
    waypoints: np.ndarray,
    period: float,
    velocity_max: np.ndarray | float,
    acceleration_max: np.ndarray | float,
    subdivisions: int = 4,
) -> TimeOptimalTiming:
    """Time-optimal timing of the path through ``waypoints`` under symmetric joint limits.

    Parameters
    ----------
    waypoints : numpy.ndarray
        (n, d) joint positions [rad], recorded every ``period``; n >= 2.
    period : float
        Recorded time between waypoints [s], > 0.
    velocity_max, acceleration_max : numpy.ndarray or float
        Per-joint limits (d,) [rad/s], [rad/s²], or one value for every joint; > 0.
    subdivisions : int
        TOPP-RA grid points per waypoint segment (>= 1); the waypoints are on the grid.

    Returns
    -------
    TimeOptimalTiming

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite waypoint, a bad period, limit or subdivision count, or
        when TOPP-RA finds no parametrisation.
    MissingDependencyError
        When toppra is not installed (the message says how to install it).
    """
    path = np.asarray(waypoints, dtype=float)
    if path.ndim != 2 or path.shape[0] < 2 or path.shape[1] < 1:
        raise ValueError(f"waypoints must have shape (n >= 2, d >= 1), got {path.shape}")
    if not np.all(np.isfinite(path)):
        raise ValueError("waypoints must be finite (found NaN or inf)")
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    check_positive_int(subdivisions, "subdivisions")
    n, d = path.shape
    vmax = _limit_vector(velocity_max, d, "velocity_max")
    amax = _limit_vector(acceleration_max, d, "acceleration_max")
    original = (n - 1) * float(period)

    # Still segments have no length to time: drop their repeated waypoints (they take no time).
    moving = np.max(np.abs(np.diff(path, axis=0)), axis=1) > STILL_TOLERANCE
    keep = np.concatenate([[True], moving])
    if not moving.any():
        return TimeOptimalTiming(np.zeros(n), 0.0, original)
    distinct = path[keep]  # at least two waypoints: the first and a moving one
    grid_times = _grid_times(distinct, vmax, amax, subdivisions)
    # A still waypoint is passed at the time of the waypoint before it.
    times = np.zeros(n)
    times[np.flatnonzero(keep)] = grid_times[::subdivisions]
    times = np.maximum.accumulate(times)
    return TimeOptimalTiming(times, float(times[-1]), original)


def _timing_row(timing: TimeOptimalTiming) -> dict[str, Any]:
    """Return an episode's durations [s], speed-up and the share of its slowest tenth."""
    segments = np.sort(timing.segment_durations)[::-1]
    tenth = max(1, len(segments) // 10)
    slowest = float(segments[:tenth].sum() / timing.duration) if timing.duration > 0 else None
    return {
        "duration_s": timing.original_duration,
        "time_optimal_s": timing.duration,
        "speedup": timing.speedup,
        "slowest_segment_fraction": slowest,
    }


def dataset_time_optimal(
    dataset_id: str,
    root=None,
    *,
    max_episodes: int | None = None,
    subdivisions: int = 4,
) -> dict:
    """Time-optimal timing of every episode's arm path in a dataset of :mod:`dpl_aug_env.data`.

    The path of an episode is its commanded arm joint targets (the first 8 action entries, at
    the dataset period); the limits are the arm's (:func:`dpl_aug_env.robot.arm_limits`).

    Parameters
    ----------
    dataset_id : str
        The dataset id under ``root``.
    root : path, optional
        The datasets directory (as :func:`dpl_aug_env.data.open_dataset`).
    max_episodes : int, optional
        Only the first ``max_episodes`` episodes (in recorded order).
    subdivisions : int
        As :func:`time_optimal_timing`.

    Returns
    -------
    dict
        ``dataset_id``, ``period_s``, ``episodes``, ``limits`` (the arm's ``velocity_max``
        [rad/s] and ``acceleration_max`` [rad/s²] per joint), ``per_episode`` (``episode_id``,
        ``seed``, ``duration_s``, ``time_optimal_s``, ``speedup``, ``slowest_segment_fraction``:
        the share of the time-optimal duration spent on the tenth of the segments where the
        limits bind most) and ``speedup_quantiles`` (min, 10 %, median, 90 %, max).

    Raises
    ------
    DatasetError
        For a missing dataset, one not written by this package, or one without actions.
    ValueError
        For a bad ``max_episodes``.
    """
    from dpl_aug_env.data.store import (
        DatasetError,
        episode_metadata,
        open_dataset,
        package_metadata,
    )
    from dpl_aug_env.robot import N_ARM_JOINTS, arm_limits

    if max_episodes is not None:
        check_positive_int(max_episodes, "max_episodes")
    dataset = open_dataset(dataset_id, root)
    period = float(package_metadata(dataset)["dataset_period"])
    limits = arm_limits()
    metas = episode_metadata(dataset)
    count = len(metas) if max_episodes is None else min(max_episodes, len(metas))
    rows = []
    for index, (episode, meta) in enumerate(zip(dataset.iterate_episodes(), metas, strict=True)):
        if index >= count:
            break
        actions = np.asarray(episode.actions, dtype=float)
        if actions.ndim != 2 or actions.shape[1] < N_ARM_JOINTS or len(actions) < 2:
            raise DatasetError(
                f"episode {index} of {dataset_id!r} has actions of shape {actions.shape}; "
                f"expected (T >= 2, >= {N_ARM_JOINTS}) joint targets"
            )
        timing = time_optimal_timing(
            actions[:, :N_ARM_JOINTS], period, limits.velocity_max, limits.acceleration_max,
            subdivisions=subdivisions,
        )  # fmt: skip
        rows.append({"episode_id": index, "seed": meta.get("seed"), **_timing_row(timing)})
    speedups = np.array([row["speedup"] for row in rows])
    return {
        "dataset_id": dataset_id,
        "period_s": period,
        "episodes": len(rows),
        "limits": {
            "velocity_max": limits.velocity_max.tolist(),
            "acceleration_max": limits.acceleration_max.tolist(),
        },
        "per_episode": rows,
        "speedup_quantiles": dict(
            zip(
                ("min", "p10", "median", "p90", "max"),
                np.quantile(speedups, [0.0, 0.1, 0.5, 0.9, 1.0]).tolist(),
                strict=True,
            )
        ),
    }
