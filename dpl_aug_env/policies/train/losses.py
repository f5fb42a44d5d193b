"""The losses of one episode: :func:`_episode_losses` (image, joint and point squared errors).

The image loss covers a random share of the steps (:func:`_image_steps`) and may weigh the
foreground more (:func:`foreground_weights` against the :func:`median_frame` of the training
episodes, the static scene); :func:`_element_counts` gives the counts that normalise the sums.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from dpl_aug_env.policies.augment import ImageAugmentation, augment_images
from dpl_aug_env.policies.sarnn import SARNN
from dpl_aug_env.policies.train.episodes import Episode
from dpl_aug_env.policies.train.prepare import _Prepared

FOREGROUND_SCALE = 0.1
"""Channel difference from the median frame (images in [0, 1]) at which a pixel is wholly
foreground for :attr:`TrainConfig.foreground_weight`."""

BACKGROUND_FRAMES = 2000
"""At most this many frames, evenly spaced over the training episodes, give the median frame."""


def median_frame(episodes: Sequence[Episode], max_frames: int = BACKGROUND_FRAMES) -> np.ndarray:
    """Per-pixel median of the episodes' frames: the static scene, (H, W, 3) uint8.

    Takes at most ``max_frames`` frames, evenly spaced over the concatenated episodes
    (deterministic).
    """
    lengths = np.array([len(ep.images) for ep in episodes])
    if len(lengths) == 0 or lengths.sum() == 0:
        raise ValueError("no frames to take a median over")
    picks = np.unique(np.linspace(0, lengths.sum() - 1, min(max_frames, lengths.sum())).astype(int))
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    owner = np.searchsorted(starts, picks, side="right") - 1
    frames = np.stack(
        [episodes[e].images[i - starts[e]] for e, i in zip(owner, picks, strict=True)]
    )
    return np.median(frames, axis=0).round().astype(np.uint8)


def foreground_weights(
    frames: torch.Tensor, background: torch.Tensor, weight: float
) -> torch.Tensor:
    """Per-pixel loss weights (S, 1, H, W) of frames (S, 3, H, W) against a background (3, H, W).

    ``1 + weight * min(1, d / FOREGROUND_SCALE)`` with d the largest channel difference; both
    inputs in [0, 1].
    """
    distance = (frames - background).abs().amax(dim=1, keepdim=True)
    return 1.0 + weight * (distance * (1.0 / FOREGROUND_SCALE)).clamp_(max=1.0)


def _n_image_steps(steps: int, fraction: float) -> int:
    return steps if fraction >= 1.0 else max(1, math.ceil(fraction * steps))


def _image_steps(steps: int, fraction: float, generator: torch.Generator | None) -> torch.Tensor:
    """Return the steps whose image loss is computed: all, or a random ``fraction`` (sorted)."""
    if generator is None or fraction >= 1.0:
        return torch.arange(steps)
    n = _n_image_steps(steps, fraction)
    return torch.randperm(steps, generator=generator)[:n].sort().values


def _episode_losses(
    model: SARNN,
    ep: _Prepared,
    joint_noise: float,
    augmentation: ImageAugmentation | None,
    generator: torch.Generator | None,
    image_fraction: float = 1.0,
    background: torch.Tensor | None = None,
    foreground_weight: float = 0.0,
    point_noise: float = 0.0,
    decode_images: bool = True,
) -> dict[str, torch.Tensor]:
    """Return the summed squared errors of one episode: ``image``, ``joint``, ``point``.

    ``image`` sums over the steps :func:`_image_steps` chose (all without a generator);
    ``image_objective`` is the same sum under :func:`foreground_weights` (``image`` itself
    without a background). Without ``decode_images`` both are NaN and the image branch does
    not run. The points come from ``ep.points`` when they were computed once.
    """
    joints = ep.joints
    if ep.points is not None and not decode_images:
        clean = images = None
    else:
        clean = ep.images.to(torch.float32).mul_(1.0 / 255.0)
        images = clean
    if generator is not None:
        if augmentation is not None and images is not None:
            images = augment_images(clean, generator, augmentation)
        if joint_noise > 0:
            noise = torch.randn(joints.shape, generator=generator, dtype=joints.dtype)
            joints = joints + joint_noise * noise
    if ep.points is not None:
        enc_pts = ep.points
    else:
        assert images is not None
        enc_pts = model.encode_points(images)
    fed = enc_pts
    if generator is not None and point_noise > 0:
        noise = torch.randn(enc_pts.shape, generator=generator, dtype=enc_pts.dtype)
        fed = enc_pts + point_noise * noise
    y_joint, dec_pts, _ = model.recurrent_sequence(fed[None], joints[None])
    joint_squared = (y_joint[0, :-1] - ep.targets).pow(2)
    if ep.joint_weights is not None:
        joint_squared = joint_squared * ep.joint_weights
    losses = {
        "joint": joint_squared.sum(),
        "point": (dec_pts[0, :-1] - enc_pts[1:]).pow(2).sum(),
    }
    if not decode_images:
        nan = torch.tensor(math.nan)
        return {"image": nan, "image_objective": nan, **losses}
    assert clean is not None and images is not None
    steps = _image_steps(len(clean) - 1, image_fraction, generator)
    features = model.encode_features(images[steps])
    y_image = model.decode_image(features, dec_pts[0, steps])
    target = clean[steps + 1]
    squared = (y_image - target).pow(2)
    image = squared.sum()
    if background is not None and foreground_weight > 0:
        objective = (squared * foreground_weights(target, background, foreground_weight)).sum()
    else:
        objective = image
    return {"image": image, "image_objective": objective, **losses}


def _element_counts(ep: _Prepared, model: SARNN, image_steps: int | None = None) -> dict[str, int]:
    steps = len(ep.joints) - 1
    cfg = model.config
    labelled = steps if ep.joint_weights is None else int(ep.joint_weights.sum())
    return {
        "image": (steps if image_steps is None else image_steps)
        * int(np.prod(ep.images.shape[1:])),
        "joint": labelled * cfg.joint_dim,
        "point": steps * cfg.k_dim * 2,
    }
