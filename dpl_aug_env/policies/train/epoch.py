"""One pass over the episodes: a training epoch in random batches, or the held-out losses.

Episodes run one at a time (whole-episode BPTT); their gradients accumulate over a batch,
normalised by the batch's totals, which gives the batch gradient exactly without padding
(:func:`_train_epoch`). :func:`_evaluate_losses` gives the unweighted MSEs without
augmentation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dpl_aug_env.policies.sarnn import SARNN
from dpl_aug_env.policies.train.config import TrainConfig
from dpl_aug_env.policies.train.losses import _element_counts, _episode_losses, _n_image_steps
from dpl_aug_env.policies.train.prepare import _Prepared


def _evaluate_losses(
    model: SARNN, episodes: Sequence[_Prepared], decode_images: bool = True
) -> dict[str, float]:
    """Unweighted MSEs (``image``, ``joint``, ``point``) over episodes, without augmentation.

    Without ``decode_images`` the image MSE is NaN.
    """
    sums = {"image": 0.0, "joint": 0.0, "point": 0.0}
    counts = {"image": 0, "joint": 0, "point": 0}
    with torch.no_grad():
        for ep in episodes:
            losses = _episode_losses(model, ep, 0.0, None, None, decode_images=decode_images)
            for key, n in _element_counts(ep, model).items():
                sums[key] += float(losses[key])
                counts[key] += n
    return {key: sums[key] / max(counts[key], 1) for key in sums}


def _train_epoch(
    model: SARNN,
    optimizer: torch.optim.Optimizer,
    data: list[_Prepared],
    rng: np.random.Generator,
    generator: torch.Generator,
    config: TrainConfig,
    weights: dict[str, float],
    background: torch.Tensor | None = None,
) -> dict[str, float]:
    """One pass in random batches; returns the epoch's unweighted MSEs."""
    model.train()
    order = rng.permutation(len(data))
    sums = {"image": 0.0, "joint": 0.0, "point": 0.0}
    counts = {"image": 0, "joint": 0, "point": 0}
    fraction = config.image_loss_fraction
    decode_images = config.image_weight > 0
    for first in range(0, len(order), config.batch_size):
        batch = [data[i] for i in order[first : first + config.batch_size]]
        batch_counts = {k: 0 for k in sums}
        for ep in batch:
            image_steps = _n_image_steps(len(ep.joints) - 1, fraction) if decode_images else 0
            for key, n in _element_counts(ep, model, image_steps).items():
                batch_counts[key] += n
        optimizer.zero_grad(set_to_none=True)
        for ep in batch:
            losses = _episode_losses(
                model,
                ep,
                config.joint_noise,
                config.image_augmentation,
                generator,
                fraction,
                background,
                config.foreground_weight,
                config.point_noise,
                decode_images,
            )
            objective = {**losses, "image": losses["image_objective"]}
            total = sum(
                weights[k] * objective[k] / max(batch_counts[k], 1) for k in sums if weights[k] > 0
            )
            total.backward()
            for key in sums:
                sums[key] += float(losses[key].detach())
        for key in counts:
            counts[key] += batch_counts[key]
        if config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
    model.eval()
    return {k: sums[k] / max(counts[k], 1) for k in sums}
