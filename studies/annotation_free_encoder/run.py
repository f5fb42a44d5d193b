"""Pilot: SARNN's position encoder trained on image and joint prediction alone, frame by frame.

The supervised recipe trains the position encoder onto targets projected from the simulator's
state. This pilot trains the same encoder with no simulator state, frame by frame: from each
training frame it reconstructs the frame through the image decoder gated around its points
(the image loss, weighted towards what moves within the episode: every pixel away from the
episode's own median frame), and it predicts the joints ``--horizon`` steps ahead from its
points and the current joints (the joint loss). Both are SARNN's losses with the recurrence
taken out, so a frame is a sample and an epoch has thousands of optimiser steps instead of a
dozen.

The rerun states of the supervised recipe's work directory are read for the measurement only:
after every epoch, the share of held-out frames before the garment is lifted on which some
point lies within 4 px of the garment's centroid.

Usage::

    python studies/annotation_free_encoder/run.py --root out/data --states runs/rooms/states \
        --json studies/annotation_free_encoder/results/pilot.json --out runs/af/encoder.pt
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.policies.attention import ATTENTION_RADIUS_PX, attention_pixels
from dpl_aug_env.policies.attention_encoder import VALIDATION_FRACTION
from dpl_aug_env.policies.attention_targets import IMAGE_SIZE, load_frames, state_path
from dpl_aug_env.policies.augment import ImageAugmentation, augment_images
from dpl_aug_env.policies.checkpoint import save_checkpoint
from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig
from dpl_aug_env.policies.train import foreground_weights, torch_threads
from dpl_aug_env.provenance import provenance

DATA = ("dpl_aug_env/demos-v1-rooms-v0", "dpl_aug_env/demos-v1-rooms-more-v0")
LIFT_M = 0.03
"""The garment counts as lifted once its centroid is this far above where it started [m]."""


def frames_of(sequences: list[Any], horizon: int) -> dict[str, np.ndarray]:
    """Stack the frames, their joints, the joints ``horizon`` steps on, and each episode's median.

    Joints are scaled per joint to [0, 1] by the training frames' range (``scale``).
    """
    images, now, ahead, owner, medians = [], [], [], [], []
    for e, seq in enumerate(sequences):
        n = len(seq.joints)
        later = np.minimum(np.arange(n) + horizon, n - 1)
        images.append(seq.images)
        now.append(seq.joints)
        ahead.append(seq.joints[later])
        owner.append(np.full(n, e))
        medians.append(np.median(seq.images, axis=0).round().astype(np.uint8))
    return {"images": np.concatenate(images), "joints": np.concatenate(now),
            "ahead": np.concatenate(ahead), "owner": np.concatenate(owner),
            "medians": np.stack(medians)}  # fmt: skip


def before_lift(sequences: list[Any], states: Path) -> np.ndarray:
    """Return bool (N,): the frames before the garment rises ``LIFT_M`` (rerun states)."""
    keep = []
    for seq in sequences:
        centroid_z = np.load(state_path(states, seq))["vertices"].mean(axis=1)[:, 2]
        lifted = np.flatnonzero(centroid_z > centroid_z[0] + LIFT_M)
        first = lifted[0] if len(lifted) else len(centroid_z)
        keep.append(np.arange(len(centroid_z)) < first)
    return np.concatenate(keep)


class FramePredictor(nn.Module):
    """SARNN's two encoders and image decoder, and a joint head in place of the LSTM."""

    def __init__(self, config: SARNNConfig, hidden: int = 100) -> None:
        super().__init__()
        self.sarnn = SARNN(config)
        inputs = 2 * config.k_dim + config.joint_dim
        self.joint_head = nn.Sequential(nn.Linear(inputs, hidden), nn.LeakyReLU(0.3),
                                        nn.Linear(hidden, config.joint_dim))  # fmt: skip

    def forward(self, image: torch.Tensor, joints: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Return the decoded frame (B, 3, H, W), the motion (B, J) and the points (B, k, 2)."""
        points = self.sarnn.encode_points(image)
        decoded = self.sarnn.decode_image(self.sarnn.encode_features(image), points)
        motion = self.joint_head(torch.cat([points.flatten(1), joints], dim=1))
        return decoded, motion, points


def _batch_losses(model: FramePredictor, frames: dict, pick: np.ndarray, args: Any,
                  generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    clean = torch.from_numpy(frames["images"][pick]).permute(0, 3, 1, 2) / 255.0
    seen = augment_images(clean, generator, ImageAugmentation(erase_p=0.0, shift=args.shift))
    now = torch.from_numpy(frames["scaled"][pick])
    ahead = torch.from_numpy(frames["scaled_ahead"][pick])
    decoded, motion, _ = model(seen, now)
    background = torch.from_numpy(frames["medians"][frames["owner"][pick]]).permute(0, 3, 1, 2)
    weights = foreground_weights(clean, background / 255.0, args.foreground_weight)
    image_loss = ((decoded - clean).pow(2) * weights).mean()
    joint_loss = (motion - (ahead - now) * args.motion_scale).pow(2).mean()
    return image_loss, joint_loss


def garment_share(model: FramePredictor, images: np.ndarray, targets: np.ndarray) -> dict:
    """Share of frames with some point within 4 px of the garment, and the median nearest."""
    with torch.no_grad():
        batch = torch.from_numpy(images).permute(0, 3, 1, 2) / 255.0
        points = torch.cat([model.sarnn.encode_points(b) for b in batch.split(512)]).numpy()
    pixels = attention_pixels(points.reshape(-1, 2), IMAGE_SIZE, model.sarnn.config.feature_size)
    nearest = np.linalg.norm(pixels.reshape(points.shape) - targets[:, None, 0], axis=-1).min(1)
    return {"frames": len(nearest), "within_4px": float(np.mean(nearest <= ATTENTION_RADIUS_PX)),
            "median_px": float(np.median(nearest))}  # fmt: skip


def _scale(frames: dict, low: np.ndarray, span: np.ndarray) -> None:
    frames["scaled"] = ((frames["joints"] - low) / span).astype(np.float32)
    frames["scaled_ahead"] = ((frames["ahead"] - low) / span).astype(np.float32)


def _save(out: str, model: FramePredictor, data: Any, args: argparse.Namespace) -> None:
    """Write the SARNN (encoders and decoder trained, the rest fresh) as a package checkpoint.

    ``dpl-aug train --attention-init OUT --freeze-attention`` trains a recurrent half around it.
    """
    normalizer = JointNormalizer.fit(
        [s.joints for s in data.train] + [s.actions for s in data.train if s.actions is not None]
    )
    save_checkpoint(out, model.sarnn, normalizer, {
        "env_id": data.env_ids[0], "data": list(args.data),
        "note": "position encoder trained on image and joint prediction (no simulator state); "
                "the recurrent half untrained"})  # fmt: skip


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train the pilot; return its report (settings, history, time)."""
    torch.manual_seed(args.seed)
    data = load_sequences(list(args.data), args.root, validation_fraction=VALIDATION_FRACTION,
                          seed=0, max_episodes=args.max_episodes)  # fmt: skip
    train, held_out = frames_of(list(data.train), args.horizon), list(data.validation)
    low, span = data.joint_min, np.where(data.joint_max > data.joint_min,
                                         data.joint_max - data.joint_min, 1.0)  # fmt: skip
    _scale(train, low, span)
    rooms = {d: kw.get("appearance") for d, kw in zip(data.dataset_ids, data.env_kwargs,
                                                      strict=True)}  # fmt: skip
    val_images, val_px = load_frames(held_out, data.env_ids[0], args.states, rooms)
    keep = before_lift(held_out, Path(args.states))
    val_images, val_px = val_images[keep], val_px[keep]
    config = SARNNConfig(joint_dim=train["joints"].shape[1], k_dim=5,
                         temperature=args.temperature, heatmap_size=args.heatmap_size)  # fmt: skip
    model = FramePredictor(config)
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr, eps=1e-7)
    generator = torch.Generator().manual_seed(args.seed + 1)
    garment = val_px[:, 0]
    fixed = np.linalg.norm(garment - np.nanmedian(garment, axis=0), axis=-1)
    baseline = {"fixed_point_within_4px": float(np.mean(fixed <= ATTENTION_RADIUS_PX)),
                "untrained": garment_share(model, val_images, val_px)}  # fmt: skip
    print(json.dumps(baseline), flush=True)
    history, start = [], time.perf_counter()
    for epoch in range(args.epochs):
        order = torch.randperm(len(train["images"]), generator=generator).numpy()
        order = order[: args.epoch_frames]
        sums = np.zeros(2)
        for step in range(len(order) // args.batch):
            pick = np.sort(order[step * args.batch : (step + 1) * args.batch])
            image_loss, joint_loss = _batch_losses(model, train, pick, args, generator)
            optimiser.zero_grad()
            (args.image_weight * image_loss + joint_loss).backward()
            optimiser.step()
            sums += [image_loss.item(), joint_loss.item()]
        steps = max(1, len(order) // args.batch)
        history.append({"epoch": epoch + 1, "image_loss": sums[0] / steps,
                        "joint_loss": sums[1] / steps, "elapsed_s": time.perf_counter() - start,
                        "garment": garment_share(model, val_images, val_px)})  # fmt: skip
        print(json.dumps(history[-1]), flush=True)
        if time.perf_counter() - start > 60 * args.time_limit:
            break
    if args.out:
        _save(args.out, model, data, args)
    return {"settings": {k: v for k, v in vars(args).items() if k != "json"},
            "train_frames": len(train["images"]), "held_out_frames_before_lift": len(val_images),
            "baselines": baseline,
            "history": history, "wall_time_s": time.perf_counter() - start,
            "provenance": provenance()}  # fmt: skip


def main() -> None:
    """Parse the arguments, train, write the report."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", default=list(DATA))
    p.add_argument("--root", default=None)
    p.add_argument("--states", required=True, help="rerun states (measurement only)")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--epoch-frames", type=int, default=12800, help="frames drawn per epoch")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--horizon", type=int, default=10, help="steps ahead the joints are predicted")
    p.add_argument("--motion-scale", type=float, default=10.0)
    p.add_argument("--image-weight", type=float, default=1.0)
    p.add_argument("--foreground-weight", type=float, default=20.0)
    p.add_argument("--temperature", type=float, default=1e-2)
    p.add_argument("--heatmap-size", type=float, default=0.02)
    p.add_argument("--shift", type=int, default=0)
    p.add_argument("--max-episodes", type=int, default=None)
    p.add_argument("--time-limit", type=float, default=30.0, help="minutes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=None)
    p.add_argument("--json", required=True)
    args = p.parse_args()
    with torch_threads(args.threads):
        report = run(args)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
