"""Pretrain SARNN's position encoder onto attention targets (the garment, the hand, the basket).

The encoder (three 3 x 3 convolutions and a spatial softmax on the 64 x 64 head-camera image)
is trained alone, by regression of its k = 5 points onto the targets of
:mod:`dpl_aug_env.policies.attention_targets` (masked where a target lies outside the feature
map), with colour jitter and pixel noise on the inputs and no erasing. The result is a SARNN
checkpoint whose other weights are untrained, with the training split's joint normalisation:
``dpl-aug train --attention-init CKPT --freeze-attention`` builds a SARNN around it with its
points held where they belong (:mod:`dpl_aug_env.policies.recipe`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env.policies.attention import ATTENTION_RADIUS_PX, attention_pixels
from dpl_aug_env.policies.attention_targets import (
    IMAGE_SIZE,
    TARGET_NAMES,
    load_frames,
    to_feature_coordinates,
)
from dpl_aug_env.policies.augment import ImageAugmentation

VALIDATION_FRACTION = 0.2
"""Share of each dataset's demonstrations held out (split seed 0), to report the encoder."""


@dataclass(frozen=True)
class EncoderConfig:
    """Settings of :func:`train_encoder`.

    Attributes
    ----------
    epochs : int
        Passes over the training frames (>= 1; 8 made v1's shipped encoder).
    batch : int
        Frames per optimiser step (>= 1).
    lr : float
        Adam's learning rate, decayed along a cosine to a tenth of it over the epochs (> 0).
    softmax_temperature : float
        The spatial softmax's temperature (> 0; the model's ``temperature``).
    threads : int
        Torch intra-op threads during the call (>= 1).
    seed : int
        Seed of the initialisation, the frames' order and the augmentation.
    augmentation : ImageAugmentation
        What each batch of input frames is jittered by (one draw per batch; the targets do not
        move). The default, the reference's colour jitter and noise without erasing, made v1's
        shipped encoder.
    """

    epochs: int = 10
    batch: int = 64
    lr: float = 1e-3
    softmax_temperature: float = 1e-2
    threads: int = 2
    seed: int = 0
    augmentation: ImageAugmentation = field(default_factory=lambda: ImageAugmentation(erase_p=0.0))

    def __post_init__(self) -> None:
        for name in ("epochs", "batch", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        for name in ("lr", "softmax_temperature"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"seed must be an int, got {self.seed!r}")
        if not isinstance(self.augmentation, ImageAugmentation):
            raise ValueError(
                f"augmentation must be an ImageAugmentation, got {self.augmentation!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain values, as JSON gives them back (lists for tuples), for metadata and reports."""
        values = asdict(self)
        values["augmentation"] = {
            k: list(v) if isinstance(v, tuple) else v for k, v in values["augmentation"].items()
        }
        return values


def within_radius(model: Any, images: np.ndarray, targets_px: np.ndarray) -> dict[str, Any]:
    """Per target: the share of frames whose point lies within 4 px of it, and the median.

    Parameters
    ----------
    model : SARNN
        Its position encoder gives point i for target i.
    images : numpy.ndarray
        (N, 64, 64, 3) uint8 frames.
    targets_px : numpy.ndarray
        (N, 5, 2) targets [px]; frames where a target is outside the image are left out.

    Returns
    -------
    dict
        Per target name: ``frames``, ``fraction_within`` and ``median_px`` (None: no frame).
    """
    import torch

    found = []
    with torch.inference_mode():
        for start in range(0, len(images), 256):
            batch = torch.from_numpy(images[start : start + 256]).permute(0, 3, 1, 2) / 255.0
            points = model.encode_points(batch).numpy()
            pixels = attention_pixels(points.reshape(-1, 2), IMAGE_SIZE, model.config.feature_size)
            found.append(pixels.reshape(points.shape))
    found_px = np.concatenate(found) if found else np.zeros_like(targets_px)
    distance = np.linalg.norm(found_px - targets_px, axis=-1)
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


def _fit(
    model: Any,
    frames: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    config: EncoderConfig,
    log: Callable[[str], None],
) -> list[dict[str, Any]]:
    """Train ``model.pos_encoder`` on (train images, train px, held-out images, held-out px)."""
    import torch

    from dpl_aug_env.policies.augment import augment_images
    from dpl_aug_env.policies.train import cosine_lr

    train_images, train_px, val_images, val_px = frames
    targets = torch.from_numpy(
        to_feature_coordinates(train_px, model.config.feature_size).astype(np.float32)
    )
    mask = torch.isfinite(targets)
    targets = torch.nan_to_num(targets)
    optimiser = torch.optim.Adam(list(model.pos_encoder.parameters()), lr=config.lr, eps=1e-7)
    generator = torch.Generator().manual_seed(config.seed + 1)
    augmentation = config.augmentation
    history, start = [], time.perf_counter()
    steps = math.ceil(len(train_images) / config.batch)
    for epoch in range(config.epochs):
        for group in optimiser.param_groups:
            group["lr"] = cosine_lr(epoch, config.epochs, config.lr, config.lr * 0.1)
        order = torch.randperm(len(train_images), generator=generator)
        total = 0.0
        for step in range(steps):
            pick = order[step * config.batch : (step + 1) * config.batch]
            batch = torch.from_numpy(train_images[pick.numpy()]).permute(0, 3, 1, 2) / 255.0
            batch = augment_images(batch, generator, augmentation)
            error = (model.encode_points(batch) - targets[pick]).pow(2) * mask[pick]
            loss = error.sum() / mask[pick].sum().clamp(min=1)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() / steps
        held_out = within_radius(model, val_images, val_px)
        history.append({"epoch": epoch + 1, "train_mse": total, "held_out": held_out})
        shares = ", ".join(
            f"{k} {v['fraction_within']:.0%}" if v["fraction_within"] is not None else f"{k} -"
            for k, v in held_out.items()
        )
        log(f"epoch {epoch + 1}: mse {total:.5f}; held out within 4 px: {shares} "
            f"({time.perf_counter() - start:.0f} s)")  # fmt: skip
    return history


def train_encoder(
    data: Sequence[str],
    root: str | Path | None,
    states_dir: str | Path,
    out: str | Path,
    config: EncoderConfig | None = None,
    *,
    max_episodes: int | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train SARNN's position encoder onto the attention targets; save it as a checkpoint.

    Parameters
    ----------
    data : sequence of str
        Minari dataset ids of demonstrations of one env; :data:`VALIDATION_FRACTION` of each
        is held out (split seed 0) and only reported on.
    root : str or pathlib.Path, optional
        The datasets directory.
    states_dir : str or pathlib.Path
        The demonstrations' cached rerun states
        (:func:`~dpl_aug_env.policies.attention_targets.collect_states`).
    out : str or pathlib.Path
        The checkpoint to write.
    config : EncoderConfig, optional
        Settings (default :class:`EncoderConfig`).
    max_episodes : int, optional
        Only each dataset's first N demonstrations.
    log : callable
        Progress lines.

    Returns
    -------
    dict
        The report: data, env id, targets, frame counts, settings, the training's wall time
        (``wall_time_s``, the frames' loading aside; ``total_time_s`` with it) [s], the last
        epoch's held-out figures (:func:`within_radius`), the history and the checkpoint.
    """
    import torch

    from dpl_aug_env.data.loader import load_sequences
    from dpl_aug_env.policies.checkpoint import save_checkpoint
    from dpl_aug_env.policies.normalization import JointNormalizer
    from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig
    from dpl_aug_env.policies.train import torch_threads

    config = config or EncoderConfig()
    data = list(data)
    start = time.perf_counter()
    with torch_threads(config.threads):
        torch.manual_seed(config.seed)
        sequences = load_sequences(data, None if root is None else str(root),
                                   validation_fraction=VALIDATION_FRACTION, seed=0,
                                   max_episodes=max_episodes)  # fmt: skip
        env_ids = set(sequences.summary()["env_ids"])
        if len(env_ids) != 1:
            raise ValueError(f"the encoder's data must come from one env, got {sorted(env_ids)}")
        (env_id,) = env_ids
        pairs = zip(sequences.dataset_ids, sequences.env_kwargs, strict=True)
        rooms = {dataset: kwargs.get("appearance") for dataset, kwargs in pairs}
        train_images, train_px = load_frames(list(sequences.train), env_id, states_dir, rooms)
        val_images, val_px = load_frames(list(sequences.validation), env_id, states_dir, rooms)
        model_config = SARNNConfig(joint_dim=sequences.train[0].joints.shape[1],
                                   k_dim=len(TARGET_NAMES),
                                   temperature=config.softmax_temperature)  # fmt: skip
        model = SARNN(model_config)
        log(f"{len(train_images)} training frames, {len(val_images)} held out")
        frames = (train_images, train_px, val_images, val_px)
        fit_start = time.perf_counter()
        history = _fit(model, frames, config, log)
        fit_time = time.perf_counter() - fit_start
    normalizer = JointNormalizer.fit(
        [s.joints for s in sequences.train]
        + [s.actions for s in sequences.train if s.actions is not None]
    )
    save_checkpoint(out, model, normalizer, {
        "env_id": env_id,
        "note": "position encoder trained on privileged targets; the rest untrained",
        "targets": list(TARGET_NAMES),
        "data": data,
        "encoder_config": config.to_dict(),
    })  # fmt: skip
    return {
        "data": data,
        "env_id": env_id,
        "targets": list(TARGET_NAMES),
        "train_frames": len(train_images),
        "held_out_frames": len(val_images),
        "settings": {**config.to_dict(), "max_episodes": max_episodes},
        "wall_time_s": fit_time,
        "total_time_s": time.perf_counter() - start,
        "held_out": history[-1]["held_out"] if history else None,
        "history": history,
        "checkpoint": str(out),
    }
