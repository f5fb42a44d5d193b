"""Benchmark parallel evaluation: the throughput of N worker processes over one, same episodes.

Usage::

    python benchmarks/bench_workers.py --episodes 8 --workers 2 --json out/bench_workers.json

The script form of ``dpl-aug bench workers`` (same options, same JSON).
"""

from __future__ import annotations

import sys

from dpl_aug_env.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "workers", *sys.argv[1:]]))
