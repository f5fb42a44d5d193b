"""Benchmark the environment: real-time factor of ``env.step`` and its overhead over ``mj_step``.

Usage::

    python benchmarks/bench_env.py --steps 150 --json out/bench_env.json

Same as ``dpl-aug bench env``; both sides are measured in one process on the same episode.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from dpl_aug_env.envs.benchmark import run_env_benchmark


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the benchmark, print the ratios and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=150, help="policy steps (default 150)")
    parser.add_argument("--garment-resolution", type=int, default=9, help="vertices per side")
    parser.add_argument("--obs-mode", default="pixels", choices=("pixels", "privileged", "state"))
    parser.add_argument("--repeats", type=int, default=3, help="repetitions; the fastest is kept")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the result here")
    args = parser.parse_args(argv)
    result = run_env_benchmark(
        steps=args.steps,
        garment_resolution=args.garment_resolution,
        obs_mode=args.obs_mode,
        repeats=args.repeats,
    )
    print(
        f"env.step {result['realtime_factor']:.2f}x real time, bare mj_step "
        f"{result['mj_step_realtime_factor']:.2f}x, overhead {result['overhead_vs_mj_step']:.1%}"
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
