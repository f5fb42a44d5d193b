"""Benchmark SARNN inference: the fast ``act``/``reference`` path against plain eager PyTorch.

Usage::

    python benchmarks/bench_policy.py --threads 1 --json out/bench_policy.json

The script form of ``dpl-aug bench policy`` (same options, same JSON: ``act_median_s``,
``reference_median_s``, the plain eager figures and their ratios); both sides run the same
weights in one process, in alternating rounds.
"""

from __future__ import annotations

import sys

from dpl_aug_env.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "policy", *sys.argv[1:]]))
