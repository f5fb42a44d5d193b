"""Evaluate one arm of the room-jitter study: a rooms-recipe SARNN in v1's room and a held-out one.

Runs ``dpl-aug evaluate`` (seeds 0-99, 1x; live, and with ``--frozen`` the camera frozen too) in
the default and the held-out room, ``dpl-aug attention`` on 8 seeds in each, and ``dpl-aug
compare`` of the two rooms, writing every file under ``--out``. A file already there is kept,
so a stopped run resumes. Usage::

    python studies/room_jitter/run.py --checkpoint CKPT --out studies/room_jitter/results/ARM
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

FILES = {
    ("default", "live"): "live.json",
    ("heldout", "live"): "heldout_room.json",
    ("default", "frozen"): "frozen.json",
    ("heldout", "frozen"): "heldout_room_frozen.json",
}
"""The evaluation file of each (room, pixels)."""


def _run(out: Path, argv: list[str]) -> None:
    """Run ``dpl-aug ARGV --json OUT`` unless OUT exists."""
    if out.is_file():
        print(f"have {out}")
        return
    command = ["dpl-aug", *argv, "--json", str(out)]
    print(" ".join(command), flush=True)
    subprocess.run(command, check=True)


def main() -> None:
    """Parse the arguments and run the arm's evaluations."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--frozen", action="store_true", help="also the camera frozen, both rooms")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    pixels = ("live", "frozen") if args.frozen else ("live",)
    for (room, mode), name in FILES.items():
        if mode in pixels:
            _run(args.out / name, [
                "evaluate", "--policy", "sarnn", "--checkpoint", args.checkpoint,
                "--episodes", str(args.episodes), "--workers", str(args.workers),
                "--appearance", room, "--pixels", mode])  # fmt: skip
    for room in ("default", "heldout"):
        _run(args.out / f"attention_{room}.json", [
            "attention", "--checkpoint", args.checkpoint, "--episodes", "8",
            "--appearance", room])  # fmt: skip
    pair = [str(args.out / "live.json"), str(args.out / "heldout_room.json")]
    _run(args.out / "compare_default_vs_heldout_room.json", ["compare", *pair])


if __name__ == "__main__":
    sys.exit(main())
