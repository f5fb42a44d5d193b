"""The smoother interface, the registry and the non-MPC smoothers."""

from __future__ import annotations

import ast
import builtins
import pathlib
from types import SimpleNamespace

import numpy as np
import pytest

import dpl_aug_env.smoothing as smoothing
from dpl_aug_env.smoothing import (
    JointBounds,
    MissingDependencyError,
    Setpoint,
    list_smoothers,
    make_smoother,
)
from dpl_aug_env.smoothing.minjerk import quintic_coefficients

BOUNDS3 = JointBounds([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [4.0, 4.0, 4.0], [40.0, 40.0, 40.0])


def test_registry_names_and_unknown_name():
    assert set(list_smoothers()) >= {"zoh", "linear", "minjerk", "ruckig", "mpc"}
    with pytest.raises(ValueError, match="spline") as info:
        make_smoother("spline", n_joints=2)
    for name in list_smoothers():
        assert name in str(info.value)


def test_smoothing_package_imports_only_numpy_scipy_qpsolvers():
    allowed = {"numpy", "scipy", "qpsolvers", "dpl_aug_env", "__future__"}
    stdlib = {"math", "time", "abc", "collections", "dataclasses", "typing", "platform", "os"}
    stdlib |= {"sys", "json", "argparse", "statistics", "warnings", "functools", "contextlib", "io"}
    lazy = {"ruckig", "casadi"}
    folder = pathlib.Path(smoothing.__file__).parent
    for path in folder.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:  # module level only: lazy imports live inside functions
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for name in names:
                top = name.split(".")[0]
                assert top in allowed | stdlib, f"{path.name} imports {name} at module level"
                assert top not in lazy


@pytest.mark.parametrize("name", ["zoh", "linear", "minjerk", "ruckig", "mpc"])
def test_every_smoother_streams_setpoints_of_the_right_shape(name):
    if name == "ruckig":
        pytest.importorskip("ruckig")
    s = make_smoother(name, n_joints=3, bounds=BOUNDS3)
    s.reset([0.1, -0.2, 0.3])
    rng = np.random.default_rng(0)
    for _ in range(5):
        s.set_reference(rng.uniform(-0.5, 0.5, (3, 3)), 0.05)
        for _ in range(10):
            sp = s.tick()
            assert isinstance(sp, Setpoint)
            for arr in sp:
                assert arr.shape == (3,) and np.isfinite(arr).all()
            assert (np.abs(sp.position) <= 1.0).all()
    summary = s.stats_summary()
    assert summary["ticks"] == 50 and summary["smoother"] == name
    stats = s.stats
    assert stats["solve_time"].shape == (50,) and len(stats["status"]) == 50
    assert s.last_tick_stats.solve_time >= 0


@pytest.mark.parametrize("name", ["zoh", "linear", "minjerk", "mpc"])
def test_reset_makes_runs_repeatable(name):
    s = make_smoother(name, n_joints=2)

    def run():
        s.reset([0.0, 0.0])
        out = []
        for wp in ([0.1, 0.2], [0.3, -0.1], [0.0, 0.0]):
            s.set_reference([wp], 0.05)
            out += [s.tick().position for _ in range(10)]
        return np.array(out)

    np.testing.assert_array_equal(run(), run())
    assert s.stats_summary()["ticks"] == 30


def test_linear_interpolates_between_waypoints():
    s = make_smoother("linear", n_joints=1, control_period=0.01)
    s.reset([0.0])
    s.set_reference([[1.0]], 0.05)
    got = [s.tick() for _ in range(5)]
    np.testing.assert_allclose([g.position[0] for g in got], [0.2, 0.4, 0.6, 0.8, 1.0])
    np.testing.assert_allclose([g.velocity[0] for g in got], 20.0)
    assert all(g.acceleration[0] == 0.0 for g in got)
    s.set_reference([[0.0], [-1.0]], 0.05)
    got = [s.tick().position[0] for _ in range(10)]
    np.testing.assert_allclose(got, [0.8, 0.6, 0.4, 0.2, 0.0, -0.2, -0.4, -0.6, -0.8, -1.0])
    assert s.tick().position[0] == -1.0  # held beyond the preview


def test_linear_starts_each_interval_where_the_reference_is():
    s = make_smoother("linear", n_joints=1, control_period=0.01)
    s.reset([0.0])
    s.set_reference([[1.0]], 0.05)
    for _ in range(4):  # one tick short of the waypoint
        s.tick()
    s.set_reference([[0.8]], 0.05)
    np.testing.assert_allclose(s.tick().position, [0.8])  # 0.8 -> 0.8: flat
    np.testing.assert_allclose(s.tick().velocity, [0.0], atol=1e-12)


def test_zoh_holds_the_target():
    s = make_smoother("zoh", n_joints=2, control_period=0.01)
    s.reset([0.0, 0.0])
    s.set_reference([[1.0, 2.0], [3.0, 4.0]], 0.05)
    got = np.array([s.tick().position for _ in range(7)])
    np.testing.assert_allclose(got[:5], [[1.0, 2.0]] * 5)
    np.testing.assert_allclose(got[5:], [[3.0, 4.0]] * 2)


def test_positions_are_clipped_to_bounds():
    for name in ("zoh", "linear", "minjerk"):
        s = make_smoother(name, n_joints=3, bounds=BOUNDS3)
        s.reset([0.0, 0.0, 0.0])
        s.set_reference([[5.0, -5.0, 0.5]], 0.05)
        for _ in range(12):
            sp = s.tick()
        assert (np.abs(sp.position) <= 1.0).all()


def test_quintic_meets_its_boundary_conditions():
    rng = np.random.default_rng(1)
    p0, v0, a0, p1, v1, a1 = rng.normal(size=(6, 4))
    c = quintic_coefficients(p0, v0, a0, p1, v1, a1, 0.3)
    t = 0.3
    powers = np.array([t**i for i in range(6)])
    np.testing.assert_allclose(powers @ c, p1)
    np.testing.assert_allclose(np.array([i * t ** (i - 1) for i in range(1, 6)]) @ c[1:], v1)
    np.testing.assert_allclose(
        np.array([i * (i - 1) * t ** (i - 2) for i in range(2, 6)]) @ c[2:], a1
    )
    # At t = 0 the polynomial is c0 + c1 t + c2 t^2 + ...: position c0, speed c1, acceleration 2 c2.
    np.testing.assert_allclose(c[0], p0)
    np.testing.assert_allclose(c[1], v0)
    np.testing.assert_allclose(2 * c[2], a0)


def test_minjerk_reaches_waypoints_and_is_continuous():
    s = make_smoother("minjerk", n_joints=1, control_period=0.01)
    s.reset([0.0])
    waypoints = [0.3, 0.5, 0.2, 0.2]
    traj = []
    for i, w in enumerate(waypoints):
        s.set_reference([[w]] + [[x] for x in waypoints[i + 1 :]], 0.05)
        traj += [s.tick() for _ in range(5)]
    np.testing.assert_allclose([traj[4 + 5 * i].position[0] for i in range(4)], waypoints)
    # Each segment ends with zero acceleration and the next starts from the reached state (C2).
    np.testing.assert_allclose([traj[4 + 5 * i].acceleration[0] for i in range(4)], 0, atol=1e-8)
    np.testing.assert_allclose(traj[4].velocity, (0.5 - 0.0) / 0.1)  # central difference


def test_ruckig_respects_its_limits():
    pytest.importorskip("ruckig")
    s = make_smoother("ruckig", n_joints=3, bounds=BOUNDS3, jerk_max=400.0)
    s.reset([0.0, 0.0, 0.0])
    vel, acc = [], []
    for w, ticks in (([0.5, -0.5, 0.2], 30), ([0.9, 0.0, -0.3], 30), ([0.0, 0.0, 0.0], 200)):
        s.set_reference([w], 0.05)
        for _ in range(ticks):
            sp = s.tick()
            vel.append(sp.velocity)
            acc.append(sp.acceleration)
    assert np.abs(vel).max() <= 4.0 + 1e-9 and np.abs(acc).max() <= 40.0 + 1e-9
    np.testing.assert_allclose(sp.position, 0.0, atol=1e-9)
    assert s.stats_summary()["fallbacks"] == 0


def test_ruckig_needs_finite_limits():
    pytest.importorskip("ruckig")
    with pytest.raises(ValueError, match="velocity_max"):
        make_smoother("ruckig", n_joints=2)
    make_smoother("ruckig", n_joints=2, velocity_max=1.0, acceleration_max=10.0)


def test_missing_ruckig_gives_install_hint(monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "ruckig":
            raise ImportError("No module named 'ruckig'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(MissingDependencyError, match=r"pip install dpl-aug-env\[bench\]"):
        make_smoother("ruckig", n_joints=2, bounds=JointBounds.unbounded(2))


def test_joint_bounds_validation_and_helpers():
    b = JointBounds([-1, -np.inf], [1, np.inf], [2, np.inf], [3, 4])
    assert b.n_joints == 2 and not b.is_unbounded
    assert JointBounds.unbounded(3).is_unbounded
    limits = SimpleNamespace(
        position_min=np.arange(4) - 5.0,
        position_max=np.arange(4) + 5.0,
        velocity_max=np.ones(4),
        acceleration_max=np.full(4, 2.0),
        torque_max=np.ones(4),
    )
    sub = JointBounds.from_limits(limits, joints=[3, 1])
    np.testing.assert_array_equal(sub.position_min, [-2.0, -4.0])
    with pytest.raises(ValueError, match="read-only"):
        b.position_min[0] = 0.0
    for args, message in (
        (([1.0], [0.0], [1.0], [1.0]), r"position_min > position_max for joints \[0\]"),
        (([0.0], [1.0], [0.0], [1.0]), r"velocity_max must be > 0, got \[0.0\]"),
        (([0.0], [1.0], [1.0], [-1.0]), r"acceleration_max must be > 0, got \[-1.0\]"),
        (([np.nan], [1.0], [1.0], [1.0]), "position_min contains NaN"),
        (([0.0, 0.0], [1.0], [1.0], [1.0]), r"position_max must have shape \(2,\)"),
        (([np.inf], [np.inf], [1.0], [1.0]), r"position_min cannot be \+inf"),
        (([], [], [], []), "position_min must be a non-empty vector"),
    ):
        with pytest.raises(ValueError, match=message):
            JointBounds(*args)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_joints": 0}, "n_joints must be >= 1, got 0"),
        ({"n_joints": 2.0}, "n_joints must be an int, got 2.0"),
        ({"n_joints": 2, "control_period": 0.0}, "control_period must be finite and > 0"),
        ({"n_joints": 2, "control_period": -0.005}, "control_period must be finite and > 0"),
        ({"n_joints": 2, "control_period": float("inf")}, "control_period must be finite"),
        ({"n_joints": 2, "bounds": JointBounds.unbounded(3)}, "bounds are for 3 joints"),
        ({"n_joints": 2, "bounds": "tight"}, "bounds must be a JointBounds or None, got str"),
    ],
)
@pytest.mark.parametrize("name", ["zoh", "linear", "minjerk", "mpc"])
def test_bad_construction_raises_value_error(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_smoother(name, **kwargs)


@pytest.mark.parametrize("name", ["zoh", "linear", "minjerk", "mpc"])
def test_bad_reference_raises_value_error(name):
    s = make_smoother(name, n_joints=2)
    with pytest.raises(RuntimeError, match=r"call reset\(position\) before tick\(\)"):
        s.tick()
    s.reset([0.0, 0.0])
    shape = r"waypoints must have shape \(P, 2\) with P >= 1"
    period_message = r"waypoint_period must be finite and > 0 \[s\] \(speed must be > 0\)"
    for waypoints, period, message in (
        ([[np.nan, 0.0]], 0.05, "waypoints contain NaN or inf"),
        ([[0.0, -np.inf]], 0.05, "waypoints contain NaN or inf"),
        (np.zeros((1, 3)), 0.05, shape),
        (np.zeros((0, 2)), 0.05, shape),
        ([[0.0, 0.0]], 0.0, period_message),
        ([[0.0, 0.0]], -1.0, period_message),
    ):
        with pytest.raises(ValueError, match=message):
            s.set_reference(waypoints, period)


def test_ruckig_errors_fall_back_instead_of_raising():
    ruckig = pytest.importorskip("ruckig")
    bounds = JointBounds([-2.0], [2.0], [2.4], [12.0])
    s = make_smoother("ruckig", n_joints=1, bounds=bounds)
    s.reset([0.0])
    real = s._otg

    class SyncFails:
        """Ruckig's generator, except that synchronised updates raise as Ruckig can."""

        def update(self, inp, out):
            if inp.minimum_duration is not None:
                raise ruckig.RuckigError("error in step 2 in dof: 0 for t sync: 0.000000")
            return real.update(inp, out)

    s._otg = SyncFails()
    s.set_reference([[0.3]], 0.05)
    positions = [s.tick().position[0] for _ in range(200)]
    stats = s.stats_summary()
    assert stats["fallbacks"] == 1  # one failed synchronised update, then time-optimal
    assert abs(positions[-1] - 0.3) < 1e-9
    assert max(abs(np.diff(positions))) <= 2.4 * 0.005 + 1e-12


def test_an_option_a_smoother_does_not_take_is_refused_with_the_ones_it_takes():
    with pytest.raises(ValueError, match=r"takes no option 'bogus'; its options: horizon, .*"
                                         r"terminal_braking"):  # fmt: skip
        make_smoother("mpc", n_joints=2, bogus=1)
    with pytest.raises(ValueError, match="its options: none"):
        make_smoother("linear", n_joints=2, horizon=3)
    assert make_smoother("mpc", n_joints=2, horizon=3).__class__.__name__ == "MPCSmoother"
