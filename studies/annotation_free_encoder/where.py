"""Where position encoders put their points on held-out training-room demonstration frames.

For each ``--encoder`` checkpoint (a SARNN whose position encoder is to be measured), the share
of the held-out demonstrations' frames on which some attention point lies within 4 px of the
garment (frames before it is lifted), the gripper's pinch point and the basket (every frame),
and how far each point moves over the frames (a point that sits still follows nothing). The
fixed point's share beside them: the frames' median target position, the best a point that
ignores the image can do. The rerun states give the targets; nothing here trains.

Usage::

    python studies/annotation_free_encoder/where.py --root out/data --states runs/rooms/states \
        --encoder runs/annotation_free/encoder.pt runs/rooms/attention_encoder.pt \
        --json studies/annotation_free_encoder/results/where.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from run import DATA, before_lift

from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.policies.attention import ATTENTION_RADIUS_PX, attention_pixels
from dpl_aug_env.policies.attention_encoder import VALIDATION_FRACTION
from dpl_aug_env.policies.attention_targets import IMAGE_SIZE, load_frames
from dpl_aug_env.policies.checkpoint import file_sha256, load_checkpoint
from dpl_aug_env.policies.sarnn import SARNN
from dpl_aug_env.provenance import provenance

TARGETS = ("garment", "pinch", "basket")
"""The first three attention targets of :func:`load_frames`, in its order."""


def encoder_pixels(path: str, images: np.ndarray) -> np.ndarray:
    """Return the checkpoint's attention points on ``images`` (N, H, W, 3), in pixels (N, k, 2)."""
    checkpoint = load_checkpoint(path)
    model = SARNN(checkpoint.model_config)
    model.load_state_dict(checkpoint.state_dict)
    model.eval()
    with torch.no_grad():
        batch = torch.from_numpy(images).permute(0, 3, 1, 2) / 255.0
        points = torch.cat([model.encode_points(b) for b in batch.split(512)]).numpy()
    flat = attention_pixels(points.reshape(-1, 2), IMAGE_SIZE, model.config.feature_size)
    return flat.reshape(points.shape)


def shares(pixels: np.ndarray, targets: np.ndarray, garment_frames: np.ndarray) -> dict:
    """Share of frames with some point within 4 px of each target, and each point's spread."""
    out: dict[str, Any] = {}
    for t, name in enumerate(TARGETS):
        nearest = np.linalg.norm(pixels - targets[:, None, t], axis=-1).min(axis=1)
        frames = ~np.isnan(nearest) & (garment_frames if name == "garment" else True)
        out[name] = float(np.mean(nearest[frames] <= ATTENTION_RADIUS_PX))
    out["point_spread_px"] = np.round(pixels.std(axis=0).mean(axis=1), 2).tolist()
    return out


def fixed_point(targets: np.ndarray, garment_frames: np.ndarray) -> dict:
    """Return the shares of one point fixed at each target's median position over the frames."""
    out = {}
    for t, name in enumerate(TARGETS):
        target = targets[garment_frames, t] if name == "garment" else targets[:, t]
        target = target[~np.isnan(target).any(axis=1)]
        distance = np.linalg.norm(target - np.median(target, axis=0), axis=-1)
        out[name] = float(np.mean(distance <= ATTENTION_RADIUS_PX))
    return out


def main() -> None:
    """Parse the arguments, measure every encoder, write the report."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", default=list(DATA))
    p.add_argument("--root", default=None)
    p.add_argument("--states", required=True)
    p.add_argument("--encoder", nargs="+", required=True, help="SARNN checkpoints")
    p.add_argument("--json", required=True)
    args = p.parse_args()
    data = load_sequences(list(args.data), args.root, validation_fraction=VALIDATION_FRACTION,
                          seed=0)  # fmt: skip
    held_out = list(data.validation)
    rooms = {d: kw.get("appearance") for d, kw in zip(data.dataset_ids, data.env_kwargs,
                                                      strict=True)}  # fmt: skip
    images, targets = load_frames(held_out, data.env_ids[0], args.states, rooms)
    garment_frames = before_lift(held_out, Path(args.states))
    report = {"data": list(args.data), "held_out_episodes": len(held_out),
              "frames": len(images), "frames_before_lift": int(garment_frames.sum()),
              "fixed_point": fixed_point(targets, garment_frames),
              "encoders": {path: {"sha256": file_sha256(path),
                                  **shares(encoder_pixels(path, images), targets, garment_frames)}
                           for path in args.encoder},
              "provenance": provenance()}  # fmt: skip
    print(json.dumps({k: report[k] for k in ("fixed_point", "encoders")}, indent=1))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
