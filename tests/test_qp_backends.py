"""The MPC on several QP backends in closed loop (:mod:`dpl_aug_env.qp_backends`)."""

from __future__ import annotations

import pytest

from dpl_aug_env.qp_backends import backend_rows, default_solvers, run_backend_comparison

SHORT = {"policy": "expert", "speeds": [2.0], "episodes": 1, "max_steps": 45, "progress": False}
"""One seed, 45 steps at 2x (2.25 s simulated: past the 2 s departure window)."""


@pytest.fixture(scope="module")
def two_backends():
    return run_backend_comparison(solvers=["daqp", "quadprog"], **SHORT)


def test_the_reference_is_daqp_and_every_installed_backend_is_listed():
    from dpl_aug_env.smoothing.mpc import installed_backends

    solvers = default_solvers()
    assert solvers[0] == "daqp"
    assert sorted(solvers) == sorted(installed_backends())


def test_two_exact_dense_solvers_give_the_same_episode(two_backends):
    rows = {row["solver"]: row for row in two_backends["backends"]}
    assert set(rows) == {"daqp", "quadprog"}
    assert rows["daqp"]["departure_max_rad"] == 0.0  # the reference against itself
    assert 0.0 <= rows["quadprog"]["departure_max_rad"] < 1e-4  # the same QP, solved exactly
    assert rows["quadprog"]["outcome_differs"] == 0
    for row in rows.values():
        assert row["episodes"] == 1 and row["solver_errors"] == 0
        assert 0.0 <= row["ticks_over_period"] <= 1.0
        assert row["tick_time_median_s"] <= row["tick_time_p99_s"]


def test_a_finished_result_is_resumed_without_running_again(two_backends):
    calls = []
    again = run_backend_comparison(
        solvers=["daqp", "quadprog"], previous=two_backends, on_seed=calls.append, **SHORT
    )
    assert calls == []
    assert again["backends"] == two_backends["backends"]
    assert (
        backend_rows(two_backends["seeds_done"], [2.0], ["daqp", "quadprog"]) == again["backends"]
    )


def test_other_settings_are_not_resumed(two_backends):
    with pytest.raises(ValueError, match=r"made with other settings.*--overwrite"):
        run_backend_comparison(solvers=["daqp", "osqp"], previous=two_backends, **SHORT)


def test_unknown_and_repeated_backends_are_refused():
    with pytest.raises(ValueError, match=r"not installed: \['gurobi'\].*pip install"):
        run_backend_comparison(solvers=["daqp", "gurobi"], **SHORT)
    with pytest.raises(ValueError, match="each backend once"):
        run_backend_comparison(solvers=["daqp", "daqp"], **SHORT)
    for bad in (0.0, float("nan")):
        with pytest.raises(ValueError, match="speed must be a real number in"):
            run_backend_comparison(solvers=["daqp"], **{**SHORT, "speeds": [bad]})
    with pytest.raises(ValueError, match="backend must be one of process, ray"):
        run_backend_comparison(solvers=["daqp"], backend="dask", **SHORT)


def test_an_option_goes_to_its_backend_only():
    from dpl_aug_env.cli.backends import _solver_options, solver_option
    from dpl_aug_env.qp_backends import backend_condition

    parsed = _solver_options([solver_option("highs:time_limit=0.05")])
    assert parsed == {"highs": {"time_limit": 0.05}}
    assert backend_condition(2.0, "highs", parsed["highs"]).smoother_options() == {
        "solver": "highs",
        "solver_options": {"time_limit": 0.05},
    }
    assert backend_condition(2.0, "daqp").smoother_options() == {"solver": "daqp"}
    with pytest.raises(ValueError, match=r"solver options for backends not run: \['highs'\]"):
        run_backend_comparison(solvers=["daqp"], solver_options=parsed, **SHORT)
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match="expected SOLVER:KEY=VALUE"):
        solver_option("time_limit=0.05")


def test_a_corrupt_result_is_reported_and_left_as_it_was(tmp_path, capsys):
    from dpl_aug_env.cli import main
    from dpl_aug_env.cli.args import load_previous

    bad = tmp_path / "backends.json"
    bad.write_text("{not json")
    argv = ["backends", "--policy", "expert", "--episodes", "1", "--speeds", "2",
            "--solvers", "daqp", "--json", str(bad)]  # fmt: skip
    assert main(argv) == 2
    assert "is not readable JSON" in capsys.readouterr().err
    assert bad.read_text() == "{not json"  # nothing written over it
    assert load_previous(str(bad), overwrite=True) is None
    assert load_previous(str(tmp_path / "missing.json"), overwrite=False) is None
