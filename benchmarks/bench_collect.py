"""Benchmark the rollout collector: overhead over a bare rollout, and the parallel speedup.

Usage::

    python benchmarks/bench_collect.py --episodes 8 --workers 2 --json out/bench_collect.json

The script form of ``dpl-aug bench collect`` (same options, same JSON): the scripted demonstrator
is rolled out bare, collected with one worker, rolled out bare again and collected with N
workers, on the same seeds, in one process (:mod:`dpl_aug_env.data.benchmark`).
"""

from __future__ import annotations

import sys

from dpl_aug_env.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "collect", *sys.argv[1:]]))
