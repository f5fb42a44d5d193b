"""Benchmark the MPC smoother's backends against the paper's stack (CasADi + OSQP).

Usage::

    python benchmarks/bench_mpc.py --joints 8 --horizon 30 --json out/bench_mpc.json

Same as ``dpl-aug bench mpc``; prints a Markdown table and optionally writes the JSON result.
"""

from __future__ import annotations

import sys

import dpl_aug_env  # noqa: F401  (import before mujoco; registers the ids)
from dpl_aug_env.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "mpc", *sys.argv[1:]]))
