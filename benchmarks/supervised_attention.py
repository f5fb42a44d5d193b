r"""Teach SARNN's position encoder to put its attention points on the garment, the hand, the basket.

`benchmarks/oracle_attention.py` shows what SARNN's LSTM could do with its points on the right
things. This study asks whether SARNN's own position encoder (three 3 x 3 convolutions and a
spatial softmax on the 64 x 64 head-camera image) can find those things. It trains the encoder
alone, by regression of its k points onto targets projected from the simulator's state (the
oracle's rerun states of each demonstration, so that study's ``states`` phase runs first):

==========  =============================================
point       target
==========  =============================================
0           the garment's centroid
1           the gripper's pinch point
2           the basket floor's centre
3, 4        two opposite corners of the garment (vertices 0 and 80 of the 9 x 9 cloth)
==========  =============================================

It reports, on the held-out demonstrations' frames, how often each point lies within 4 px of its
target, and saves the result as a SARNN checkpoint (the other weights untrained, the training
split's joint normalisation) for ``dpl-aug train --init CKPT --freeze-attention``: SARNN trained
with its attention points held where they belong.

Run from the repository's root (about 80 s per epoch of 128 demonstrations on 2 cores)::

    .venv/bin/python benchmarks/oracle_attention.py --phases states \\
        --data dpl_aug_env/demos-v1 dpl_aug_env/demos-v1-more-v0
    .venv/bin/python benchmarks/supervised_attention.py \\
        --data dpl_aug_env/demos-v1 dpl_aug_env/demos-v1-more-v0 \\
        --out runs/attention_encoder.pt --json results/supervised_attention.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.policies.attention import ATTENTION_RADIUS_PX, attention_pixels, project_to_image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from oracle_attention import state_path

TARGET_NAMES = ("garment", "pinch", "basket", "corner_0", "corner_80")
IMAGE_SIZE = (64, 64)


def episode_targets(base: Any, states: Any) -> np.ndarray:
    """Return one episode's targets (T, 5, 2) [px] (column, row) in the 64 x 64 image."""
    vertices, pinch = states["vertices"].astype(float), states["pinch"].astype(float)
    frames = len(vertices)
    world = np.stack(
        [
            vertices.mean(axis=1),
            pinch,
            np.broadcast_to(base.basket_centre, (frames, 3)),
            vertices[:, 0],
            vertices[:, 80],
        ],
        axis=1,
    )
    pixels = project_to_image(base.model, base.data, "head_camera", world.reshape(-1, 3),
                              IMAGE_SIZE)  # fmt: skip
    return pixels.reshape(frames, len(TARGET_NAMES), 2)


def to_feature_coordinates(pixels: np.ndarray, feature_size: tuple[int, int]) -> np.ndarray:
    """Invert :func:`attention_pixels`: pixels (column, row) to points in [0, 1] (NaN outside)."""
    fh, fw = feature_size
    x = (pixels[..., 0] - 0.5 - (IMAGE_SIZE[1] - fw) / 2) / (fw - 1)
    y = (pixels[..., 1] - 0.5 - (IMAGE_SIZE[0] - fh) / 2) / (fh - 1)
    points = np.stack([x, y], axis=-1)
    outside = ~np.all((points >= 0) & (points <= 1), axis=-1)
    points[outside] = np.nan
    return points


def load_frames(sequences: list, env_id: str, cache: Path) -> tuple[np.ndarray, np.ndarray]:
    """All frames (N, 64, 64, 3) uint8 of the sequences and their targets (N, 5, 2) [px]."""
    import gymnasium as gym

    env = gym.make(env_id, obs_mode="state")
    images, targets = [], []
    try:
        for seq in sequences:
            env.reset(seed=int(seq.seed))
            states = np.load(state_path(cache, seq))
            if len(states["vertices"]) != len(seq.images):
                raise RuntimeError(f"{state_path(cache, seq)} does not match its episode")
            images.append(seq.images)
            targets.append(episode_targets(env.unwrapped, states))
    finally:
        env.close()
    return np.concatenate(images), np.concatenate(targets)


def within_radius(model: Any, images: np.ndarray, targets_px: np.ndarray) -> dict[str, Any]:
    """Per point: the share of frames within 4 px of its target and the median distance."""
    import torch

    found = []
    with torch.inference_mode():
        for start in range(0, len(images), 256):
            batch = torch.from_numpy(images[start : start + 256]).permute(0, 3, 1, 2) / 255.0
            points = model.encode_points(batch).numpy()
            pixels = attention_pixels(points.reshape(-1, 2), IMAGE_SIZE, model.config.feature_size)
            found.append(pixels.reshape(points.shape))
    distance = np.linalg.norm(np.concatenate(found) - targets_px, axis=-1)
    visible = np.all(np.isfinite(targets_px), axis=-1) & np.all(
        (targets_px >= 0) & (targets_px <= IMAGE_SIZE[0]), axis=-1
    )
    out = {}
    for i, name in enumerate(TARGET_NAMES):
        d = distance[visible[:, i], i]
        out[name] = {
            "frames": len(d),
            "fraction_within": float(np.mean(d <= ATTENTION_RADIUS_PX)) if len(d) else None,
            "median_px": float(np.median(d)) if len(d) else None,
        }
    return out


def main() -> None:
    """Train the position encoder on the targets, report, save the checkpoint."""
    import torch

    from dpl_aug_env.policies.augment import ImageAugmentation, augment_images
    from dpl_aug_env.policies.checkpoint import save_checkpoint
    from dpl_aug_env.policies.normalization import JointNormalizer
    from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig
    from dpl_aug_env.policies.train import cosine_lr

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", default=["dpl_aug_env/demos-v1"])
    parser.add_argument("--root", default="out/data")
    parser.add_argument("--max-episodes", type=int, help="only each dataset's first N")
    parser.add_argument("--states-dir", default="runs/oracle/states")
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--softmax-temperature", type=float, default=1e-2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/attention_encoder.pt")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    data = load_sequences(args.data, args.root, validation_fraction=0.2, seed=0,
                          max_episodes=args.max_episodes)  # fmt: skip
    (env_id,) = set(data.summary()["env_ids"])
    cache = Path(args.states_dir)
    train_images, train_px = load_frames(list(data.train), env_id, cache)
    val_images, val_px = load_frames(list(data.validation), env_id, cache)
    config = SARNNConfig(joint_dim=data.train[0].joints.shape[1], k_dim=len(TARGET_NAMES),
                         temperature=args.softmax_temperature)  # fmt: skip
    model = SARNN(config)
    train_targets = torch.from_numpy(
        to_feature_coordinates(train_px, config.feature_size).astype(np.float32)
    )
    mask = torch.isfinite(train_targets)
    train_targets = torch.nan_to_num(train_targets)
    params = list(model.pos_encoder.parameters())
    optimiser = torch.optim.Adam(params, lr=args.lr, eps=1e-7)
    generator = torch.Generator().manual_seed(args.seed + 1)
    augmentation = ImageAugmentation(erase_p=0.0)
    history, start = [], time.perf_counter()
    steps = math.ceil(len(train_images) / args.batch)
    print(f"{len(train_images)} training frames, {len(val_images)} held out", flush=True)
    for epoch in range(args.epochs):
        lr = cosine_lr(epoch, args.epochs, args.lr, args.lr * 0.1)
        for group in optimiser.param_groups:
            group["lr"] = lr
        order = torch.randperm(len(train_images), generator=generator)
        total = 0.0
        for step in range(steps):
            pick = order[step * args.batch : (step + 1) * args.batch]
            batch = torch.from_numpy(train_images[pick.numpy()]).permute(0, 3, 1, 2) / 255.0
            batch = augment_images(batch, generator, augmentation)
            points = model.encode_points(batch)
            error = (points - train_targets[pick]).pow(2) * mask[pick]
            loss = error.sum() / mask[pick].sum().clamp(min=1)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() / steps
        held_out = within_radius(model, val_images, val_px)
        history.append({"epoch": epoch + 1, "train_mse": total, "held_out": held_out})
        shares = ", ".join(f"{k} {v['fraction_within']:.0%}" for k, v in held_out.items())
        print(f"epoch {epoch + 1}: mse {total:.5f}; held out within 4 px: {shares} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)  # fmt: skip
    normalizer = JointNormalizer.fit(
        [s.joints for s in data.train] + [s.actions for s in data.train if s.actions is not None]
    )
    save_checkpoint(args.out, model, normalizer, {
        "env_id": env_id,
        "note": "position encoder trained on privileged targets; the rest untrained",
        "targets": list(TARGET_NAMES),
        "data": args.data,
    })  # fmt: skip
    report = {
        "data": args.data,
        "env_id": env_id,
        "targets": list(TARGET_NAMES),
        "train_frames": len(train_images),
        "held_out_frames": len(val_images),
        "settings": {k: v for k, v in vars(args).items() if k not in ("json",)},
        "wall_time_s": time.perf_counter() - start,
        "held_out": history[-1]["held_out"] if history else None,
        "history": history,
        "checkpoint": args.out,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
