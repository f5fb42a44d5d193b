"""The hyperparameters of a SARNN training run: :class:`TrainConfig`.

:data:`TARGET_MODES` names where the joint targets come from.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from dpl_aug_env.policies.augment import ImageAugmentation
from dpl_aug_env.policies.sarnn import CONV_PRECISIONS

TARGET_MODES = ("auto", "targets", "next_joints")
"""Where the joint targets come from: ``targets`` (the episodes' commanded targets),
``next_joints`` (the observed joints one step later), ``auto`` (targets when every episode has
them)."""


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of :func:`train_sarnn`.

    Attributes
    ----------
    epochs : int
        Passes over the training episodes.
    batch_size : int
        Episodes per optimiser step (the reference uses 5; 1 gives five times the updates for
        the same arithmetic, which is what a CPU budget is short of).
    lr, lr_final : float
        Adam learning rate, decayed along a cosine from ``lr`` to ``lr_final`` over the epochs
        (the reference: a constant 1e-3).
    adam_eps : float
        Adam's epsilon (1e-7, the reference's).
    image_weight, joint_weight, point_weight : float
        Loss weights (0.1, 1, 0.1: the reference's), each >= 0. With ``image_weight=0`` the
        image encoder and decoder do not run (their weights stay as they are) and the image
        losses are reported as NaN.
    point_ramp_epochs : int or None
        Epochs over which the point-loss weight rises along an s-curve from 0 to
        ``point_weight``; None: a quarter of ``epochs`` (fresh training) or 0 (``init``).
    joint_noise : float
        Standard deviation of the Gaussian noise on the input joints (normalised units).
    point_noise : float
        Standard deviation of the Gaussian noise on the attention points the LSTM is fed, in
        the points' normalised image units (1 / 64 is about a pixel at 64 x 64); the point loss
        keeps the clean points as its target. 0: none (the reference). With
        ``freeze_attention``, ``image_weight=0`` and no ``image_augmentation`` the points are a
        fixed function of the frames: they are computed once before the first epoch, and an
        epoch costs the LSTM's unrolling alone (tens of times faster); this noise then stands
        in for the jitter that image augmentation gives them.
    image_loss_fraction : float
        Share of each episode's steps, drawn at random per episode and epoch, on which the
        image encoder and decoder run for the image loss (an unbiased estimate of the full image
        loss at a fraction of its cost; 1: every step, as the reference; 0.5 trains 1.3x faster
        per epoch at the same losses). The LSTM, the joint and the point losses always cover
        every step.
    foreground_weight : float
        Extra weight of the image loss on foreground pixels (>= 0; 0: the reference's plain
        MSE). A pixel of a target frame is foreground in proportion to how far it is from the
        training episodes' per-pixel median frame (the static scene): full at a channel
        difference of :data:`FOREGROUND_SCALE` or more. Its squared error then counts
        ``1 + foreground_weight`` times, so a small object (the garment: about 1 % of the
        frame) weighs in the reconstruction, and so in where the attention points go, as much
        as the washer's front does. The reported image MSEs stay unweighted.
    image_augmentation : ImageAugmentation or None
        Colour jitter, erasing and noise on the input images; None: none.
    val_fraction : float
        Fraction of episodes held out (by episode) when no validation episodes are given.
    val_every : int
        Evaluate the held-out loss every this many epochs (and at the last).
    seed : int
        Seed of initialisation, split, shuffling, noise and augmentation.
    threads : int or None
        Torch intra-op threads; None: the CPUs this process may use (at most 4).
    norm_margin : float
        Margin of the per-joint min/max normalisation (fraction of each range, each side).
    targets : str
        One of :data:`TARGET_MODES`.
    grad_clip : float or None
        Clip the gradient's global norm to this (None: no clipping, as the reference); keeps
        the larger learning rate stable.
    time_limit_s : float or None
        Stop after the epoch during which this wall time [s] of the call is exceeded (a
        resumed run gets it afresh).
    conv_precision : str
        One of :data:`~dpl_aug_env.policies.sarnn.CONV_PRECISIONS`: the convolutions'
        arithmetic during training and validation (``bfloat16``: about 1.8x faster epochs on
        CPUs with bf16 units, several times slower on CPUs without them, where training warns:
        :func:`~dpl_aug_env.policies.sarnn.native_bfloat16`; the saved weights and the
        returned model stay float32).
    freeze_attention : bool
        Keep the position encoder (the convolutions whose spatial softmax gives the attention
        points) as ``init`` has it: only the rest of the network trains. For an encoder trained
        beforehand to put its points on chosen targets (the garment, the hand, the basket), so
        that the joint and image losses cannot move them. Needs ``init``.
    """

    epochs: int = 300
    batch_size: int = 1
    lr: float = 3e-3
    lr_final: float = 1e-4
    adam_eps: float = 1e-7
    image_weight: float = 0.1
    joint_weight: float = 1.0
    point_weight: float = 0.1
    point_ramp_epochs: int | None = None
    joint_noise: float = 0.1
    point_noise: float = 0.0
    image_loss_fraction: float = 0.5
    foreground_weight: float = 0.0
    image_augmentation: ImageAugmentation | None = field(default_factory=ImageAugmentation)
    val_fraction: float = 0.2
    val_every: int = 1
    seed: int = 0
    threads: int | None = None
    norm_margin: float = 0.05
    targets: str = "auto"
    grad_clip: float | None = 1.0
    time_limit_s: float | None = None
    conv_precision: str = "float32"
    freeze_attention: bool = False

    def __post_init__(self) -> None:
        if self.conv_precision not in CONV_PRECISIONS:
            raise ValueError(
                f"conv_precision must be one of {CONV_PRECISIONS}, got {self.conv_precision!r}"
            )
        for name in ("epochs", "batch_size", "val_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if self.targets not in TARGET_MODES:
            raise ValueError(f"targets must be one of {TARGET_MODES}, got {self.targets!r}")
        if not 0.0 < self.image_loss_fraction <= 1.0:
            raise ValueError(
                f"image_loss_fraction must be in (0, 1], got {self.image_loss_fraction}"
            )
        for name in ("image_weight", "joint_weight", "point_weight", "joint_noise", "point_noise"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.foreground_weight) and self.foreground_weight >= 0):
            raise ValueError(
                f"foreground_weight must be a finite number >= 0, got {self.foreground_weight}"
            )
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        for name in ("lr", "lr_final"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")

    @property
    def points_computed_once(self) -> bool:
        """Whether the training frames' attention points are computed once, before training.

        So they are with a frozen encoder, no image loss and no image augmentation
        (:attr:`point_noise`).
        """
        return self.freeze_attention and self.image_weight == 0 and self.image_augmentation is None

    def to_dict(self) -> dict[str, Any]:
        """Plain values for checkpoint metadata."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """Return the config of :meth:`to_dict`'s values (a checkpoint's ``train_config``).

        Keys this version does not know are ignored, in the augmentation settings too (a
        checkpoint of an older or newer version); missing ones take their defaults.

        Raises
        ------
        ValueError
            If a value is out of range (as the constructor).
        """
        known = {f.name for f in fields(cls)}
        kwargs = {key: value for key, value in values.items() if key in known}
        augmentation = kwargs.get("image_augmentation")
        if isinstance(augmentation, dict):
            names = {f.name for f in fields(ImageAugmentation)}
            kwargs["image_augmentation"] = ImageAugmentation(
                **{
                    key: tuple(value) if isinstance(value, list) else value
                    for key, value in augmentation.items()
                    if key in names
                }
            )
        return cls(**kwargs)
