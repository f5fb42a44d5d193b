"""Benchmark the environment: real-time factor of ``env.step`` and its overhead over ``mj_step``.

Usage::

    python benchmarks/bench_env.py --steps 150 --json out/bench_env.json

The script form of ``dpl-aug bench env`` (same options, same JSON); both sides are measured in
one process on the same episode.
"""

from __future__ import annotations

import sys

from dpl_aug_env.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "env", *sys.argv[1:]]))
