"""Benchmark of the MPC smoother: every installed backend, the paper's stack, and the floor.

One run plays one realistic reference stream (a jerky 10 Hz joint trajectory played at 2x, so
that velocity, acceleration and position bounds bind on some ticks) through:

- this project's MPC with every installed qpsolvers backend (the default path: unconstrained
  shortcut, one QP per binding joint);
- the paper's stack as baseline: CasADi ``Opti('conic')`` + OSQP on the same problem (all MPC
  joints in one sparse QP with the states as variables, warm-started from the previous solution,
  CasADi's OSQP defaults), on the same stream;
- the unconstrained-optimum floor: the same smoother with every bound removed, so that each tick
  is the cached-gain product and the bookkeeping around it, never a QP.

Each tick is timed from outside, ``set_reference`` included on the first tick of an interval.
Every backend's closed-loop setpoints are compared with those of the reference run
(:data:`REFERENCE_SOLVER` with a QP sent on every tick).

Used by ``dpl-aug bench mpc``; needs ``casadi`` for the baseline
(``pip install dpl-aug-env[bench]``), which is skipped with a note when it is missing.
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers

from dpl_aug_env.machine import cpu_model
from dpl_aug_env.smoothing.base import FloatArray, JointBounds, Smoother
from dpl_aug_env.smoothing.linear import LinearSmoother
from dpl_aug_env.smoothing.mpc import (
    DEFAULT_WEIGHTS,
    MPCSmoother,
    MPCWeights,
    installed_backends,
    resolve_solver,
)

#: Backend of the reference run (exact dual active-set method), if installed; else ``piqp``.
REFERENCE_SOLVER = "quadprog"

#: A backend "agrees" when its closed-loop setpoints stay this close to the reference run's:
#: position [rad], velocity [rad/s], acceleration [rad/s²].
AGREEMENT_TOL = {"position": 1e-4, "velocity": 1e-3, "acceleration": 1e-1}

CONTROL_PERIOD = 0.005  # [s], 200 Hz
POLICY_PERIOD = 0.1  # [s], 10 Hz
SPEED = 2.0


def _synthetic_limits(n_joints: int) -> JointBounds:
    """Limits shaped like the project's arm (used when ``dpl_aug_env.robot`` is unavailable)."""
    idx = np.arange(n_joints)
    return JointBounds(
        position_min=np.full(n_joints, -1.5),
        position_max=np.full(n_joints, 1.5),
        velocity_max=2.4 + 0.3 * idx,
        acceleration_max=12.0 + 2.5 * idx,
    )


def benchmark_bounds(n_joints: int) -> tuple[JointBounds, str]:
    """Bounds of the first ``n_joints`` arm joints, from ``dpl_aug_env.robot.arm_limits()``.

    Returns the bounds and where they came from. Joints beyond the arm's 8 repeat the last one.
    """
    try:
        from dpl_aug_env.robot import arm_limits

        limits = arm_limits()
        n_arm = len(limits.position_min)
        joints = [min(i, n_arm - 1) for i in range(n_joints)]
        return JointBounds.from_limits(limits, joints), "dpl_aug_env.robot.arm_limits()"
    except Exception as exc:  # robot model missing or unreadable: synthetic limits
        return _synthetic_limits(n_joints), f"synthetic ({type(exc).__name__})"


def make_stream(bounds: JointBounds, n_waypoints: int, seed: int = 0) -> FloatArray:
    """Make a jerky 10 Hz joint trajectory, like a teleoperated demonstration.

    Per joint: a sum of three slow sinusoids (peak speed at 2x up to about 0.9 of the velocity
    limit, so that with the jitter the velocity bound binds near some peaks), white jitter of
    3 mrad per waypoint and a few 20 mrad glitches (the acceleration bound binds there); joint 0
    is shifted so that its highest excursions go 30 mrad past its upper position limit.

    Returns
    -------
    ndarray, shape (n_waypoints, n_joints)
        Joint angles [rad] at ``POLICY_PERIOD`` spacing.
    """
    rng = np.random.default_rng(seed)
    n = bounds.n_joints
    t = POLICY_PERIOD * np.arange(n_waypoints)
    lo = np.where(np.isfinite(bounds.position_min), bounds.position_min, -1.5)
    hi = np.where(np.isfinite(bounds.position_max), bounds.position_max, 1.5)
    vmax = np.where(np.isfinite(bounds.velocity_max), bounds.velocity_max, 3.0)
    center, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    out = np.empty((n_waypoints, n))
    for j in range(n):
        freq = rng.uniform(0.1, 0.4, 3)  # [Hz] at 1x
        phase = rng.uniform(0, 2 * np.pi, 3)
        weight = rng.uniform(0.5, 1.0, 3)
        shape = (weight * np.sin(2 * np.pi * freq * t[:, None] + phase)).sum(axis=1)
        peak_speed = (weight * 2 * np.pi * freq).sum()
        amp = min(0.45 * vmax[j] / peak_speed, 0.25 * half[j])
        out[:, j] = center[j] + amp * shape
    out += rng.normal(0.0, 0.003, out.shape)
    glitches = rng.random(out.shape) < 0.01
    out += glitches * rng.choice([-0.02, 0.02], out.shape)
    out[:, 0] += hi[0] + 0.03 - out[:, 0].max()
    return out


def _run(
    smoother: Smoother, waypoints: FloatArray, period: float, preview: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Play the stream; returns per-tick wall times [s], setpoints (ticks, 3, n), QP flags."""
    ticks = round(period / smoother.control_period)
    n_ticks = (waypoints.shape[0] - 1) * ticks
    times = np.empty(n_ticks)
    setpoints = np.empty((n_ticks, 3, smoother.n_joints))
    clock = time.perf_counter
    smoother.reset(waypoints[0])
    i_tick = 0
    for i in range(1, waypoints.shape[0]):
        t0 = clock()
        smoother.set_reference(waypoints[i : i + preview], period)
        for _ in range(ticks):
            sp = smoother.tick()
            t1 = clock()
            times[i_tick] = t1 - t0
            t0 = t1
            setpoints[i_tick, 0] = sp.position
            setpoints[i_tick, 1] = sp.velocity
            setpoints[i_tick, 2] = sp.acceleration
            i_tick += 1
    qp = smoother.stats["qp_sent"]
    return times, setpoints, qp


class CasadiOsqpBaseline:
    """The paper's stack: CasADi ``Opti('conic')`` with OSQP, all joints in one sparse QP.

    Built once with parameters for the start state, the reference and the previous input; each
    tick sets them, warm-starts from the shifted previous solution (Algorithm 1) and calls
    ``opti.solve()``. The cost and constraints are those of :mod:`dpl_aug_env.smoothing.mpc`.

    Parameters
    ----------
    bounds : JointBounds
        Bounds of the MPC joints.
    horizon : int
        N.
    control_period : float
        h [s].
    weights : MPCWeights
        Cost weights.
    osqp_options : dict, optional
        Options of CasADi's OSQP plugin (CasADi's defaults otherwise).
    conic_solver : str, default "osqp"
        CasADi conic plugin; another one (e.g. ``"qrqp"``) checks the formulation.
    """

    def __init__(
        self,
        bounds: JointBounds,
        horizon: int,
        control_period: float,
        weights: MPCWeights,
        osqp_options: dict[str, Any] | None = None,
        conic_solver: str = "osqp",
    ) -> None:
        try:
            import casadi as ca
        except ImportError as exc:
            from dpl_aug_env.smoothing.base import MissingDependencyError

            raise MissingDependencyError(
                "the CasADi baseline needs casadi: pip install dpl-aug-env[bench]"
            ) from exc
        j, n, h = bounds.n_joints, horizon, control_period
        opti = ca.Opti("conic")
        th = opti.variable(j, n + 1)
        vel = opti.variable(j, n + 1)
        u = opti.variable(j, n)
        self.p_th0, self.p_v0 = opti.parameter(j), opti.parameter(j)
        self.p_rp, self.p_rv = opti.parameter(j, n), opti.parameter(j, n)
        self.p_up = opti.parameter(j)
        opti.subject_to(th[:, 0] == self.p_th0)
        opti.subject_to(vel[:, 0] == self.p_v0)
        for k in range(n):
            opti.subject_to(th[:, k + 1] == th[:, k] + h * vel[:, k] + 0.5 * h * h * u[:, k])
            opti.subject_to(vel[:, k + 1] == vel[:, k] + h * u[:, k])
        for jj in range(j):
            pmin, pmax = bounds.position_min[jj], bounds.position_max[jj]
            vmax, amax = bounds.velocity_max[jj], bounds.acceleration_max[jj]
            if np.isfinite(pmin) or np.isfinite(pmax):
                opti.subject_to(opti.bounded(pmin, th[jj, 1:], pmax))
            if np.isfinite(vmax):
                opti.subject_to(opti.bounded(-vmax, vel[jj, 1:], vmax))
            if np.isfinite(amax):
                opti.subject_to(opti.bounded(-amax, u[jj, :], amax))
        cost = 0
        for k in range(1, n + 1):
            w = weights.S if k == n else weights.Q
            e_p = th[:, k] - self.p_rp[:, k - 1]
            e_v = vel[:, k] - self.p_rv[:, k - 1]
            cost += w[0, 0] * ca.sumsqr(e_p) + 2 * w[0, 1] * ca.dot(e_p, e_v)
            cost += w[1, 1] * ca.sumsqr(e_v)
        cost += weights.R1 * ca.sumsqr(u[:, 0] - self.p_up)
        if n > 1:
            cost += weights.R1 * ca.sumsqr(u[:, 1:] - u[:, :-1])
        cost += weights.R2 * ca.sumsqr(u)
        opti.minimize(cost)
        plugin = {"verbose": False}
        plugin.update(osqp_options or {})
        if conic_solver == "osqp":
            opti.solver("osqp", {"error_on_fail": False, "osqp": plugin})
        else:  # for checking that the formulation is the same problem
            opti.solver(conic_solver, {"error_on_fail": False, "print_iter": False})
        self.opti, self.th, self.vel, self.u = opti, th, vel, u
        self.h = h
        self.bounds = bounds
        self._u_plan = np.zeros((j, n))
        self._th_plan: FloatArray | None = None
        self._v_plan: FloatArray | None = None
        self.failures = 0

    def reset(self) -> None:
        """Forget the warm start."""
        self._u_plan[:] = 0.0
        self._th_plan = self._v_plan = None
        self.failures = 0
        self.failure_reasons: dict[str, int] = {}

    def solve(
        self,
        th0: FloatArray,
        v0: FloatArray,
        ref_pos: FloatArray,
        ref_vel: FloatArray,
        u_prev: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """One tick; arrays (n_joints,) and references (N, n_joints). Returns θ_1, θ̇_1, u_0."""
        opti = self.opti
        opti.set_value(self.p_th0, th0)
        opti.set_value(self.p_v0, v0)
        opti.set_value(self.p_rp, ref_pos.T)
        opti.set_value(self.p_rv, ref_vel.T)
        opti.set_value(self.p_up, u_prev)
        shifted = np.concatenate([self._u_plan[:, 1:], self._u_plan[:, -1:]], axis=1)
        opti.set_initial(self.u, shifted)
        if self._th_plan is not None:
            th_plan, v_plan = self._th_plan, self._v_plan
            opti.set_initial(self.th, np.concatenate([th_plan[:, 1:], th_plan[:, -1:]], 1))
            opti.set_initial(self.vel, np.concatenate([v_plan[:, 1:], v_plan[:, -1:]], 1))
        reason = ""
        try:
            sol = opti.solve_limited()
            stats = sol.stats()
            value, ok = sol.value, bool(stats.get("success", False))
            reason = str(stats.get("return_status", "unsuccessful"))
        except RuntimeError as exc:  # a failed solve must not stop the loop: last iterate
            value, ok = opti.debug.value, False
            reason = str(opti.stats().get("return_status", "")) or str(exc).splitlines()[0][:80]
        if not ok:
            self.failures += 1
            self.failure_reasons[reason] = self.failure_reasons.get(reason, 0) + 1
        u = np.asarray(value(self.u)).reshape(self._u_plan.shape)
        self._u_plan = u
        self._th_plan = np.asarray(value(self.th)).reshape(u.shape[0], -1)
        self._v_plan = np.asarray(value(self.vel)).reshape(u.shape[0], -1)
        b = self.bounds
        u0 = np.clip(u[:, 0], -b.acceleration_max, b.acceleration_max)
        th1 = np.clip(th0 + self.h * v0 + 0.5 * self.h**2 * u0, b.position_min, b.position_max)
        v1 = np.clip(v0 + self.h * u0, -b.velocity_max, b.velocity_max)
        return th1, v1, u0


def _run_baseline(
    baseline: CasadiOsqpBaseline,
    ref_smoother: MPCSmoother,
    waypoints: FloatArray,
    period: float,
    preview: int,
) -> tuple[FloatArray, FloatArray]:
    """Play the stream through the CasADi baseline, with the same reference re-discretisation."""
    ticks = round(period / CONTROL_PERIOD)
    n_ticks = (waypoints.shape[0] - 1) * ticks
    n = ref_smoother.horizon
    times = np.empty(n_ticks)
    setpoints = np.empty((n_ticks, 3, waypoints.shape[1]))
    track = ref_smoother._ref
    baseline.reset()
    ref_smoother.reset(waypoints[0])
    th, vel = waypoints[0].copy(), np.zeros(waypoints.shape[1])
    u_prev = np.zeros(waypoints.shape[1])
    clock = time.perf_counter
    i_tick = 0
    for i in range(1, waypoints.shape[0]):
        t0 = clock()
        track.set(waypoints[i : i + preview], period)
        for k in range(1, ticks + 1):
            track.ticks = k
            pos_g, vel_g = track.grid(k - 1 + n, ref_smoother.reference_interpolation)
            th, vel, u_prev = baseline.solve(
                th, vel, pos_g[k - 1 : k - 1 + n], vel_g[k - 1 : k - 1 + n], u_prev
            )
            t1 = clock()
            times[i_tick] = t1 - t0
            t0 = t1
            setpoints[i_tick] = th, vel, u_prev
            i_tick += 1
    return times, setpoints


def _deviation(a: FloatArray, b: FloatArray) -> dict[str, float]:
    d = np.abs(a - b).max(axis=(0, 2))
    return {"position": float(d[0]), "velocity": float(d[1]), "acceleration": float(d[2])}


def _agrees(dev: dict[str, float]) -> bool:
    return all(dev[k] <= AGREEMENT_TOL[k] for k in AGREEMENT_TOL)


def _smoothness(setpoints: FloatArray, dt: float) -> dict[str, float]:
    pos = setpoints[:, 0]
    v = np.diff(pos, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    jk = np.diff(a, axis=0) / dt
    return {
        "mean_abs_velocity": float(np.abs(v).mean()),
        "mean_abs_acceleration": float(np.abs(a).mean()),
        "mean_abs_jerk": float(np.abs(jk).mean()),
    }


def _machine() -> dict[str, Any]:
    cpu = cpu_model()
    versions = {"numpy": np.__version__, "qpsolvers": qpsolvers.__version__}
    try:
        import casadi

        versions["casadi"] = casadi.__version__
    except ImportError:
        pass
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
    }


def _log(progress: bool, msg: str) -> None:
    if progress:
        print(f"[bench mpc] {msg}", file=sys.stderr, flush=True)


def run_mpc_benchmark(
    joints: int = 8,
    horizon: int = 30,
    ticks: int = 4000,
    seed: int = 0,
    solvers: Sequence[str] | None = None,
    progress: bool = True,
    baseline: bool = True,
) -> dict[str, Any]:
    """Run the MPC benchmark and return a JSON-ready dict.

    Parameters
    ----------
    joints : int, default 8
        Number of joints under MPC.
    horizon : int, default 30
        N_m [ticks].
    ticks : int, default 4000
        Control ticks in the stream (200 Hz; 10 ticks per waypoint at 2x).
    seed : int, default 0
        Seed of the stream.
    solvers : sequence of str, optional
        Backends to measure; every installed one by default.
    progress : bool, default True
        Print one line per run to stderr.
    baseline : bool, default True
        Measure the CasADi + OSQP baseline (skipped with a note if casadi is missing).

    Returns
    -------
    dict
        ``config``, ``machine``, ``default_solver``, ``speedup_vs_baseline`` (baseline median
        over the default backend's median), ``backends`` (one entry per backend: ``solver``,
        ``median_s``, ``p99_s``, ``max_s``, ``median_unconstrained_s``, ``median_qp_tick_s``,
        ``qp_fraction``, ``fallbacks``, ``agrees``, ``max_deviation``), ``baseline``, ``floor``
        and ``goals``; times in seconds.
    """
    if joints < 1 or horizon < 1 or ticks < 10:
        raise ValueError("joints and horizon must be >= 1 and ticks >= 10")
    with warnings.catch_warnings():  # backends warn on every failed solve; counted instead
        warnings.simplefilter("ignore")
        return _run_mpc_benchmark(joints, horizon, ticks, seed, solvers, progress, baseline)


@dataclass
class _Bench:
    """The benchmark's stream and set-up, shared by every run of :func:`_run_mpc_benchmark`."""

    joints: int
    horizon: int
    bounds: JointBounds
    waypoints: np.ndarray
    period: float
    preview: int

    def smoother(
        self, solver: str | None, bounds: JointBounds | None = None, **kw: Any
    ) -> MPCSmoother:
        """Return an MPC over the benchmark's joints (its bounds unless ``bounds``)."""
        b = self.bounds if bounds is None else bounds
        return MPCSmoother(
            self.joints, CONTROL_PERIOD, b, horizon=self.horizon, solver=solver, **kw
        )

    def run(self, smoother: Any, warm_up: bool = False) -> tuple[np.ndarray, ...]:
        """Run ``smoother`` on the stream (its first 20 waypoints with ``warm_up``)."""
        waypoints = self.waypoints[:20] if warm_up else self.waypoints
        return _run(smoother, waypoints, self.period, self.preview)


def _backend_names(solvers: Sequence[str] | None) -> tuple[list[str], str]:
    """Return the backends to time (the default one included) and the default's name."""
    names = list(solvers) if solvers is not None else installed_backends()
    for name in names:
        resolve_solver(name)
    default_solver = resolve_solver(None)
    if default_solver not in names:
        names.insert(0, default_solver)
    return names, default_solver


def _floor(bench: _Bench) -> dict[str, float]:
    """Time the unconstrained MPC (no bounds) and the bare bound-check matmul [s]."""
    floor_s = bench.smoother(None, JointBounds.unbounded(bench.joints))
    bench.run(floor_s, warm_up=True)
    floor_times, _, _ = bench.run(floor_s)
    mpc = floor_s.mpc
    reps = 2000
    t0 = time.perf_counter()
    for _ in range(reps):
        np.matmul(mpc._t, mpc.z, out=mpc._y)
    matmul_floor = (time.perf_counter() - t0) / reps
    return {
        "median_s": float(np.median(floor_times)),
        "p99_s": float(np.percentile(floor_times, 99)),
        "matmul_only_s": matmul_floor,
    }


def _backend_row(
    bench: _Bench, name: str, ref_sp: np.ndarray, default_solver: str
) -> tuple[dict[str, Any], np.ndarray]:
    """Time one backend on the stream; return its row and which ticks needed a QP."""
    s = bench.smoother(name)
    bench.run(s, warm_up=True)
    times, sp, qp = bench.run(s)
    dev = _deviation(sp, ref_sp)
    summary = s.stats_summary()
    row = {
        "solver": name,
        "median_s": float(np.median(times)),
        "p99_s": float(np.percentile(times, 99)),
        "max_s": float(times.max()),
        "median_unconstrained_s": float(np.median(times[~qp])) if (~qp).any() else None,
        "median_qp_tick_s": float(np.median(times[qp])) if qp.any() else None,
        "p99_qp_tick_s": float(np.percentile(times[qp], 99)) if qp.any() else None,
        "qp_fraction": float(qp.mean()),
        "fallbacks": int(summary["fallbacks"]),
        "agrees": _agrees(dev),
        "max_deviation": dev,
        "default": name == default_solver,
    }
    return row, qp


def _baseline(
    bench: _Bench, ref_name: str, ref_sp: np.ndarray, qp: np.ndarray, progress: bool
) -> dict[str, Any]:
    """Time the CasADi + OSQP baseline on the stream (``skipped`` without CasADi)."""
    base: dict[str, Any] = {"stack": "CasADi Opti('conic') + OSQP (CasADi defaults)"}
    try:
        cas = CasadiOsqpBaseline(
            bench.bounds,
            bench.horizon,
            CONTROL_PERIOD,
            MPCWeights.from_options(**dict(DEFAULT_WEIGHTS)),
        )
    except ImportError as exc:
        base["skipped"] = str(exc)
        return base
    _log(progress, "baseline CasADi + OSQP")
    ref_track = bench.smoother(ref_name)
    _run_baseline(cas, ref_track, bench.waypoints[:20], bench.period, bench.preview)
    b_times, b_sp = _run_baseline(cas, ref_track, bench.waypoints, bench.period, bench.preview)
    dev = _deviation(b_sp, ref_sp)
    base.update(
        {
            "median_s": float(np.median(b_times)),
            "p99_s": float(np.percentile(b_times, 99)),
            "max_s": float(b_times.max()),
            "median_on_qp_ticks_s": float(np.median(b_times[qp])) if qp.any() else None,
            "failures": cas.failures,
            "solves": int(b_times.size),
            "failure_reasons": dict(cas.failure_reasons),
            "agrees": _agrees(dev),
            "max_deviation": dev,
        }
    )
    return base


def _run_mpc_benchmark(
    joints: int,
    horizon: int,
    ticks: int,
    seed: int,
    solvers: Sequence[str] | None,
    progress: bool,
    baseline: bool,
) -> dict[str, Any]:
    bounds, bounds_source = benchmark_bounds(joints)
    period = POLICY_PERIOD / SPEED
    n_wp = math.ceil(ticks / round(period / CONTROL_PERIOD)) + 1
    preview = math.ceil(horizon * CONTROL_PERIOD / period) + 1
    bench = _Bench(joints, horizon, bounds, make_stream(bounds, n_wp, seed), period, preview)
    names, default_solver = _backend_names(solvers)

    # Warm-up (imports, caches), then the reference run: a QP on every tick, exact backend.
    ref_name = REFERENCE_SOLVER if REFERENCE_SOLVER in installed_backends() else "piqp"
    bench.run(bench.smoother(ref_name), warm_up=True)
    _log(progress, f"reference run ({ref_name}, a QP every tick), {joints} joints, N={horizon}")
    _, ref_sp, _ = bench.run(bench.smoother(ref_name, force_qp=True))
    _log(progress, "unconstrained floor")
    floor = _floor(bench)
    backends, qp_ticks = [], {}
    for name in names:
        _log(progress, f"backend {name}")
        row, qp_ticks[name] = _backend_row(bench, name, ref_sp, default_solver)
        backends.append(row)
    default = next(b for b in backends if b["solver"] == default_solver)
    base: dict[str, Any] = {"stack": "CasADi Opti('conic') + OSQP (CasADi defaults)"}
    speedup = speedup_qp = None
    if baseline:
        qp = qp_ticks[default_solver]
        base = _baseline(bench, ref_name, ref_sp, qp, progress)
        if "median_s" in base:
            speedup = base["median_s"] / default["median_s"]
            if qp.any():
                speedup_qp = base["median_on_qp_ticks_s"] / default["median_qp_tick_s"]
    ratio = (
        default["median_unconstrained_s"] / floor["median_s"]
        if default["median_unconstrained_s"] is not None
        else None
    )
    _, lin_sp, _ = bench.run(LinearSmoother(joints, CONTROL_PERIOD, bounds))
    resolved = bench.smoother(None).weights
    return {
        "config": {
            "joints": joints,
            "horizon": horizon,
            "ticks": int(ref_sp.shape[0]),
            "seed": seed,
            "control_period_s": CONTROL_PERIOD,
            "policy_period_s": POLICY_PERIOD,
            "speed": SPEED,
            "preview_waypoints": preview,
            "weights": {
                "S": resolved.S.tolist(),
                "Q": resolved.Q.tolist(),
                "R1": resolved.R1,
                "R2": resolved.R2,
            },
            "bounds_source": bounds_source,
            "reference_solver": ref_name,
            "agreement_tol": AGREEMENT_TOL,
        },
        "machine": _machine(),
        "default_solver": default_solver,
        "speedup_vs_baseline": speedup,
        "speedup_vs_baseline_on_qp_ticks": speedup_qp,
        "qp_fraction": default["qp_fraction"],
        "unconstrained_ratio_to_floor": ratio,
        "backends": backends,
        "baseline": base,
        "floor": floor,
        "smoothness": {  # mean absolute finite differences of the setpoint positions
            "mpc": _smoothness(ref_sp, CONTROL_PERIOD),
            "linear": _smoothness(lin_sp, CONTROL_PERIOD),
        },
        "goals": {
            "speedup_vs_baseline>=20": speedup is not None and speedup >= 20,
            "default_p99<1ms": default["p99_s"] < 1e-3,
            "unconstrained_within_5x_floor": ratio is not None and ratio <= 5,
        },
    }


def format_mpc_benchmark(result: dict[str, Any]) -> str:
    """Render a :func:`run_mpc_benchmark` result as a Markdown table (times in µs)."""

    def us(x: float | None) -> str:
        return "-" if x is None else f"{1e6 * x:,.0f}"

    cfg = result["config"]
    lines = [
        f"MPC benchmark: {cfg['joints']} joints, N_m = {cfg['horizon']}, {cfg['ticks']} ticks "
        f"at {1 / cfg['control_period_s']:.0f} Hz, 10 Hz stream at {cfg['speed']:g}x "
        f"(QP on {100 * result['qp_fraction']:.1f}% of ticks with the default backend); "
        f"bounds: {cfg['bounds_source']}; machine: {result['machine']['cpu']}.",
        "",
        "| path | median [µs] | p99 [µs] | max [µs] | median, QP ticks [µs] | fallbacks "
        "| agrees with reference |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for b in result["backends"]:
        tag = " (default)" if b["default"] else ""
        lines.append(
            f"| mpc, {b['solver']}{tag} | {us(b['median_s'])} | {us(b['p99_s'])} | "
            f"{us(b['max_s'])} | {us(b['median_qp_tick_s'])} | {b['fallbacks']} | "
            f"{'yes' if b['agrees'] else 'no'} (Δθ {b['max_deviation']['position']:.1e} rad) |"
        )
    base = result["baseline"]
    if "median_s" in base:
        lines.append(
            f"| baseline: {base['stack']} | {us(base['median_s'])} | {us(base['p99_s'])} | "
            f"{us(base['max_s'])} | - | {base['failures']} failed | "
            f"{'yes' if base['agrees'] else 'no'} "
            f"(Δθ {base['max_deviation']['position']:.1e} rad) |"
        )
    else:
        lines.append(f"| baseline | skipped: {base.get('skipped', '')} | | | | | |")
    failures = None
    if base.get("failures"):
        reasons = ", ".join(f"{k or 'unknown'}: {v}" for k, v in base["failure_reasons"].items())
        failures = (
            f"The baseline failed {base['failures']} of {base['solves']} solves ({reasons}); "
            "its setpoint on such a tick is the solver's last iterate."
        )
    fl = result["floor"]
    lines.append(
        f"| floor: unconstrained optimum (no bounds) | {us(fl['median_s'])} | {us(fl['p99_s'])} "
        f"| - | - | - | - |"
    )
    lines.append("")
    speedup = result["speedup_vs_baseline"]
    speedup_qp = result.get("speedup_vs_baseline_on_qp_ticks")
    ratio = result["unconstrained_ratio_to_floor"]
    lines.append(
        f"Default backend: {result['default_solver']}; speed-up over the baseline (median): "
        + ("-" if speedup is None else f"{speedup:.1f}x")
        + " over all ticks, "
        + ("-" if speedup_qp is None else f"{speedup_qp:.1f}x")
        + " on the ticks that send a QP"
        + "; default on ticks without a QP vs floor: "
        + ("-" if ratio is None else f"{ratio:.2f}x")
        + f"; bare gain product: {us(fl['matmul_only_s'])} µs."
    )
    if failures is not None:
        lines.append(failures)
    return "\n".join(lines)
