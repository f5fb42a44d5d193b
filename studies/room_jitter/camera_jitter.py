"""How far the training rooms' camera jitter moves the encoder's attention targets [px].

Projects every target of the first ``--episodes`` training demonstrations of a training-room
dataset twice, through the camera of the room each was recorded in and through v1's default
camera, and reports the distance between the two (the error the recipe had before
``load_frames`` took each dataset's room). Usage::

    python studies/room_jitter/camera_jitter.py --root out/data --states runs/rooms/states \
        --json studies/room_jitter/results/camera_jitter.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.policies.attention_targets import load_frames
from dpl_aug_env.provenance import provenance


def main() -> None:
    """Project the targets in both cameras; print and write the distances."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="dpl_aug_env/demos-v1-rooms-v0")
    p.add_argument("--root", default=None)
    p.add_argument("--states", required=True, help="the recipe's rerun states")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--json", required=True)
    args = p.parse_args()
    data = load_sequences([args.data], args.root, validation_fraction=0.2, seed=0)
    sequences = list(data.train)[: args.episodes]
    rooms = {args.data: data.env_kwargs[0].get("appearance")}
    _, in_room = load_frames(sequences, data.env_ids[0], args.states, rooms)
    _, default_camera = load_frames(sequences, data.env_ids[0], args.states)
    moved = np.linalg.norm(in_room - default_camera, axis=-1)
    report = {
        "data": args.data, "appearance": rooms[args.data], "episodes": len(sequences),
        "targets": int(np.isfinite(moved).sum()),
        "median_px": float(np.nanmedian(moved)), "p90_px": float(np.nanpercentile(moved, 90)),
        "max_px": float(np.nanmax(moved)), "share_over_4px": float(np.nanmean(moved > 4.0)),
        "provenance": provenance(),
    }  # fmt: skip
    print(json.dumps({k: v for k, v in report.items() if k != "provenance"}))
    Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
