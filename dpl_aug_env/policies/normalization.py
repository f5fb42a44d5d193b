"""Per-joint min/max normalisation of joint vectors (and the fixed image scaling)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

MIN_RANGE = 1e-3
"""Smallest per-joint range used for scaling [rad or m]: a joint that never moves in the data is
not blown up by a division by (almost) zero."""


@dataclass(frozen=True, eq=False)
class JointNormalizer:
    """Map joints linearly from ``[low, high]`` (per joint) to ``[0, 1]``.

    Attributes
    ----------
    low, high : numpy.ndarray
        (J,) float64 bounds [rad for arm joints, m for the gripper opening]; ``high - low`` is at
        least :data:`MIN_RANGE`.

    Notes
    -----
    Images are not part of it: they always map uint8 [0, 255] to [0, 1] (:func:`image_to_tensor`).
    """

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        low = np.asarray(self.low, dtype=np.float64).reshape(-1)
        high = np.asarray(self.high, dtype=np.float64).reshape(-1)
        if low.shape != high.shape or low.size == 0:
            raise ValueError(
                f"low and high must be equal-length vectors, got {low.shape} and {high.shape}"
            )
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("normalisation bounds must be finite")
        if np.any(high - low < MIN_RANGE * (1 - 1e-9)):
            raise ValueError(
                f"normalisation ranges must be >= {MIN_RANGE}: low {low.tolist()}, "
                f"high {high.tolist()}"
            )
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    @classmethod
    def fit(cls, joints: Iterable[np.ndarray], margin: float = 0.05) -> JointNormalizer:
        """Bounds from data: per-joint min and max, widened by ``margin`` of the range each side.

        Parameters
        ----------
        joints : iterable of numpy.ndarray
            Arrays (T_i, J) of joint vectors (e.g. one per episode).
        margin : float
            Fraction of each joint's range added below and above (room for motions slightly
            outside the demonstrations, e.g. faster ones).

        Raises
        ------
        ValueError
            No data, unequal joint counts, or non-finite values.
        """
        arrays = [np.asarray(j, dtype=np.float64) for j in joints]
        if not arrays:
            raise ValueError("no joint data to fit the normalisation on")
        dims = {a.shape[-1] for a in arrays if a.ndim == 2}
        if len(dims) != 1 or any(a.ndim != 2 for a in arrays):
            raise ValueError(
                f"joint arrays must be (T, J) with one J, got {[a.shape for a in arrays]}"
            )
        stacked = np.concatenate(arrays)
        if not np.all(np.isfinite(stacked)):
            raise ValueError("joint data contain NaN or inf")
        low, high = stacked.min(axis=0), stacked.max(axis=0)
        pad = margin * (high - low)
        low, high = low - pad, high + pad
        short = high - low < MIN_RANGE
        centre = 0.5 * (low + high)
        low = np.where(short, centre - MIN_RANGE / 2, low)
        high = np.where(short, centre + MIN_RANGE / 2, high)
        return cls(low, high)

    @property
    def dim(self) -> int:
        """Number of joints J."""
        return int(self.low.size)

    def normalize(self, joints: np.ndarray) -> np.ndarray:
        """Joints (..., J) in physical units to [0, 1] (float32)."""
        return ((np.asarray(joints) - self.low) / (self.high - self.low)).astype(np.float32)

    def denormalize(self, values: np.ndarray) -> np.ndarray:
        """Normalised joints (..., J) back to physical units (float64)."""
        return np.asarray(values, dtype=np.float64) * (self.high - self.low) + self.low

    def torch_scale(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high - low)`` as float32 tensors (J,)."""
        return (
            torch.as_tensor(self.low, dtype=torch.float32),
            torch.as_tensor(self.high - self.low, dtype=torch.float32),
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain lists (safe for ``torch.load(weights_only=True)``)."""
        return {"low": self.low.tolist(), "high": self.high.tolist()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> JointNormalizer:
        """Inverse of :meth:`to_dict`."""
        return cls(np.asarray(values["low"]), np.asarray(values["high"]))


def image_to_tensor(images: np.ndarray) -> torch.Tensor:
    """Images (..., H, W, 3) uint8 (or float in [0, 1]) to float32 (..., 3, H, W) in [0, 1].

    Raises
    ------
    ValueError
        The last axis is not 3 (RGB).
    """
    array = np.asarray(images)
    if array.ndim < 3 or array.shape[-1] != 3:
        raise ValueError(f"images must be (..., H, W, 3) RGB, got shape {array.shape}")
    tensor = torch.from_numpy(np.ascontiguousarray(array))
    if tensor.dtype == torch.uint8:
        tensor = tensor.to(torch.float32).mul_(1.0 / 255.0)
    else:
        tensor = tensor.to(torch.float32)
    return tensor.movedim(-1, -3)
