"""The smoother interface: joint bounds, setpoints, per-tick statistics and the streamed reference.

A smoother turns a stream of joint-space waypoints (one every ``waypoint_period`` seconds, the
policy period Δt divided by the speed s) into setpoints at the control period Δk (5 ms by default).
The caller drives it as::

    smoother.reset(position)                       # start state, clears all internal state
    for each waypoint:
        smoother.set_reference(waypoints, Δt / s)  # (P, n_joints): target first, then preview
        for _ in range(round((Δt / s) / Δk)):      # the caller carries fractional remainders
            setpoint = smoother.tick()             # Setpoint for control_period seconds later

This module needs only numpy.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Tolerance [-] on ``t / T`` when deciding in which waypoint interval an instant falls, so that
#: ``10 * 0.005 / 0.05`` (= 1.0000000000000002 in floating point) counts as the end of interval 0.
_INTERVAL_EPS = 1e-9


class MissingDependencyError(ImportError):
    """An optional dependency needed by the requested smoother or QP backend is not installed."""


def _as_vector(value: ArrayLike, n: int, name: str, *, allow_inf: bool = True) -> FloatArray:
    """Return ``value`` as a float vector of shape ``(n,)``, broadcasting a scalar.

    Raises
    ------
    ValueError
        On a wrong shape, NaN, or (when ``allow_inf`` is False) an infinite entry.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) or be a scalar, got shape {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError(f"{name} contains NaN")
    if not allow_inf and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr.copy()


@dataclass(frozen=True)
class JointBounds:
    """Per-joint box bounds on position, velocity and acceleration.

    Velocity and acceleration bounds are symmetric: ``|θ̇| ≤ velocity_max``, ``|θ̈| ≤
    acceleration_max``. Infinite entries mean "unbounded"; NaN is rejected.

    Parameters
    ----------
    position_min, position_max : array_like, shape (n_joints,)
        Position limits [rad]; ``-inf`` / ``+inf`` allowed; ``position_min <= position_max``.
    velocity_max : array_like, shape (n_joints,)
        Velocity limit [rad/s], ``> 0`` (``inf`` allowed).
    acceleration_max : array_like, shape (n_joints,)
        Acceleration limit [rad/s²], ``> 0`` (``inf`` allowed).

    Raises
    ------
    ValueError
        On shape mismatch, NaN, ``min > max``, a non-positive maximum, or an infinite lower position
        bound that is ``+inf`` (or upper that is ``-inf``).
    """

    position_min: FloatArray
    position_max: FloatArray
    velocity_max: FloatArray
    acceleration_max: FloatArray

    def __post_init__(self) -> None:
        pmin = np.atleast_1d(np.asarray(self.position_min, dtype=float))
        n = pmin.shape[0] if pmin.ndim == 1 else -1
        if pmin.ndim != 1 or n < 1:
            raise ValueError(f"position_min must be a non-empty vector, got shape {pmin.shape}")
        pmin = _as_vector(pmin, n, "position_min")
        pmax = _as_vector(self.position_max, n, "position_max")
        vmax = _as_vector(self.velocity_max, n, "velocity_max")
        amax = _as_vector(self.acceleration_max, n, "acceleration_max")
        if np.isposinf(pmin).any() or np.isneginf(pmax).any():
            raise ValueError("position_min cannot be +inf and position_max cannot be -inf")
        bad = np.flatnonzero(pmin > pmax)
        if bad.size:
            raise ValueError(
                f"position_min > position_max for joints {bad.tolist()}: "
                f"{pmin[bad].tolist()} > {pmax[bad].tolist()}"
            )
        for name, arr in (("velocity_max", vmax), ("acceleration_max", amax)):
            bad = np.flatnonzero(arr <= 0)
            if bad.size:
                raise ValueError(f"{name} must be > 0, got {arr[bad].tolist()} at {bad.tolist()}")
        for name, arr in (
            ("position_min", pmin),
            ("position_max", pmax),
            ("velocity_max", vmax),
            ("acceleration_max", amax),
        ):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return int(self.position_min.shape[0])

    @property
    def is_unbounded(self) -> bool:
        """True when every bound is infinite."""
        return bool(
            np.isneginf(self.position_min).all()
            and np.isposinf(self.position_max).all()
            and np.isposinf(self.velocity_max).all()
            and np.isposinf(self.acceleration_max).all()
        )

    @classmethod
    def unbounded(cls, n_joints: int) -> JointBounds:
        """Bounds that never bind, for ``n_joints`` joints."""
        inf = np.full(n_joints, np.inf)
        return cls(-inf, inf, inf, inf)

    @classmethod
    def from_limits(cls, limits: Any, joints: Sequence[int] | None = None) -> JointBounds:
        """Build bounds from an object holding the four limit arrays.

        ``limits`` needs ``position_min``, ``position_max``, ``velocity_max`` and
        ``acceleration_max`` attributes, e.g. ``dpl_aug_env.robot.arm_limits()``.

        Parameters
        ----------
        limits : object
            Holder of the four arrays, each of shape (n,).
        joints : sequence of int, optional
            Indices of the joints to keep, in order; all of them by default.
        """
        arrays = [
            np.asarray(getattr(limits, name), dtype=float)
            for name in ("position_min", "position_max", "velocity_max", "acceleration_max")
        ]
        if joints is not None:
            idx = np.asarray(joints, dtype=int)
            arrays = [a[idx] for a in arrays]
        return cls(*arrays)

    def subset(self, joints: Sequence[int]) -> JointBounds:
        """Return the bounds of the joints ``joints`` (indices into this object), in that order."""
        return JointBounds.from_limits(self, joints)

    def clip_position(self, position: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Clip positions [rad], shape (n_joints,), into ``[position_min, position_max]``."""
        return np.clip(position, self.position_min, self.position_max, out=out)


class Setpoint(NamedTuple):
    """One setpoint for every joint, for the next control instant.

    Attributes
    ----------
    position : ndarray, shape (n_joints,)
        Joint angle [rad].
    velocity : ndarray, shape (n_joints,)
        Joint velocity [rad/s].
    acceleration : ndarray, shape (n_joints,)
        Joint acceleration [rad/s²]. Smoothers that do not model it report zeros (never NaN); each
        smoother's docstring says what it reports.
    """

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


@dataclass(frozen=True)
class TickStats:
    """Statistics of one control tick.

    Attributes
    ----------
    solve_time : float
        Wall time [s] of the whole ``tick()`` computation (including any QP solve).
    qp_sent : bool
        Whether at least one QP was sent to a backend on this tick.
    n_qp : int
        Number of QPs sent (the MPC sends at most one per joint, more on a fallback).
    status : str
        ``"ok"`` for smoothers without a solver; for ``mpc``: ``"unconstrained"`` (no bound binds,
        no QP), ``"solved"``, or the fallback taken (``"soft"``, ``"shifted"``) followed by the
        backend's status in brackets.
    fallback : bool
        Whether a fallback replaced a failed or infeasible QP on this tick.
    """

    solve_time: float
    qp_sent: bool
    n_qp: int
    status: str
    fallback: bool


class ReferenceTrack:
    """The streamed reference: piecewise-linear (or held) positions between waypoints.

    After :meth:`set`, the reference runs through ``anchor`` at ``t = 0`` (the reference's own
    position when :meth:`set` was called) and ``waypoints[i]`` at ``t = (i + 1) T``, with
    ``T = waypoint_period``. Instants ``t`` in the interval ``(i T, (i + 1) T]`` belong to segment
    ``i``, from ``seq[i]`` to ``seq[i + 1]`` where ``seq = [anchor, *waypoints]``:

    - ``"linear"``: position ``seq[i] + (t / T - i) (seq[i + 1] - seq[i])``;
    - ``"zoh"``: position ``seq[i + 1]`` (the waypoint being headed to, held over its interval;
      it agrees with ``"linear"`` at the waypoint instants);
    - velocity (both): the finite difference ``(seq[i + 1] - seq[i]) / T``.

    Beyond the last waypoint (``t > P T``) the last waypoint is held with zero velocity.

    Parameters
    ----------
    n_joints : int
        Number of joints.
    control_period : float
        Δk [s]; grids are sampled at ``t = Δk, 2 Δk, ...`` after :meth:`set`.
    """

    def __init__(self, n_joints: int, control_period: float) -> None:
        self.n_joints = n_joints
        self.dt = control_period
        self.period = 1.0
        self.seq = np.zeros((1, n_joints))
        self.ticks = 0  # control ticks elapsed since the last set()/reset()
        self._grid_cache: dict[str, tuple[FloatArray, FloatArray]] = {}

    def reset(self, position: FloatArray) -> None:
        """Hold ``position`` [rad], shape (n_joints,), until the first :meth:`set`."""
        self.seq = position[None, :].copy()
        self.ticks = 0
        self._grid_cache.clear()

    def set(self, waypoints: FloatArray, period: float) -> None:
        """Start a new waypoint interval now; ``waypoints`` (P, n_joints) [rad], ``period`` [s]."""
        anchor = self.position_now()
        seq = np.empty((waypoints.shape[0] + 1, self.n_joints))
        seq[0] = anchor
        seq[1:] = waypoints
        self.seq = seq
        self.period = period
        self.ticks = 0
        self._grid_cache.clear()

    def position_now(self) -> FloatArray:
        """Linearly interpolated reference position [rad] at the current instant."""
        if self.ticks == 0 or self.seq.shape[0] == 1:
            return self.seq[0].copy()
        pos, _ = self.sample(np.array([self.ticks * self.dt]), "linear")
        return pos[0]

    def sample(self, times: FloatArray, mode: str) -> tuple[FloatArray, FloatArray]:
        """Sample positions [rad] and velocities [rad/s] at ``times`` [s] after :meth:`set`.

        Returns two arrays of shape (len(times), n_joints).
        """
        seq = self.seq
        n_seg = seq.shape[0] - 1
        if n_seg == 0:
            pos = np.broadcast_to(seq[0], (times.shape[0], self.n_joints)).copy()
            return pos, np.zeros_like(pos)
        s = times / self.period
        seg = np.ceil(s - _INTERVAL_EPS).astype(int) - 1
        np.maximum(seg, 0, out=seg)
        beyond = seg >= n_seg
        seg_c = np.minimum(seg, n_seg - 1)
        start = seq[seg_c]
        delta = seq[seg_c + 1] - start
        vel = delta / self.period
        if mode == "linear":
            frac = np.clip(s - seg_c, 0.0, 1.0)
            pos = start + frac[:, None] * delta
        else:
            pos = start + delta
        if beyond.any():
            pos[beyond] = seq[-1]
            vel[beyond] = 0.0
        return pos, vel

    def grid(self, length: int, mode: str) -> tuple[FloatArray, FloatArray]:
        """Positions and velocities at ``t = Δk, 2 Δk, ...`` after :meth:`set`, cached.

        Row ``g`` holds the instant ``(g + 1) Δk``; at least ``length`` rows are returned (a longer
        cached grid may come back, so callers slice the rows they need).
        """
        cached = self._grid_cache.get(mode)
        if cached is not None and cached[0].shape[0] >= length:
            return cached
        if cached is not None:
            length = max(length, 2 * cached[0].shape[0])
        times = self.dt * np.arange(1, length + 1)
        arrays = self.sample(times, mode)
        self._grid_cache[mode] = arrays
        return arrays

    def ticks_per_interval(self) -> int:
        """``ceil(T / Δk)``: the most ticks the caller normally runs per waypoint (+1 margin)."""
        return math.ceil(self.period / self.dt - _INTERVAL_EPS) + 1


class Smoother(ABC):
    """Base class of the smoothers.

    Parameters
    ----------
    n_joints : int
        Number of joints (≥ 1).
    control_period : float, default 0.005
        Δk [s], the time between two setpoints (> 0).
    bounds : JointBounds, optional
        Joint limits. ``None`` means unbounded. Which bounds a smoother enforces is documented
        per smoother; every smoother keeps positions inside ``[position_min, position_max]``.

    Notes
    -----
    :meth:`reset` clears *everything*: the state, the reference, warm starts and the statistics
    (read :meth:`stats_summary` before resetting if you want per-episode figures).
    """

    #: Registry name of the smoother.
    name: ClassVar[str] = ""

    def __init__(
        self,
        n_joints: int,
        control_period: float = 0.005,
        bounds: JointBounds | None = None,
    ) -> None:
        if isinstance(n_joints, bool) or not isinstance(n_joints, int | np.integer):
            raise ValueError(f"n_joints must be an int, got {n_joints!r}")
        if n_joints < 1:
            raise ValueError(f"n_joints must be >= 1, got {n_joints}")
        control_period = float(control_period)
        if not math.isfinite(control_period) or control_period <= 0:
            raise ValueError(f"control_period must be finite and > 0 [s], got {control_period}")
        if bounds is None:
            bounds = JointBounds.unbounded(int(n_joints))
        if not isinstance(bounds, JointBounds):
            raise ValueError(f"bounds must be a JointBounds or None, got {type(bounds).__name__}")
        if bounds.n_joints != n_joints:
            raise ValueError(f"bounds are for {bounds.n_joints} joints, n_joints is {n_joints}")
        self.n_joints = int(n_joints)
        self.control_period = control_period
        self.bounds = bounds
        self._ref = ReferenceTrack(self.n_joints, control_period)
        self._is_reset = False
        self._solve_times: list[float] = []
        self._qp_counts: list[int] = []
        self._fallbacks: list[bool] = []
        self._statuses: list[str] = []
        # Filled by _tick(); read by tick() to record the statistics.
        self._tick_n_qp = 0
        self._tick_status = "ok"
        self._tick_fallback = False

    # -- public interface ------------------------------------------------------------------

    def reset(self, position: ArrayLike, velocity: ArrayLike | None = None) -> None:
        """Set the start state and clear all internal state and statistics.

        Parameters
        ----------
        position : array_like, shape (n_joints,)
            Start joint angles [rad] (finite).
        velocity : array_like, shape (n_joints,), optional
            Start joint velocities [rad/s] (finite); zero by default.
        """
        pos = _as_vector(position, self.n_joints, "position", allow_inf=False)
        vel = (
            np.zeros(self.n_joints)
            if velocity is None
            else _as_vector(velocity, self.n_joints, "velocity", allow_inf=False)
        )
        self._ref.reset(pos)
        self._solve_times.clear()
        self._qp_counts.clear()
        self._fallbacks.clear()
        self._statuses.clear()
        self._reset(pos, vel)
        self._is_reset = True

    def set_reference(self, waypoints: ArrayLike, waypoint_period: float) -> None:
        """Receive the reference for the coming waypoint interval.

        Parameters
        ----------
        waypoints : array_like, shape (P, n_joints) or (n_joints,)
            ``waypoints[0]`` [rad] is the target to reach ``waypoint_period`` seconds from now;
            ``waypoints[1:]`` an optional preview of the next ones, each ``waypoint_period``
            apart. A 1-D array is one waypoint without preview.
        waypoint_period : float
            Δt / s [s], > 0 (a non-positive value is a non-positive speed).

        Raises
        ------
        ValueError
            On NaN/inf, a wrong shape, or a non-positive period.
        RuntimeError
            If :meth:`reset` was never called.
        """
        if not self._is_reset:
            raise RuntimeError("call reset(position) before set_reference()")
        period = float(waypoint_period)
        if not math.isfinite(period) or period <= 0:
            raise ValueError(
                f"waypoint_period must be finite and > 0 [s] (speed must be > 0), got {period}"
            )
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim == 1:
            wp = wp[None, :]
        if wp.ndim != 2 or wp.shape[0] < 1 or wp.shape[1] != self.n_joints:
            raise ValueError(
                f"waypoints must have shape (P, {self.n_joints}) with P >= 1, "
                f"got {np.shape(waypoints)}"
            )
        if not np.isfinite(wp).all():
            raise ValueError("waypoints contain NaN or inf")
        self._ref.set(wp, period)
        self._on_reference()

    def tick(self) -> Setpoint:
        """Advance one control period and return the setpoint for that instant."""
        if not self._is_reset:
            raise RuntimeError("call reset(position) before tick()")
        t0 = time.perf_counter()
        self._ref.ticks += 1
        self._tick_n_qp = 0
        self._tick_status = "ok"
        self._tick_fallback = False
        setpoint = self._tick()
        self._solve_times.append(time.perf_counter() - t0)
        self._qp_counts.append(self._tick_n_qp)
        self._fallbacks.append(self._tick_fallback)
        self._statuses.append(self._tick_status)
        return setpoint

    @property
    def last_tick_stats(self) -> TickStats | None:
        """Statistics of the most recent tick, or None before the first tick."""
        if not self._solve_times:
            return None
        return TickStats(
            solve_time=self._solve_times[-1],
            qp_sent=self._qp_counts[-1] > 0,
            n_qp=self._qp_counts[-1],
            status=self._statuses[-1],
            fallback=self._fallbacks[-1],
        )

    @property
    def stats(self) -> dict[str, Any]:
        """Per-tick statistics since the last reset, as arrays of length n_ticks.

        Keys: ``solve_time`` [s] (float64), ``qp_sent`` (bool), ``n_qp`` (int), ``fallback``
        (bool), ``status`` (list of str).
        """
        counts = np.asarray(self._qp_counts, dtype=int)
        return {
            "solve_time": np.asarray(self._solve_times, dtype=float),
            "qp_sent": counts > 0,
            "n_qp": counts,
            "fallback": np.asarray(self._fallbacks, dtype=bool),
            "status": list(self._statuses),
        }

    def stats_summary(self) -> dict[str, float | int | str]:
        """Aggregate statistics since the last reset (JSON-ready).

        Keys: ``smoother``, ``ticks``, ``qp_ticks``, ``qp_fraction``, ``fallbacks``,
        ``solve_time_mean_s``, ``solve_time_median_s``, ``solve_time_p99_s``,
        ``solve_time_max_s`` (NaN for the times when no tick was run).
        """
        times = np.asarray(self._solve_times, dtype=float)
        n = int(times.size)
        qp_ticks = int(sum(1 for c in self._qp_counts if c > 0))

        def pct(q: float) -> float:
            return float(np.percentile(times, q)) if n else math.nan

        return {
            "smoother": self.name,
            "ticks": n,
            "qp_ticks": qp_ticks,
            "qp_fraction": qp_ticks / n if n else 0.0,
            "fallbacks": int(sum(self._fallbacks)),
            "solve_time_mean_s": float(times.mean()) if n else math.nan,
            "solve_time_median_s": pct(50),
            "solve_time_p99_s": pct(99),
            "solve_time_max_s": float(times.max()) if n else math.nan,
        }

    # -- for subclasses --------------------------------------------------------------------

    @abstractmethod
    def _reset(self, position: FloatArray, velocity: FloatArray) -> None:
        """Clear internal state and start from ``position`` [rad] and ``velocity`` [rad/s]."""

    def _on_reference(self) -> None:  # noqa: B027 - optional hook, empty by default
        """React to a new reference (``self._ref`` already holds it)."""

    @abstractmethod
    def _tick(self) -> Setpoint:
        """Compute the setpoint at ``self._ref.ticks * control_period`` after the reference."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_joints={self.n_joints}, dt={self.control_period})"
