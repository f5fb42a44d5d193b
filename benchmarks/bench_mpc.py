"""Benchmark the MPC smoother's backends against the paper's stack (CasADi + OSQP).

Usage::

    python benchmarks/bench_mpc.py --joints 8 --horizon 30 --json out/bench_mpc.json

Same as ``dpl-aug bench mpc``; prints a Markdown table and optionally writes the JSON result.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from dpl_aug_env.smoothing.benchmark import format_mpc_benchmark, run_mpc_benchmark


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the benchmark, print the table and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", type=int, default=8, help="joints under MPC (default 8)")
    parser.add_argument("--horizon", type=int, default=30, help="N_m in ticks (default 30)")
    parser.add_argument("--ticks", type=int, default=4000, help="control ticks (default 4000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the reference stream")
    parser.add_argument("--solvers", nargs="*", default=None, help="backends (default: all)")
    parser.add_argument("--no-baseline", action="store_true", help="skip CasADi + OSQP")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the result here")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    result = run_mpc_benchmark(
        joints=args.joints,
        horizon=args.horizon,
        ticks=args.ticks,
        seed=args.seed,
        solvers=args.solvers,
        progress=not args.quiet,
        baseline=not args.no_baseline,
    )
    print(format_mpc_benchmark(result))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
