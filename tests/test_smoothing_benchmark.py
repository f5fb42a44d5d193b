"""The MPC benchmark runs end to end on a short stream and reports what the CLI needs."""

from __future__ import annotations

import json

import pytest

from dpl_aug_env.smoothing.benchmark import format_mpc_benchmark, run_mpc_benchmark


@pytest.mark.parametrize("baseline", [False, True])
def test_benchmark_reports_backends_baseline_and_floor(baseline):
    if baseline:
        pytest.importorskip("casadi")
    result = run_mpc_benchmark(
        joints=2, horizon=5, ticks=60, solvers=["piqp"], progress=False, baseline=baseline
    )
    json.dumps(result)  # JSON-ready
    names = [b["solver"] for b in result["backends"]]
    assert "piqp" in names and result["default_solver"] in names
    for b in result["backends"]:
        assert {"solver", "median_s", "p99_s", "agrees"} <= set(b)
        assert b["agrees"] and b["median_s"] > 0
    assert result["floor"]["median_s"] > 0
    if baseline:
        assert result["speedup_vs_baseline"] > 0 and result["baseline"]["median_s"] > 0
    else:
        assert result["speedup_vs_baseline"] is None
    table = format_mpc_benchmark(result)
    assert table.count("| mpc, ") == len(names) and "floor" in table
