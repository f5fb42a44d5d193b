"""The MPC smoother: optimality against an independent sparse QP, bounds, fallback, errors."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as spa
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dpl_aug_env.smoothing import JointBounds, MissingDependencyError, make_smoother
from dpl_aug_env.smoothing.mpc import CondensedMPC, MPCWeights, resolve_solver

DT = 0.005

#: Agreement tolerance of each backend's plan with the reference, relative to max(1, |U_ref|).
#: Active-set solvers are exact; interior-point and ADMM ones stop at their tolerances.
BACKEND_TOL = {
    "daqp": 1e-6,
    "quadprog": 1e-6,
    "piqp": 1e-5,
    "clarabel": 1e-5,
    "proxqp": 1e-4,
    "highs": 1e-4,
    # ADMM: degenerate active sets (a position bound held over many steps) stall it short of
    # the optimum even at eps 1e-6; see docs/smoothing.md.
    "osqp": 5e-2,
}

#: Options over the project's defaults, for backends that need more iterations to get there.
BACKEND_OPTIONS = {"osqp": {"max_iter": 20000}}


def sparse_reference_plan(x0, u_prev, ref_pos, ref_vel, weights, bounds, dt, braking=0.0):
    """Solve one joint's MPC as a sparse QP with the states as variables.

    Variables ``w = (x_0, ..., x_N, u_0, ..., u_{N-1})`` with ``x_k = (θ_k, θ̇_k)``; the dynamics
    are equality constraints. Written independently of the condensed implementation.
    ``braking > 0`` adds ``θ_min ≤ θ_N + braking θ̇_N ≤ θ_max``.
    """
    n = ref_pos.shape[0]
    nx = 2 * (n + 1)
    nw = nx + n
    a_mat = np.array([[1.0, dt], [0.0, 1.0]])
    b_vec = np.array([0.5 * dt * dt, dt])
    p_mat = np.zeros((nw, nw))
    q_vec = np.zeros(nw)
    for k in range(1, n + 1):
        w = weights.S if k == n else weights.Q
        r = np.array([ref_pos[k - 1], ref_vel[k - 1]])
        sl = slice(2 * k, 2 * k + 2)
        p_mat[sl, sl] += 2.0 * w
        q_vec[sl] += -2.0 * w @ r
    for k in range(n):
        iu = nx + k
        p_mat[iu, iu] += 2.0 * (weights.R1 + weights.R2)
        if k > 0:
            p_mat[iu - 1, iu - 1] += 2.0 * weights.R1
            p_mat[iu, iu - 1] -= 2.0 * weights.R1
            p_mat[iu - 1, iu] -= 2.0 * weights.R1
    q_vec[nx] += -2.0 * weights.R1 * u_prev
    eq = np.zeros((nx, nw))
    rhs = np.zeros(nx)
    eq[0:2, 0:2] = np.eye(2)
    rhs[0:2] = x0
    for k in range(n):
        rows = slice(2 * (k + 1), 2 * (k + 1) + 2)
        eq[rows, 2 * (k + 1) : 2 * (k + 1) + 2] = np.eye(2)
        eq[rows, 2 * k : 2 * k + 2] = -a_mat
        eq[rows, nx + k] = -b_vec
    lb = np.full(nw, -np.inf)
    ub = np.full(nw, np.inf)
    pmin, pmax, vmax, amax = bounds
    lb[2:nx:2], ub[2:nx:2] = pmin, pmax
    lb[3:nx:2], ub[3:nx:2] = -vmax, vmax
    lb[nx:], ub[nx:] = -amax, amax
    g_mat = h_vec = None
    if braking > 0:
        row = np.zeros(nw)
        row[nx - 2], row[nx - 1] = 1.0, braking
        g_mat, h_vec = spa.csc_matrix(np.vstack([row, -row])), np.array([pmax, -pmin])
    solver = "clarabel" if "clarabel" in qpsolvers.available_solvers else "piqp"
    opts = (
        {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
        if solver == "clarabel"
        else {"eps_abs": 1e-11, "eps_rel": 1e-12}
    )
    w = qpsolvers.solve_qp(
        spa.csc_matrix(p_mat),
        q_vec,
        G=g_mat,
        h=h_vec,
        A=spa.csc_matrix(eq),
        b=rhs,
        lb=lb,
        ub=ub,
        solver=solver,
        **opts,
    )
    assert w is not None, "reference sparse QP failed"
    return w[nx:], w[2:nx:2], w[3:nx:2]


def random_problem(rng, n_joints, horizon, active):
    """Random weights, bounds, start states and references; tight bounds when ``active``."""
    weights = MPCWeights.from_options(
        S=(10 ** rng.uniform(2, 5), 10 ** rng.uniform(-2, 1)),
        Q=(10 ** rng.uniform(2, 5), 10 ** rng.uniform(-2, 1)),
        R1=10 ** rng.uniform(-4, -1),
        R2=10 ** rng.uniform(-6, -3),
    )
    vmax = rng.uniform(0.5, 1.5, n_joints)
    amax = rng.uniform(5.0, 20.0, n_joints)
    half = rng.uniform(0.05, 0.2, n_joints)
    center = rng.uniform(-1, 1, n_joints)
    # Start well inside: |v0| small enough to stop before the position bounds.
    v0 = rng.uniform(-0.3, 0.3, n_joints) * np.minimum(vmax, 1.0)
    margin = v0**2 / (2 * amax) + 1e-3
    pos0 = center + rng.uniform(-1, 1, n_joints) * np.maximum(half - margin, 0) * 0.8
    t = DT * np.arange(1, horizon + 1)
    amp = rng.uniform(0.5, 3.0, n_joints) * half
    freq = rng.uniform(2.0, 8.0, n_joints)
    phase = rng.uniform(0, 6, n_joints)
    ref_pos = center + amp * np.sin(freq * t[:, None] + phase)
    ref_vel = amp * freq * np.cos(freq * t[:, None] + phase)
    u_prev = rng.uniform(-1, 1, n_joints) * np.minimum(amax, 5.0)
    if active:
        bounds = JointBounds(center - half, center + half, vmax, amax)
    else:  # the same problem with bounds far away
        bounds = JointBounds(
            center - 1e3, center + 1e3, np.full(n_joints, 1e3), np.full(n_joints, 1e5)
        )
    return weights, bounds, pos0, v0, ref_pos, ref_vel, u_prev


def reference_plans(weights, bounds, pos0, v0, ref_pos, ref_vel, u_prev):
    plans = []
    for j in range(bounds.n_joints):
        u, _, _ = sparse_reference_plan(
            np.array([pos0[j], v0[j]]),
            u_prev[j],
            ref_pos[:, j],
            ref_vel[:, j],
            weights,
            (
                bounds.position_min[j],
                bounds.position_max[j],
                bounds.velocity_max[j],
                bounds.acceleration_max[j],
            ),
            DT,
        )
        plans.append(u)
    return np.column_stack(plans)


QPSOLVERS_NAME = {
    "osqp": "osqp",
    "daqp": "daqp",
    "quadprog": "quadprog",
    "proxsuite": "proxqp",
    "clarabel": "clarabel",
    "highspy": "highs",
    "piqp": "piqp",
}
"""The qpsolvers name of each QP backend's Python package."""


def _project_backends() -> set[str]:
    """Return the qpsolvers names of the backends the dependencies and ``solvers`` extra install."""
    import re
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]

    def packages(requirements):
        for requirement in requirements:
            nested = re.fullmatch(r"dpl-aug-env\[(.+)\]", requirement)
            if nested:
                for extra in nested.group(1).split(","):
                    yield from packages(extras[extra])
            else:
                yield re.match(r"[A-Za-z0-9_.-]+", requirement).group(0).lower()

    names = set(packages(extras["solvers"])) | set(packages(project["dependencies"]))
    return {QPSOLVERS_NAME[n] for n in names if n in QPSOLVERS_NAME}


def test_every_backend_the_project_installs_is_available_and_compared():
    expected = _project_backends()
    assert expected == {"daqp", "osqp", "quadprog", "proxqp", "clarabel", "highs", "piqp"}
    missing = expected - set(qpsolvers.available_solvers)
    assert not missing, f"installed by the project but not available to qpsolvers: {missing}"
    # Each is compared with the sparse QP below, none skipped for want of a tolerance.
    assert expected <= set(BACKEND_TOL)


@pytest.mark.parametrize("active", [False, True], ids=["inactive", "active"])
@pytest.mark.parametrize("solver", qpsolvers.available_solvers)
def test_condensed_qp_matches_sparse_qp(solver, active):
    if solver not in BACKEND_TOL:
        pytest.skip(f"no tolerance recorded for backend {solver}")
    rng = np.random.default_rng(1 if active else 2)
    n_active_seen = 0
    for horizon in (4, 15, 30):
        problem = random_problem(rng, 3, horizon, active)
        weights, bounds, pos0, v0, ref_pos, ref_vel, u_prev = problem
        mpc = CondensedMPC(
            bounds,
            horizon,
            DT,
            weights,
            solver=solver,
            solver_options=BACKEND_OPTIONS.get(solver),
            force_qp=True,
        )
        plan = mpc.solve(pos0, v0, ref_pos, ref_vel, u_prev).copy()
        assert mpc.fallback_joints == [], mpc.status
        expected = reference_plans(*problem)
        scale = max(1.0, float(np.abs(expected).max()))
        np.testing.assert_allclose(plan, expected, rtol=0, atol=BACKEND_TOL[solver] * scale)
        theta, vel = mpc.predict(pos0, v0, expected)
        n_active_seen += int(
            np.isclose(theta, bounds.position_max, atol=1e-6).any()
            or np.isclose(theta, bounds.position_min, atol=1e-6).any()
            or np.isclose(np.abs(vel), bounds.velocity_max, atol=1e-6).any()
            or np.isclose(np.abs(expected), bounds.acceleration_max, atol=1e-6).any()
        )
    if active:
        assert n_active_seen >= 2, "the 'active' problems should have binding bounds"
    else:
        assert n_active_seen == 0


def braking_problem(horizon=30):
    """One joint at 2.8 rad/s, 0.6 rad below its 0 rad limit, its reference far beyond it.

    The elbow's case at 2x: it can stop (0.26 rad at 15 rad/s²), but a plan that only sees
    0.15 s ahead keeps speeding up until braking no longer fits. (0.6 rad: the start satisfies
    the braking row, θ + 0.2 s · θ̇ ≤ 0.)
    """
    bounds = JointBounds(np.array([-2.0]), np.array([0.0]), np.array([3.0]), np.array([15.0]))
    weights = MPCWeights.from_options(S=(1e4, 1.0), Q=(1e4, 1.0), R1=1e-3, R2=1e-5)
    return bounds, weights, np.array([-0.6]), np.array([2.8])


@pytest.mark.parametrize(
    "solver", [s for s in ("daqp", "clarabel", "piqp") if s in qpsolvers.available_solvers]
)
def test_terminal_braking_matches_sparse_qp_with_the_same_rows(solver):
    bounds, weights, pos0, v0 = braking_problem()
    n = 30
    ref_pos = np.full((n, 1), 0.5)
    ref_vel = np.full((n, 1), 3.0)
    mpc = CondensedMPC(bounds, n, DT, weights, solver=solver, terminal_braking=True)
    plan = mpc.solve(pos0, v0, ref_pos, ref_vel, np.zeros(1)).copy()
    assert mpc.qp_joints == [0] and mpc.fallback_joints == [], mpc.status
    c = 3.0 / 15.0
    expected, theta, vel = sparse_reference_plan(
        np.array([pos0[0], v0[0]]), 0.0, ref_pos[:, 0], ref_vel[:, 0], weights,
        (-2.0, 0.0, 3.0, 15.0), DT, braking=c,
    )  # fmt: skip
    np.testing.assert_allclose(plan[:, 0], expected, rtol=0, atol=BACKEND_TOL[solver] * 15)
    assert theta[-1] + c * vel[-1] == pytest.approx(0.0, abs=1e-6)  # the row binds
    plain, _, _ = sparse_reference_plan(
        np.array([pos0[0], v0[0]]), 0.0, ref_pos[:, 0], ref_vel[:, 0], weights,
        (-2.0, 0.0, 3.0, 15.0), DT,
    )  # fmt: skip
    assert np.abs(plain - expected).max() > 1.0  # and changes the plan
    # Far from the bounds it changes nothing: the unconstrained optimum, to the bit.
    far = CondensedMPC(bounds, n, DT, weights, solver=solver, terminal_braking=True)
    free = CondensedMPC(bounds, n, DT, weights, solver=solver)
    glide = -1.0 + 0.2 * DT * np.arange(1, n + 1)[:, None]
    args = (np.array([-1.0]), np.array([0.2]), glide, np.full((n, 1), 0.2))
    np.testing.assert_array_equal(far.solve(*args, np.zeros(1)), free.solve(*args, np.zeros(1)))
    assert far.status == "unconstrained"


@pytest.mark.parametrize("braking", [False, True])
def test_terminal_braking_keeps_a_run_at_a_position_limit_feasible(braking):
    bounds, _, pos0, v0 = braking_problem()
    smoother = make_smoother(
        "mpc", n_joints=1, control_period=DT, bounds=bounds, horizon=30,
        S=(1e4, 1.0), Q=(1e4, 1.0), R1=1e-3, R2=1e-5,
        terminal_braking=braking,
    )  # fmt: skip
    smoother.reset(pos0, velocity=v0)
    positions, fallbacks = [], 0
    for _ in range(8):  # waypoints beyond the limit, 50 ms apart, as a 2x policy sends them
        smoother.set_reference(np.array([[0.5]]), 0.05)
        for _ in range(10):
            setpoint = smoother.tick()
            positions.append(float(setpoint.position[0]))
            fallbacks += bool(smoother.last_tick_stats.fallback)
    if braking:
        assert fallbacks == 0 and max(positions) <= 1e-6
        assert positions[-1] == pytest.approx(0.0, abs=1e-3)  # it still reaches the limit
    else:
        assert fallbacks > 0  # the stream that made the hard QP infeasible


def test_shortcut_is_the_qp_optimum_when_no_bound_binds():
    rng = np.random.default_rng(3)
    for horizon in (1, 7, 30):
        problem = random_problem(rng, 4, horizon, active=False)
        weights, bounds, pos0, v0, ref_pos, ref_vel, u_prev = problem
        mpc = CondensedMPC(bounds, horizon, DT, weights)
        plan = mpc.solve(pos0, v0, ref_pos, ref_vel, u_prev).copy()
        assert mpc.qp_joints == [] and mpc.status == "unconstrained"
        expected = reference_plans(*problem)
        np.testing.assert_allclose(plan, expected, rtol=1e-7, atol=1e-7)


def test_shortcut_hands_binding_joints_to_the_backend():
    rng = np.random.default_rng(4)
    weights, bounds, pos0, v0, ref_pos, ref_vel, u_prev = random_problem(rng, 3, 20, True)
    unbounded = CondensedMPC(JointBounds.unbounded(3), 20, DT, weights)
    free = unbounded.solve(pos0, v0, ref_pos, ref_vel, u_prev).copy()
    theta, vel = unbounded.predict(pos0, v0, free)
    violated = [
        j
        for j in range(3)
        if (theta[:, j] > bounds.position_max[j]).any()
        or (theta[:, j] < bounds.position_min[j]).any()
        or (np.abs(vel[:, j]) > bounds.velocity_max[j]).any()
        or (np.abs(free[:, j]) > bounds.acceleration_max[j]).any()
    ]
    assert violated, "the problem should violate some bound when unconstrained"
    mpc = CondensedMPC(bounds, 20, DT, weights, solver="piqp")
    mpc.solve(pos0, v0, ref_pos, ref_vel, u_prev)
    assert mpc.qp_joints == violated


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), horizon=st.integers(1, 25))
def test_plan_never_violates_a_bound(seed, horizon):
    rng = np.random.default_rng(seed)
    weights, bounds, pos0, v0, ref_pos, ref_vel, u_prev = random_problem(rng, 2, horizon, True)
    mpc = CondensedMPC(bounds, horizon, DT, weights)
    plan = mpc.solve(pos0, v0, ref_pos, ref_vel, u_prev).copy()
    assert mpc.fallback_joints == []
    theta, vel = mpc.predict(pos0, v0, plan)
    tol = 1e-6
    assert (np.abs(plan) <= bounds.acceleration_max + 1e-12).all()
    assert (theta <= bounds.position_max + tol).all() and (theta >= bounds.position_min - tol).all()
    assert (np.abs(vel) <= bounds.velocity_max + tol).all()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    r1=st.floats(1e-5, 1.0),
    factor=st.floats(1.5, 100.0),
)
def test_raising_r1_never_increases_planned_input_change(seed, r1, factor):
    rng = np.random.default_rng(seed)
    ref_pos = np.cumsum(rng.normal(0, 0.02, (20, 2)), axis=0)
    ref_vel = np.gradient(ref_pos, DT, axis=0)
    changes = []
    for weight in (r1, r1 * factor):
        w = MPCWeights.from_options(S=(1e4, 1.0), Q=(1e4, 1.0), R1=weight, R2=1e-4)
        mpc = CondensedMPC(JointBounds.unbounded(2), 20, DT, w)
        u = mpc.solve([0.0, 0.1], [0.0, -0.5], ref_pos, ref_vel, [1.0, -2.0]).copy()
        changes.append(float(np.sum(np.diff(np.vstack([[1.0, -2.0], u]), axis=0) ** 2)))
    assert changes[1] <= changes[0] * (1 + 1e-9) + 1e-12


def jerky_stream(rng, n_waypoints, n_joints):
    """Return a 10 Hz random motion with jitter [rad], shape (n_waypoints, n_joints)."""
    smooth = np.cumsum(np.cumsum(rng.normal(0, 0.01, (n_waypoints, n_joints)), axis=0), axis=0)
    return 0.3 * np.tanh(smooth) + rng.normal(0, 0.01, (n_waypoints, n_joints))


def run_stream(smoother, waypoints, period, preview=4):
    smoother.reset(waypoints[0])
    ticks = round(period / smoother.control_period)
    out = []
    for i in range(1, waypoints.shape[0]):
        smoother.set_reference(waypoints[i : i + preview], period)
        for _ in range(ticks):
            sp = smoother.tick()
            out.append(np.vstack([sp.position, sp.velocity, sp.acceleration]))
    return np.array(out)


def mean_abs_jerk(positions, dt):
    return float(np.abs(np.diff(positions, n=3, axis=0)).mean() / dt**3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_raising_r1_lowers_executed_jerk(seed):
    waypoints = jerky_stream(np.random.default_rng(seed), 40, 3)
    jerks = []
    for r1 in (1e-3, 1e-2, 1e-1):
        s = make_smoother("mpc", n_joints=3, horizon=20, R1=r1)
        jerks.append(mean_abs_jerk(run_stream(s, waypoints, 0.05)[:, 0], DT))
    assert jerks[0] > jerks[1] > jerks[2]


def test_tracks_a_feasible_reference_with_small_error():
    t = 0.05 * np.arange(60)
    waypoints = 0.4 * np.sin(np.column_stack([2.0 * t, 3.0 * t + 1.0]))
    bounds = JointBounds([-1, -1], [1, 1], [3.0, 3.0], [30.0, 30.0])
    s = make_smoother("mpc", n_joints=2, bounds=bounds)
    traj = run_stream(s, waypoints, 0.05)
    at_waypoints = traj[9::10, 0][: len(waypoints) - 1]
    err = np.abs(at_waypoints - waypoints[1:])
    # The start transient settles within a few waypoints; the last have no preview left.
    assert err[5:-3].max() < 1e-2
    assert np.median(err[5:-3]) < 1e-3
    assert s.stats_summary()["fallbacks"] == 0


def test_setpoints_stay_within_bounds_on_a_binding_stream():
    rng = np.random.default_rng(5)
    waypoints = 2.0 * jerky_stream(rng, 60, 4)
    bounds = JointBounds(np.full(4, -0.5), np.full(4, 0.5), np.full(4, 1.5), np.full(4, 30.0))
    s = make_smoother("mpc", n_joints=4, bounds=bounds, horizon=15)
    traj = run_stream(s, waypoints, 0.05)
    pos, vel, acc = traj[:, 0], traj[:, 1], traj[:, 2]
    assert (pos <= 0.5).all() and (pos >= -0.5).all()
    assert (np.abs(vel) <= 1.5).all() and (np.abs(acc) <= 30.0).all()
    summary = s.stats_summary()
    assert 0 < summary["qp_ticks"] < summary["ticks"]
    assert summary["fallbacks"] == 0


def test_infeasible_start_falls_back_and_recovers():
    bounds = JointBounds([-0.5, -0.5], [0.5, 0.5], [1.0, 1.0], [5.0, 5.0])
    s = make_smoother("mpc", n_joints=2, bounds=bounds, horizon=10, solver="piqp")
    s.reset([0.7, 0.0], velocity=[0.0, 3.0])  # outside the position and velocity bounds
    s.set_reference([[0.0, 0.0]], 0.05)
    first = s.tick()
    stats = s.last_tick_stats
    assert stats.fallback and stats.qp_sent and stats.status.startswith("soft")
    assert (np.abs(first.position) <= 0.5).all() and (np.abs(first.velocity) <= 1.0).all()
    for _ in range(60):
        sp = s.tick()
        assert (np.abs(sp.position) <= 0.5).all() and (np.abs(sp.velocity) <= 1.0).all()
    assert not s.last_tick_stats.fallback
    assert s.stats_summary()["fallbacks"] >= 1


def test_failing_backend_uses_the_shifted_plan(monkeypatch):
    bounds = JointBounds([-0.2], [0.2], [0.5], [5.0])
    s = make_smoother("mpc", n_joints=1, bounds=bounds, horizon=10)
    s.reset([0.0])
    s.set_reference([[0.15]], 0.05)
    for _ in range(3):
        s.tick()

    def broken(*args, **kwargs):
        raise RuntimeError("backend crashed")

    monkeypatch.setattr(qpsolvers, "solve_problem", broken)
    s.set_reference([[2.0]], 0.05)  # far outside: needs the QP
    with pytest.warns(RuntimeWarning, match="raised RuntimeError") as caught:
        for _ in range(10):
            sp = s.tick()
            assert abs(sp.position[0]) <= 0.2 and abs(sp.velocity[0]) <= 0.5
            assert abs(sp.acceleration[0]) <= 5.0
    assert len(caught) == 1, "the cause is told once, not every tick"
    stats = s.last_tick_stats
    assert stats.fallback and stats.status.startswith("shifted")
    summary = s.stats_summary()
    assert summary["solver_errors"] == 20  # 10 ticks, the hard and the soft QP each
    assert summary["fallbacks"] == 10
    s.reset([0.0])
    assert s.stats_summary()["solver_errors"] == 0


def test_unknown_solver_options_are_refused_at_construction():
    with pytest.raises(ValueError, match=r"osqp backend rejects solver_options \['bogus'\]"):
        make_smoother("mpc", 8, solver="osqp", solver_options={"bogus": 1})
    make_smoother("mpc", 8, solver="osqp", solver_options={"eps_abs": 1e-6})  # a real option


def test_mpc_on_a_subset_of_joints_interpolates_the_others():
    waypoints = jerky_stream(np.random.default_rng(6), 20, 4)
    mpc = make_smoother("mpc", n_joints=4, mpc_joints=[0, 2])
    lin = make_smoother("linear", n_joints=4)
    full = make_smoother("mpc", n_joints=4)
    a, b, c = (run_stream(s, waypoints, 0.05) for s in (mpc, lin, full))
    np.testing.assert_allclose(a[:, :, [1, 3]], b[:, :, [1, 3]])
    np.testing.assert_allclose(a[:, :, [0, 2]], c[:, :, [0, 2]], atol=1e-12)


def test_reset_clears_warm_start_and_statistics():
    waypoints = jerky_stream(np.random.default_rng(7), 10, 2)
    s = make_smoother("mpc", n_joints=2)
    first = run_stream(s, waypoints, 0.05)
    assert s.stats_summary()["ticks"] == 90
    second = run_stream(s, waypoints, 0.05)
    np.testing.assert_array_equal(first, second)
    assert s.stats_summary()["ticks"] == 90


def test_reference_options_change_the_plan():
    waypoints = jerky_stream(np.random.default_rng(8), 10, 1)
    runs = {}
    for interp in ("linear", "zoh"):
        for vel in ("finite_difference", "constant"):
            s = make_smoother(
                "mpc", n_joints=1, reference_interpolation=interp, reference_velocity=vel
            )
            runs[interp, vel] = run_stream(s, waypoints, 0.05)
    keys = list(runs)
    for i, ka in enumerate(keys):
        for kb in keys[i + 1 :]:
            assert not np.allclose(runs[ka], runs[kb]), (ka, kb)


def test_non_integer_tick_ratio_is_handled():
    waypoints = jerky_stream(np.random.default_rng(9), 12, 2)
    s = make_smoother("mpc", n_joints=2, control_period=0.004)
    s.reset(waypoints[0])
    carry = 0.0
    for i in range(1, len(waypoints)):
        s.set_reference(waypoints[i:], 0.05)
        carry += 0.05 / 0.004
        n = round(carry)
        carry -= n
        for _ in range(n):
            sp = s.tick()
            assert np.isfinite(sp.position).all()
    assert np.abs(sp.position - waypoints[-1]).max() < 0.05


def test_weights_accept_scalars_pairs_and_matrices():
    for value in (10.0, (10.0, 1.0), [[10.0, 0.5], [0.5, 1.0]]):
        make_smoother("mpc", n_joints=1, S=value, Q=value)
    m = make_smoother("mpc", n_joints=1, S=5.0, R1=0.1)
    np.testing.assert_array_equal(m.weights.S, 5.0 * np.eye(2))
    assert m.weights.R1 == 0.1
    np.testing.assert_array_equal(m.weights.Q, np.diag([3e3, 1.0]))  # the default


def test_weights_are_taken_one_way_as_keywords():
    with pytest.raises(ValueError, match="the mpc smoother takes no option 'weights'; its options"):
        make_smoother("mpc", n_joints=1, weights={"S": 5.0})


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"horizon": 0}, "horizon must be >= 1"),
        ({"horizon": -3}, "horizon must be >= 1"),
        ({"horizon": 2.5}, "horizon must be an int"),
        ({"R1": -1.0}, "R1 must be finite and >= 0"),
        ({"R2": -1e-3}, "R2 must be finite and >= 0"),
        ({"Q": -1.0}, "Q must be positive semi-definite"),
        ({"S": [[1.0, 2.0], [0.0, 1.0]]}, "S must be symmetric"),
        ({"Q": [[1.0, 3.0], [3.0, 1.0]]}, "Q must be positive semi-definite"),
        ({"S": (1.0, -2.0)}, "S must be positive semi-definite"),
        ({"R1": float("nan")}, "R1 must be finite"),
        ({"S": np.ones(3)}, "S must be a scalar, a pair or a 2x2 matrix"),
        ({"R3": 1.0}, "the mpc smoother takes no option .R3."),
        ({"weights": {"R1": 1.0}}, "the mpc smoother takes no option .weights."),
        ({"R1": 0.0, "R2": 0.0, "Q": 0.0, "S": 0.0}, "the MPC Hessian is zero"),
        ({"reference_interpolation": "cubic"}, "reference_interpolation must be 'linear' or 'zoh'"),
        ({"reference_velocity": "predicted"}, "reference_velocity must be 'finite_difference' or"),
        ({"mpc_joints": [0, 0]}, "mpc_joints has duplicates"),
        ({"mpc_joints": [5]}, r"mpc_joints \[5\] out of range for 2 joints"),
        ({"mpc_joints": []}, "mpc_joints must not be empty"),
        ({"solver": "not-a-solver"}, "unknown QP backend 'not-a-solver'; installed"),
        ({"solver_options": 3}, "solver_options must be a mapping"),
        ({"soft_penalty": 0.0}, "soft_penalty must be finite and > 0"),
    ],
)
def test_bad_options_raise_value_error(options, message):
    with pytest.raises(ValueError, match=message):
        make_smoother("mpc", n_joints=2, **options)


def test_missing_backend_names_installed_ones_and_extra(monkeypatch):
    monkeypatch.setattr(qpsolvers, "available_solvers", ["piqp"])
    with pytest.raises(MissingDependencyError, match="daqp") as info:
        make_smoother("mpc", n_joints=2, solver="daqp")
    msg = str(info.value)
    assert "piqp" in msg and "pip install dpl-aug-env[daqp]" in msg
    with pytest.raises(ValueError, match="installed"):
        make_smoother("mpc", n_joints=2, solver="nope")
    assert resolve_solver(None) == "piqp"


NAN = "waypoints contain NaN or inf"
SHAPE = r"waypoints must have shape \(P, 2\) with P >= 1"
PERIOD = r"waypoint_period must be finite and > 0 \[s\]"


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda s: s.set_reference([[np.nan, 0.0]], 0.05), NAN),
        (lambda s: s.set_reference([[np.inf, 0.0]], 0.05), NAN),
        (lambda s: s.set_reference(np.zeros((2, 3)), 0.05), SHAPE),
        (lambda s: s.set_reference(np.zeros((0, 2)), 0.05), SHAPE),
        (lambda s: s.set_reference(np.zeros((2, 2, 1)), 0.05), SHAPE),
        (lambda s: s.set_reference([[0.0, 0.0]], 0.0), PERIOD),
        (lambda s: s.set_reference([[0.0, 0.0]], -0.05), PERIOD),
        (lambda s: s.set_reference([[0.0, 0.0]], float("nan")), PERIOD),
        (lambda s: s.reset([0.0, np.nan]), "position contains NaN"),
        (lambda s: s.reset([0.0, 0.0, 0.0]), r"position must have shape \(2,\)"),
        (lambda s: s.reset([0.0, 0.0], velocity=[np.inf, 0.0]), "velocity must be finite"),
    ],
)
def test_bad_stream_input_raises_value_error(call, message):
    s = make_smoother("mpc", n_joints=2)
    s.reset([0.0, 0.0])
    with pytest.raises(ValueError, match=message):
        call(s)


def _osqp_run(ticks=300, **options):
    s = make_smoother("mpc", n_joints=2, solver="osqp", force_qp=True, **options)
    s.reset([0.0, 0.0])
    for k in range(ticks):
        if k % 10 == 0:
            s.set_reference([[0.8 * np.sin(k / 20), -0.9]], 0.05)
        s.tick()
    return s


def test_an_osqp_run_prints_nothing(capfd):
    pytest.importorskip("osqp")
    s = _osqp_run(300)
    out, err = capfd.readouterr()
    assert (out, err) == ("", ""), "OSQP's per-solve lines (e.g. 'Polishing not needed') leak"
    assert s.stats_summary()["qp_ticks"] == 300


def test_repeated_backend_warnings_are_counted_and_reported_once(capfd):
    pytest.importorskip("osqp")
    with pytest.warns(RuntimeWarning, match="osqp backend warned: .*maximum iterations") as got:
        s = _osqp_run(100, solver_options={"max_iter": 1})
    assert len(got) == 1, "a repeated backend warning is reported once per run"
    summary = s.stats_summary()
    assert summary["solver_warnings"] >= 100, summary
    assert capfd.readouterr() == ("", "")
    s.reset([0.0, 0.0])
    assert s.stats_summary()["solver_warnings"] == 0
