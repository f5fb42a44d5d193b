"""Benchmark a SARNN training step per convolution precision (float32 against bfloat16).

Usage::

    python benchmarks/bench_train.py --frames 300 --threads 2 --json out/bench_train.json

The script form of ``dpl-aug bench train`` (same options, same JSON); every precision runs the
same weights on the same episode in one process, in alternating rounds.
"""

from __future__ import annotations

import sys

from dpl_aug_env.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "train", *sys.argv[1:]]))
