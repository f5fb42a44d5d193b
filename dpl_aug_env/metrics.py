"""Motion metrics of a joint trajectory: speed, acceleration, jerk, smoothness, tracking, task time.

Every figure comes from joint angles sampled at a constant period ``dt`` (the control period,
5 ms, for the dense log of :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`), differentiated
by one scheme for every condition (:func:`derivatives`): second-order central differences in the
interior and second-order one-sided differences at the two ends (``numpy.gradient`` with
``edge_order=2``), applied three times: θ → θ̇ → θ̈ → θ⃛. Finite differences of a sampled signal
depend on the sampling period, jerk most of all (a velocity step becomes an acceleration spike of
height Δv/dt), so compare conditions at the same ``dt``.

The paper's Table I reports the mean absolute joint velocity, acceleration and jerk of the
executed motion: :func:`motion_metrics` gives them per joint and averaged over a set of joints
(the mean over joints of each joint's time average, i.e. the mean over every sample and joint).

Smoothness of the joint-space speed ``‖θ̇(t)‖`` (the Euclidean norm over the chosen joints):

- SPARC, the spectral arc length of Balasubramanian et al., "On the analysis of movement
  smoothness", J. NeuroEng. Rehabil. 12:112 (2015): the negative arc length of the normalised
  Fourier magnitude spectrum up to an adaptive cut-off (amplitude threshold 0.05, at most
  10 Hz, zero-padding to 2^(ceil(log2 N) + 4) points). More negative is less smooth; a single
  minimum-jerk bump scores about -1.41 whatever its duration and amplitude.
- LDLJ, the log dimensionless jerk (same paper): ``-ln(T³ / v_peak² ∫ |d²‖θ̇‖/dt²|² dt)``,
  duration- and amplitude-free; a minimum-jerk bump scores ``-ln(720 / 1.875²) = -5.32``.

This module needs only numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

SPARC_CUTOFF_HZ = 10.0
"""Highest frequency SPARC considers [Hz] (Balasubramanian et al. 2015)."""
SPARC_AMPLITUDE_THRESHOLD = 0.05
"""Normalised spectral magnitude below which SPARC's adaptive cut-off stops [-]."""
SPARC_PAD_LEVEL = 4
"""Zero-padding of SPARC's FFT: 2^(ceil(log2 N) + this) points."""


def _as_trajectory(position: ArrayLike, name: str = "position") -> FloatArray:
    array = np.asarray(position, dtype=float)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise ValueError(f"{name} must have shape (T,) or (T, n_joints), got {array.shape}")
    if array.shape[0] < 3:
        raise ValueError(f"{name} needs at least 3 samples to differentiate, got {array.shape[0]}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or inf")
    return array


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite sampling period > 0 [s], got {dt}")
    return dt


def derivatives(position: ArrayLike, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Velocity, acceleration and jerk of a sampled trajectory, by the module's one scheme.

    Parameters
    ----------
    position : array_like, shape (T,) or (T, n_joints)
        Joint angles [rad] at ``t = 0, dt, 2 dt, ...``; T ≥ 3.
    dt : float
        Sampling period [s].

    Returns
    -------
    velocity, acceleration, jerk : numpy.ndarray, shape (T, n_joints)
        [rad/s], [rad/s²], [rad/s³].
    """
    p = _as_trajectory(position)
    dt = _check_dt(dt)
    v = np.gradient(p, dt, axis=0, edge_order=2)
    a = np.gradient(v, dt, axis=0, edge_order=2)
    j = np.gradient(a, dt, axis=0, edge_order=2)
    return v, a, j


def sparc(
    speed: ArrayLike,
    dt: float,
    cutoff_hz: float = SPARC_CUTOFF_HZ,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    pad_level: int = SPARC_PAD_LEVEL,
) -> float:
    """Spectral arc length of a speed profile (more negative: less smooth).

    Parameters
    ----------
    speed : array_like, shape (T,)
        Speed [any unit] sampled every ``dt`` seconds; it needs a non-zero mean.
    dt : float
        Sampling period [s].
    cutoff_hz : float
        Upper frequency bound [Hz].
    amplitude_threshold : float
        The adaptive cut-off is the highest frequency (≤ ``cutoff_hz``) whose normalised
        magnitude reaches this value.
    pad_level : int
        Zero-padding exponent.

    Returns
    -------
    float
        ``-Σ sqrt((Δf / f_c)² + (ΔM)²)`` over the normalised magnitude ``M(f)`` on
        ``[0, f_c]``; NaN for a speed profile that is zero everywhere.
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.size < 2:
        raise ValueError(f"speed must be a 1-D profile of >= 2 samples, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("speed contains NaN or inf")
    dt = _check_dt(dt)
    n_fft = 2 ** (math.ceil(math.log2(v.size)) + int(pad_level))
    magnitude = np.abs(np.fft.rfft(v, n_fft))
    peak = magnitude.max()
    if peak == 0:
        return math.nan
    magnitude /= peak
    freq = np.fft.rfftfreq(n_fft, dt)
    in_band = freq <= cutoff_hz
    freq, magnitude = freq[in_band], magnitude[in_band]
    above = np.flatnonzero(magnitude >= amplitude_threshold)
    last = above[-1] + 1
    freq, magnitude = freq[:last], magnitude[:last]
    if freq.size < 2:
        return 0.0
    span = freq[-1] - freq[0]
    arc = np.sqrt((np.diff(freq) / span) ** 2 + np.diff(magnitude) ** 2).sum()
    return -float(arc)


def log_dimensionless_jerk(speed: ArrayLike, dt: float) -> float:
    """Log dimensionless jerk of a speed profile: ``-ln(T³ / v_peak² ∫ (d²v/dt²)² dt)``.

    Parameters
    ----------
    speed : array_like, shape (T,)
        Speed profile sampled every ``dt`` seconds (duration ``(T - 1) dt``).
    dt : float
        Sampling period [s].

    Returns
    -------
    float
        More negative is less smooth; NaN for a zero profile.
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.size < 3:
        raise ValueError(f"speed must be a 1-D profile of >= 3 samples, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("speed contains NaN or inf")
    dt = _check_dt(dt)
    peak = float(np.abs(v).max())
    if peak == 0:
        return math.nan
    acc = np.gradient(v, dt, edge_order=2)
    jerk = np.gradient(acc, dt, edge_order=2)
    duration = (v.size - 1) * dt
    integral = float(np.trapezoid(jerk**2, dx=dt))
    if integral == 0:
        return math.inf
    return -math.log(duration**3 / peak**2 * integral)


@dataclass(frozen=True)
class MotionMetrics:
    """Motion figures of one trajectory, per joint and aggregated over ``joints``.

    Attributes
    ----------
    joints : tuple of int
        Indices of the joints the aggregates cover.
    duration_s : float
        Length of the trajectory [s].
    mean_abs_vel, mean_abs_acc, mean_abs_jerk : float
        Mean over samples and ``joints`` of |θ̇| [rad/s], |θ̈| [rad/s²], |θ⃛| [rad/s³].
    peak_abs_vel, peak_abs_acc, peak_abs_jerk : float
        Largest absolute value over samples and ``joints`` (same units).
    sparc : float
        SPARC of the joint-space speed over ``joints`` [-].
    ldlj : float
        Log dimensionless jerk of the same speed [-].
    tracking_rmse : float or None
        RMS of ``position - reference`` over samples and ``joints`` [rad]; None without reference.
    task_time_s : float or None
        Time to task completion [s], if given.
    per_joint : dict of str to numpy.ndarray
        ``mean_abs_vel``, ``mean_abs_acc``, ``mean_abs_jerk``, ``peak_abs_vel``,
        ``peak_abs_acc``, ``peak_abs_jerk`` and (with a reference) ``tracking_rmse``, each of
        shape (n_joints,) over *all* joints of the input.
    """

    joints: tuple[int, ...]
    duration_s: float
    mean_abs_vel: float
    mean_abs_acc: float
    mean_abs_jerk: float
    peak_abs_vel: float
    peak_abs_acc: float
    peak_abs_jerk: float
    sparc: float
    ldlj: float
    tracking_rmse: float | None
    task_time_s: float | None
    per_joint: dict[str, FloatArray]

    def to_json(self) -> dict[str, Any]:
        """Return a JSON-ready dict (arrays as lists; non-finite floats as None)."""

        def clean(value: Any) -> Any:
            if isinstance(value, float) and not math.isfinite(value):
                return None
            return value

        out: dict[str, Any] = {
            key: clean(getattr(self, key))
            for key in (
                "duration_s",
                "mean_abs_vel",
                "mean_abs_acc",
                "mean_abs_jerk",
                "peak_abs_vel",
                "peak_abs_acc",
                "peak_abs_jerk",
                "sparc",
                "ldlj",
                "tracking_rmse",
                "task_time_s",
            )
        }
        out["joints"] = list(self.joints)
        out["per_joint"] = {key: value.tolist() for key, value in self.per_joint.items()}
        return out


def motion_metrics(
    position: ArrayLike,
    dt: float,
    *,
    reference: ArrayLike | None = None,
    joints: Sequence[int] | None = None,
    task_time_s: float | None = None,
    sparc_cutoff_hz: float = SPARC_CUTOFF_HZ,
) -> MotionMetrics:
    """Compute the motion metrics of a sampled joint trajectory.

    Parameters
    ----------
    position : array_like, shape (T, n_joints) or (T,)
        Measured joint angles [rad] every ``dt`` seconds; T ≥ 3, finite.
    dt : float
        Sampling period [s].
    reference : array_like, shape like ``position``, optional
        The reference the motion tracked, at the same instants [rad].
    joints : sequence of int, optional
        Joints the aggregates cover (e.g. the paper's MPC joints ``range(5)``); all by default.
    task_time_s : float, optional
        Time to complete the task [s], passed through.
    sparc_cutoff_hz : float
        SPARC's upper frequency bound [Hz] (finite, > 0).

    Raises
    ------
    ValueError
        Wrong shapes, NaN, too few samples, a bad ``dt``, joint index or cut-off.
    """
    p = _as_trajectory(position)
    dt = _check_dt(dt)
    if not (math.isfinite(sparc_cutoff_hz) and sparc_cutoff_hz > 0):
        raise ValueError(f"sparc_cutoff_hz must be a finite number > 0, got {sparc_cutoff_hz}")
    n_joints = p.shape[1]
    if joints is None:
        chosen = tuple(range(n_joints))
    else:
        chosen = tuple(int(j) for j in joints)
        if not chosen or len(set(chosen)) != len(chosen):
            raise ValueError(f"joints must be distinct indices, got {list(joints)}")
        bad = [j for j in chosen if not 0 <= j < n_joints]
        if bad:
            raise ValueError(f"joint indices {bad} out of range for {n_joints} joints")
    v, a, j = derivatives(p, dt)
    abs_v, abs_a, abs_j = np.abs(v), np.abs(a), np.abs(j)
    per_joint = {
        "mean_abs_vel": abs_v.mean(axis=0),
        "mean_abs_acc": abs_a.mean(axis=0),
        "mean_abs_jerk": abs_j.mean(axis=0),
        "peak_abs_vel": abs_v.max(axis=0),
        "peak_abs_acc": abs_a.max(axis=0),
        "peak_abs_jerk": abs_j.max(axis=0),
    }
    idx = list(chosen)
    rmse = None
    if reference is not None:
        ref = _as_trajectory(reference, "reference")
        if ref.shape != p.shape:
            raise ValueError(f"reference has shape {ref.shape}, position has {p.shape}")
        err = p - ref
        per_joint["tracking_rmse"] = np.sqrt((err**2).mean(axis=0))
        rmse = float(np.sqrt((err[:, idx] ** 2).mean()))
    speed = np.linalg.norm(v[:, idx], axis=1)
    if task_time_s is not None:
        task_time_s = float(task_time_s)
    return MotionMetrics(
        joints=chosen,
        duration_s=(p.shape[0] - 1) * dt,
        mean_abs_vel=float(abs_v[:, idx].mean()),
        mean_abs_acc=float(abs_a[:, idx].mean()),
        mean_abs_jerk=float(abs_j[:, idx].mean()),
        peak_abs_vel=float(abs_v[:, idx].max()),
        peak_abs_acc=float(abs_a[:, idx].max()),
        peak_abs_jerk=float(abs_j[:, idx].max()),
        sparc=sparc(speed, dt, cutoff_hz=sparc_cutoff_hz),
        ldlj=log_dimensionless_jerk(speed, dt),
        tracking_rmse=rmse,
        task_time_s=task_time_s,
        per_joint=per_joint,
    )


__all__ = [
    "SPARC_AMPLITUDE_THRESHOLD",
    "SPARC_CUTOFF_HZ",
    "SPARC_PAD_LEVEL",
    "MotionMetrics",
    "derivatives",
    "log_dimensionless_jerk",
    "motion_metrics",
    "sparc",
]
