"""Merge SARNNs trained around one frozen encoder into one checkpoint that averages their joints.

Usage::

    python studies/ensemble/run.py runs/more/mw1_s0.pt runs/more/mw1.pt runs/more/mw1_s2.pt \
        --out runs/more/mw1_ensemble.pt

The members share a position encoder (``dpl-aug train --attention-init CKPT
--freeze-attention``); the merged SARNN runs their LSTMs side by side and predicts the mean of
their joints (:mod:`ensemble`). It is an ordinary checkpoint: ``dpl-aug evaluate --checkpoint``
and :class:`~dpl_aug_env.policies.SARNNPolicy` load it. The command line goes into its metadata.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ensemble import save_ensemble


def main(argv: list[str] | None = None) -> int:
    """Merge the checkpoints; return the exit status (2 for a refused merge)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", type=Path, metavar="CKPT")
    parser.add_argument(
        "--out", required=True, type=Path, metavar="CKPT", help="checkpoint to write"
    )
    args = parser.parse_args(argv)
    missing = [str(path) for path in args.checkpoints if not path.is_file()]
    if missing:
        parser.error(f"no such checkpoint: {', '.join(missing)}")
    given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "studies/ensemble/run.py", *map(str, given)])
    try:
        path = save_ensemble(args.checkpoints, args.out, {"command": command})
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {path}: {len(args.checkpoints)} members merged")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
