"""The schedules along the epochs: :func:`cosine_lr` and :func:`point_loss_weight`.

The learning rate falls along a cosine; the point-loss weight is ramped in along an s-curve,
so that the convolutions learn image features first.
"""

from __future__ import annotations

import math


def point_loss_weight(epoch: int, ramp_epochs: int, weight: float) -> float:
    """Point-loss weight at ``epoch`` (0-based): an s-curve ``t - sin(2 pi t) / (2 pi)``.

    It rises from 0 at epoch 0 to ``weight`` at ``ramp_epochs`` with zero slope at both ends;
    ``ramp_epochs = 0`` gives the full weight from the start.
    """
    if ramp_epochs <= 0 or epoch >= ramp_epochs:
        return weight
    t = epoch / ramp_epochs
    return weight * (t - math.sin(2 * math.pi * t) / (2 * math.pi))


def cosine_lr(epoch: int, epochs: int, lr: float, lr_final: float) -> float:
    """Learning rate at ``epoch`` (0-based) along a cosine from ``lr`` to ``lr_final``."""
    if epochs <= 1:
        return lr
    t = epoch / (epochs - 1)
    return lr_final + 0.5 * (lr - lr_final) * (1 + math.cos(math.pi * t))
