"""Training of SARNN on demonstration episodes (full BPTT, teacher forcing).

The data interface is in memory: a list of :class:`Episode` (images (T, H, W, 3) uint8 and
joints (T, J) float32, optionally the joint targets that were commanded). Any loader can
produce it (``dpl_aug_env.data`` for Minari datasets, synthetic arrays in tests).

Per step t the model sees the augmented frame t and the noisy joints t, and is trained to
predict the clean frame t + 1, the joint target of step t (the commanded targets when the
episodes carry them, else the joints at t + 1) and, through the point loss, the attention
points that its position encoder extracts from frame t + 1 (the full-BPTT loss of the
reference implementation's tutorials, ``ogata-lab/eipl``, ``eipl/tutorials/*/sarnn/libs``).
The point loss is ramped in with an s-curve over the first epochs, so the convolutions learn
image features first.

Episodes are run one at a time, whole-episode BPTT: the convolutions of all frames in one
batch, the LSTM in one fused pass (:meth:`SARNN.recurrent_sequence`), as
:meth:`SARNN.forward_sequence` does. Their gradients accumulate over a batch: that is the
batch gradient exactly (the losses are normalised by the batch's totals), without padding and
with a memory peak of one episode
(about 1 GB for 175 frames of 64 x 64).
"""

from __future__ import annotations

import contextlib
import math
import os
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dpl_aug_env.policies.augment import ImageAugmentation, augment_images
from dpl_aug_env.policies.checkpoint import (
    Checkpoint,
    atomic_torch_save,
    load_checkpoint,
    plain_values,
    save_checkpoint,
)
from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.sarnn import CONV_PRECISIONS, SARNN, SARNNConfig, native_bfloat16

TARGET_MODES = ("auto", "targets", "next_joints")
"""Where the joint targets come from: ``targets`` (the episodes' commanded targets),
``next_joints`` (the observed joints one step later), ``auto`` (targets when every episode has
them)."""

FOREGROUND_SCALE = 0.1
"""Channel difference from the median frame (images in [0, 1]) at which a pixel is wholly
foreground for :attr:`TrainConfig.foreground_weight`."""

BACKGROUND_FRAMES = 2000
"""At most this many frames, evenly spaced over the training episodes, give the median frame."""


@dataclass
class Episode:
    """One demonstration, sampled at the policy period (10 Hz).

    Attributes
    ----------
    images : numpy.ndarray
        (T, H, W, 3) uint8 RGB camera frames.
    joints : numpy.ndarray
        (T, J) float32 observed joints (8 arm angles [rad] + gripper opening [m]).
    targets : numpy.ndarray or None
        (T - 1, J) joint targets commanded at steps 0 .. T - 2 (the env's actions), or None.
    name : str
        Where it comes from (for metadata and messages).
    joint_mask : numpy.ndarray or None
        (T - 1,) bool: the steps whose joint target is a label (None: every step). A takeover
        episode (:mod:`dpl_aug_env.takeover`) labels only the demonstrator's steps; the image
        and point predictions learn from every step.
    """

    images: np.ndarray
    joints: np.ndarray
    targets: np.ndarray | None = None
    name: str = ""
    joint_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.images = np.asarray(self.images)
        self.joints = np.asarray(self.joints, dtype=np.float32)
        label = f"episode {self.name!r}" if self.name else "episode"
        if self.images.ndim != 4 or self.images.shape[-1] != 3 or self.images.dtype != np.uint8:
            raise ValueError(
                f"{label}: images must be (T, H, W, 3) uint8, got {self.images.shape} "
                f"{self.images.dtype}"
            )
        if self.joints.ndim != 2 or len(self.joints) != len(self.images):
            raise ValueError(
                f"{label}: joints must be (T, J) with T = {len(self.images)} frames, got "
                f"{self.joints.shape}"
            )
        if len(self.images) < 2:
            raise ValueError(f"{label}: needs at least 2 frames, got {len(self.images)}")
        if not np.all(np.isfinite(self.joints)):
            raise ValueError(f"{label}: joints contain NaN or inf")
        if self.targets is not None:
            self.targets = np.asarray(self.targets, dtype=np.float32)
            expected = (len(self.joints) - 1, self.joints.shape[1])
            if self.targets.shape != expected:
                raise ValueError(
                    f"{label}: targets must be (T - 1, J) = {expected}, got {self.targets.shape}"
                )
            if not np.all(np.isfinite(self.targets)):
                raise ValueError(f"{label}: targets contain NaN or inf")
        if self.joint_mask is not None:
            mask = np.asarray(self.joint_mask)
            if mask.dtype != np.bool_ or mask.shape != (len(self.joints) - 1,):
                raise ValueError(
                    f"{label}: joint_mask must be (T - 1,) = ({len(self.joints) - 1},) bool, got "
                    f"{mask.shape} {mask.dtype}"
                )
            self.joint_mask = mask

    def __len__(self) -> int:
        return len(self.images)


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


@dataclass
class TrainResult:
    """What :func:`train_sarnn` returns.

    Attributes
    ----------
    model : SARNN
        The model with the best held-out loss (eval mode).
    normalizer : JointNormalizer
        The joint normalisation used.
    history : dict of str to list of float
        Per epoch: ``epoch``, ``lr``, ``point_weight``, ``train_loss``, ``train_image``,
        ``train_joint``, ``train_point`` (weighted as trained), ``val_loss``,
        ``val_image``, ``val_joint``, ``val_point`` (unweighted MSEs; ``val_loss`` is the
        selection loss with the full point weight; NaN when not evaluated) and
        ``epoch_time_s``.
    best_epoch : int
        Epoch (1-based) of the kept weights.
    best_loss : float
        Its selection loss (held-out, or training loss without held-out episodes).
    wall_time_s : float
        Training wall time [s].
    checkpoint : pathlib.Path or None
        Where the best weights were written.
    metadata : dict
        The training metadata stored in the checkpoint.
    """

    model: SARNN
    normalizer: JointNormalizer
    history: dict[str, list[float]]
    best_epoch: int
    best_loss: float
    wall_time_s: float
    checkpoint: Path | None = None
    metadata: dict[str, Any] = field(default_factory=dict)


def default_threads() -> int:
    """CPUs this process may run on, at most 4 (more threads hardly speed up these convs)."""
    try:
        available = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        available = os.cpu_count() or 1
    return max(1, min(4, available))


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[int]:
    """Set torch's intra-op thread count for a block and restore it afterwards."""
    previous = torch.get_num_threads()
    n = n or default_threads()
    torch.set_num_threads(n)
    try:
        yield n
    finally:
        torch.set_num_threads(previous)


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


def split_episodes(
    episodes: Sequence[Episode], val_fraction: float, seed: int
) -> tuple[list[Episode], list[Episode]]:
    """Split episodes into training and held-out ones, by whole episode.

    ``round(val_fraction * n)`` episodes are held out (at least 1 when the fraction is > 0 and
    n >= 2), chosen at random under ``seed``.
    """
    n = len(episodes)
    n_val = round(val_fraction * n)
    if val_fraction > 0 and n >= 2:
        n_val = min(max(n_val, 1), n - 1)
    else:
        n_val = 0
    order = np.random.default_rng(seed).permutation(n)
    val = sorted(order[:n_val].tolist())
    return [episodes[i] for i in range(n) if i not in val], [episodes[i] for i in val]


@dataclass
class _Prepared:
    """An episode as tensors: images uint8 (T, 3, H, W), joints and targets normalised.

    ``joint_weights`` (T - 1, 1) float32 is 1 on the labelled steps, 0 elsewhere (None: all).
    ``points`` (T, k, 2): the frozen position encoder's points of the clean frames, when
    they are computed once (:attr:`TrainConfig.point_noise`); None: encoded at every pass.
    """

    images: torch.Tensor
    joints: torch.Tensor
    targets: torch.Tensor
    joint_weights: torch.Tensor | None = None
    points: torch.Tensor | None = None


def _prepare(
    episodes: Sequence[Episode], normalizer: JointNormalizer, use_targets: bool
) -> list[_Prepared]:
    out = []
    for ep in episodes:
        images = torch.from_numpy(np.ascontiguousarray(ep.images)).permute(0, 3, 1, 2)
        joints = torch.from_numpy(normalizer.normalize(ep.joints))
        raw_targets = ep.targets if use_targets and ep.targets is not None else ep.joints[1:]
        targets = torch.from_numpy(normalizer.normalize(raw_targets))
        weights = None
        if ep.joint_mask is not None and not ep.joint_mask.all():
            weights = torch.from_numpy(ep.joint_mask.astype(np.float32)[:, None])
        out.append(_Prepared(images.contiguous(), joints, targets, weights))
    return out


def _cache_points(model: SARNN, data: Sequence[_Prepared]) -> None:
    """Fill each episode's ``points`` with the position encoder's points of its clean frames.

    One batch per episode, as a pass over the episode computes them.
    """
    with torch.no_grad():
        for ep in data:
            ep.points = model.encode_points(ep.images.to(torch.float32).mul_(1.0 / 255.0))


POSITION_ENCODER_FIELDS: tuple[str, ...] = (
    "image_size",
    "channels",
    "kernel_size",
    "k_dim",
    "negative_slope",
    "temperature",
)
"""The :class:`SARNNConfig` fields that shape the position encoder and its spatial softmax: a
model that takes another checkpoint's attention (``attention_init``) keeps them; the LSTM's size
(``rec_dim``) and the heatmap's width (``heatmap_size``) are its own."""


def config_around_encoder(encoder: SARNNConfig, **overrides: Any) -> SARNNConfig:
    """Return the architecture of a fresh model around the position encoder of ``encoder``.

    ``overrides`` change fields outside :data:`POSITION_ENCODER_FIELDS` (e.g. ``rec_dim=100``).

    Raises
    ------
    ValueError
        An override of a field that shapes the position encoder.
    """
    fixed = sorted(set(overrides) & set(POSITION_ENCODER_FIELDS))
    if fixed:
        raise ValueError(
            f"{', '.join(fixed)} shape the position encoder taken from the attention checkpoint: "
            "only the other fields (rec_dim, heatmap_size, joint_dim) can change around it"
        )
    return replace(encoder, **overrides)


def fresh_model_config(episodes: Sequence[Episode], **overrides: Any) -> SARNNConfig:
    """Return the :class:`SARNNConfig` of a new model for these episodes.

    Joints and image size come from the first episode; ``overrides`` set other fields (e.g.
    ``heatmap_size=0.02``).
    """
    if not episodes:
        raise ValueError("no episodes to size the model on")
    first = episodes[0]
    return SARNNConfig(
        joint_dim=first.joints.shape[1], image_size=first.images.shape[1:3], **overrides
    )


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


def _resolve_targets(episodes: Sequence[Episode], mode: str) -> bool:
    have = [ep.targets is not None for ep in episodes]
    if mode == "targets" and not all(have):
        raise ValueError("targets='targets' but some episodes carry no joint targets")
    return mode == "targets" or (mode == "auto" and all(have))


class SARNNTrainer:
    """One SARNN training (or fine-tuning) run, step by step (see :func:`train_sarnn`).

    The constructor checks the options and prepares the data (:meth:`_load_inits`,
    :meth:`_split`, :meth:`_resolve_model_config`, :meth:`_prepare_data`); :meth:`run` builds
    the model and optimizer under the seed (:meth:`_build_model`, :meth:`_start`), restores a
    stopped run (:meth:`_restore`), trains epoch by epoch (:meth:`_epoch`: the schedule, one
    pass, :meth:`_validate`, :meth:`_record`, :meth:`_save_state` and the best checkpoint) and
    ends with the best weights (:meth:`_finish`).

    Its parameters are those of :func:`train_sarnn`.
    """

    def __init__(
        self,
        episodes: Sequence[Episode],
        config: TrainConfig | None = None,
        *,
        val_episodes: Sequence[Episode] | None = None,
        model_config: SARNNConfig | None = None,
        init: str | Path | Checkpoint | None = None,
        attention_init: str | Path | Checkpoint | None = None,
        normalizer: JointNormalizer | None = None,
        out: str | Path | None = None,
        plot: bool = True,
        progress: bool = True,
        metadata: dict[str, Any] | None = None,
        resume: bool = False,
    ) -> None:
        self.config = config = config or TrainConfig()
        episodes = list(episodes)
        if not episodes:
            raise ValueError("no training episodes")
        self.start = time.perf_counter()
        self.out, self.plot, self.progress, self.resume = out, plot, progress, resume
        self.extra_metadata = metadata
        self._load_inits(init, attention_init)
        self._split(episodes, val_episodes)
        self.model_config = self._resolve_model_config(model_config)
        if self.init_ckpt is not None:
            normalizer = normalizer or self.init_ckpt.normalizer
        if normalizer is None:
            normalizer = JointNormalizer.fit(
                [ep.joints for ep in self.train_eps]
                + [ep.targets for ep in self.train_eps if ep.targets is not None],
                margin=config.norm_margin,
            )
        self.normalizer = normalizer
        ramp = config.point_ramp_epochs
        if ramp is None:
            ramp = 0 if self.init_ckpt is not None else config.epochs // 4
        self.ramp = ramp
        self._prepare_data()

    def _load_inits(
        self, init: str | Path | Checkpoint | None, attention_init: str | Path | Checkpoint | None
    ) -> None:
        """Read the starting checkpoints and check they go together with the config."""
        load = lambda c: load_checkpoint(c) if isinstance(c, str | Path) else c  # noqa: E731
        self.init_ckpt, self.attention_ckpt = load(init), load(attention_init)
        if self.attention_ckpt is not None and self.init_ckpt is not None:
            raise ValueError(
                "attention_init starts a fresh model with that checkpoint's position encoder: it "
                "cannot be combined with init (which fixes every weight)"
            )
        if self.config.freeze_attention and self.init_ckpt is None and self.attention_ckpt is None:
            raise ValueError(
                "freeze_attention keeps a position encoder: give init or attention_init (a "
                "checkpoint whose attention points already sit on their targets)"
            )

    def _split(self, episodes: list[Episode], val_episodes: Sequence[Episode] | None) -> None:
        """Hold out the validation episodes and check that all episodes share their shapes."""
        config = self.config
        if val_episodes is None:
            train_eps, val_eps = split_episodes(episodes, config.val_fraction, config.seed)
        else:
            train_eps, val_eps = episodes, list(val_episodes)
        joint_dims = {ep.joints.shape[1] for ep in train_eps + val_eps}
        image_sizes = {ep.images.shape[1:3] for ep in train_eps + val_eps}
        if len(joint_dims) != 1 or len(image_sizes) != 1:
            raise ValueError(
                f"episodes differ in joint count {sorted(joint_dims)} or image size "
                f"{sorted(image_sizes)}"
            )
        self.train_eps, self.val_eps = train_eps, val_eps
        self.joint_dim, self.image_size = joint_dims.pop(), image_sizes.pop()

    def _resolve_model_config(self, model_config: SARNNConfig | None) -> SARNNConfig:
        """Return the architecture: ``init``'s, around the attention checkpoint's, or fresh."""
        joint_dim, image_size = self.joint_dim, self.image_size
        if self.init_ckpt is not None:
            if model_config is not None:
                raise ValueError("model_config cannot be given with init (the init fixes it)")
            model_config = self.init_ckpt.model_config
        elif self.attention_ckpt is not None:
            encoder = self.attention_ckpt.model_config
            if model_config is None:
                model_config = encoder
            differ = [f for f in POSITION_ENCODER_FIELDS
                      if getattr(model_config, f) != getattr(encoder, f)]  # fmt: skip
            if differ:
                raise ValueError(
                    f"model_config differs from the attention checkpoint's in "
                    f"{', '.join(differ)}, which shape the position encoder it provides "
                    "(config_around_encoder changes only the other fields)"
                )
        else:
            model_config = model_config or SARNNConfig(joint_dim=joint_dim, image_size=image_size)
        if model_config.joint_dim != joint_dim or tuple(model_config.image_size) != image_size:
            raise ValueError(
                f"data have {joint_dim} joints and {image_size} images; the model expects "
                f"{model_config.joint_dim} joints and {tuple(model_config.image_size)} images"
            )
        return model_config

    def _prepare_data(self) -> None:
        """Normalise the episodes into tensors; the median frame for the foreground weight."""
        config = self.config
        self.use_targets = _resolve_targets(self.train_eps + self.val_eps, config.targets)
        self.train_data = _prepare(self.train_eps, self.normalizer, self.use_targets)
        self.val_data = _prepare(self.val_eps, self.normalizer, self.use_targets)
        self.background = None
        if config.foreground_weight > 0:
            frame = median_frame(self.train_eps)
            self.background = torch.from_numpy(frame).permute(2, 0, 1) / 255.0

    def run(self) -> TrainResult:
        """Train (or go on with a stopped run); return the best weights and the curves.

        Raises
        ------
        RuntimeError
            If no epoch gave a finite loss.
        """
        config = self.config
        with torch_threads(config.threads) as threads, torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.model = self._build_model()
            self._start(threads)
            self._restore()
            self.session_start, self.start = self.start, self.start - self.earlier_s
            bar = _progress(config.epochs, self.progress)
            bar.update(self.first_epoch)
            self.finished = self.first_epoch >= config.epochs
            try:
                for epoch in range(self.first_epoch, config.epochs):
                    if self._epoch(epoch, bar):
                        break
            finally:
                bar.close()
        return self._finish()

    def _build_model(self) -> SARNN:
        """Build the model under the seed: weights from ``init`` or the attention checkpoint."""
        config = self.config
        model = SARNN(self.model_config)
        if self.init_ckpt is not None:
            model.load_state_dict(self.init_ckpt.state_dict)
        if self.attention_ckpt is not None:
            prefix = "pos_encoder."
            model.pos_encoder.load_state_dict(
                {
                    key[len(prefix) :]: value
                    for key, value in self.attention_ckpt.state_dict.items()
                    if key.startswith(prefix)
                }
            )
        if config.freeze_attention:
            model.pos_encoder.requires_grad_(False)
        model.set_conv_precision(config.conv_precision)
        if config.freeze_attention:
            # Validation sees clean frames, whose points a frozen encoder fixes.
            _cache_points(model, self.val_data)
            if config.points_computed_once:
                _cache_points(model, self.train_data)
        if config.conv_precision == "bfloat16" and not native_bfloat16():
            warnings.warn(
                "conv_precision='bfloat16' on a CPU without native bf16 kernels (oneDNN reports "
                f"none; capability {torch.backends.cpu.get_cpu_capability()}): the convolutions "
                "are emulated and train several times slower than in float32; use "
                "conv_precision='float32' (--conv-precision float32) here",
                UserWarning,
                stacklevel=4,  # the caller of train_sarnn
            )
        return model

    def _start(self, threads: int) -> None:
        """Seed the shuffling and augmentation, make the optimizer and the run's metadata."""
        config, init, attention = self.config, self.init_ckpt, self.attention_ckpt
        self.generator = torch.Generator().manual_seed(config.seed + 1)
        self.rng = np.random.default_rng(config.seed + 2)
        trained = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(trained, lr=config.lr, eps=config.adam_eps)
        self.history: dict[str, list[float]] = {k: [] for k in _HISTORY_KEYS}
        self.best_loss, self.best_epoch, self.best_state = math.inf, 0, None
        self.base_meta = {
            **(self.extra_metadata or {}),
            "train_config": config.to_dict(),
            "train_episodes": [ep.name for ep in self.train_eps],
            "val_episodes": [ep.name for ep in self.val_eps],
            "train_frames": int(sum(len(ep) for ep in self.train_eps)),
            "targets": "targets" if self.use_targets else "next_joints",
            "point_ramp_epochs": self.ramp,
            "init": str(init.path) if init is not None and init.path else None,
            "attention_init": (
                str(attention.path) if attention is not None and attention.path else None
            ),
            "points_computed_once": config.points_computed_once,
            "threads": threads,
            "torch_version": torch.__version__,
        }
        self.state_path = resume_state_path(self.out) if self.out is not None else None
        if self.resume and self.state_path is None:
            raise ValueError("resume=True needs out (the run's state lives beside it)")
        self.identity = _run_identity(
            config,
            self.train_eps,
            self.val_eps,
            model=self.model_config.to_dict(),
            normalization=self.normalizer.to_dict(),
            point_ramp_epochs=self.ramp,
            targets=self.use_targets,
            init=None if init is None else str(init.path),
            attention_init=None if attention is None else str(attention.path),
            threads=threads,
            torch=torch.__version__,
        )

    def _restore(self) -> None:
        """With ``resume``, take up the state a stopped run left (weights, RNGs, curves)."""
        self.first_epoch, self.earlier_s = 0, 0.0
        state_path, out = self.state_path, self.out
        if not self.resume or state_path is None:
            return
        if not state_path.is_file() and Path(out).exists():
            raise ValueError(
                f"nothing to resume: {out} exists and {state_path} does not (the run finished); "
                "train without resume to start afresh"
            )
        if not state_path.is_file():
            return
        restored = _load_train_state(state_path, self.identity)
        self.model.load_state_dict(restored["model"])
        self.optimizer.load_state_dict(restored["optimizer"])
        self.rng.bit_generator.state = restored["rng"]
        self.generator.set_state(restored["generator"])
        self.history = {k: list(restored["history"][k]) for k in _HISTORY_KEYS}
        self.best_loss, self.best_epoch = restored["best_loss"], restored["best_epoch"]
        self.best_state = restored["best_state"]
        self.first_epoch, self.earlier_s = restored["epoch"], restored["wall_time_s"]
        self.base_meta["resumed_at_epoch"] = self.first_epoch

    def _epoch(self, epoch: int, bar: Any) -> bool:
        """Train epoch ``epoch`` (0-based) and save what it gives; return whether to stop."""
        config = self.config
        tic = time.perf_counter()
        lr = cosine_lr(epoch, config.epochs, config.lr, config.lr_final)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        w_pt = point_loss_weight(epoch, self.ramp, config.point_weight)
        weights = {"image": config.image_weight, "joint": config.joint_weight, "point": w_pt}
        train_terms = _train_epoch(
            self.model, self.optimizer, self.train_data, self.rng, self.generator, config,
            weights, self.background,
        )  # fmt: skip
        final = epoch == config.epochs - 1
        last = final or _out_of_time(self.session_start, config)
        val = self._validate(epoch, final)
        full = {**weights, "point": config.point_weight}
        terms = val if self.val_data else train_terms
        selection = sum(full[k] * terms[k] for k in full if full[k] > 0)
        row = {
            "epoch": epoch + 1,
            "lr": lr,
            "point_weight": w_pt,
            "train_loss": sum(weights[k] * train_terms[k] for k in weights if weights[k] > 0),
            "train_image": train_terms["image"],
            "train_joint": train_terms["joint"],
            "train_point": train_terms["point"],
            "val_loss": selection if self.val_data else math.nan,
            "val_image": val["image"],
            "val_joint": val["joint"],
            "val_point": val["point"],
            "epoch_time_s": time.perf_counter() - tic,
        }
        improved = self._record(epoch, row, selection)
        # The state first: a checkpoint without a state file is a finished run.
        self._save_state(epoch)
        if improved and self.out is not None:
            save_checkpoint(self.out, self.model, self.normalizer, self._metadata())
        bar.update(1)
        bar.set_postfix(
            train=f"{row['train_loss']:.4f}", val=f"{row['val_loss']:.4f}", best=self.best_epoch
        )
        self.finished = final
        return last

    def _validate(self, epoch: int, final: bool) -> dict[str, float]:
        """Return the held-out losses on their schedule (and at the final epoch), else NaN.

        On the schedule only, so that a run stopped at its time limit and resumed sees the
        epochs an uninterrupted run sees.
        """
        if self.val_data and ((epoch + 1) % self.config.val_every == 0 or final):
            return _evaluate_losses(self.model, self.val_data, self.config.image_weight > 0)
        return {"image": math.nan, "joint": math.nan, "point": math.nan}

    def _record(self, epoch: int, row: dict[str, float], selection: float) -> bool:
        """Append the epoch's row to the curves; keep the weights if they are the best so far."""
        for key in _HISTORY_KEYS:
            self.history[key].append(float(row[key]))
        improved = math.isfinite(selection) and selection <= self.best_loss
        if improved:
            self.best_loss, self.best_epoch = selection, epoch + 1
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        return improved

    def _save_state(self, epoch: int) -> None:
        """Write the run's state after epoch ``epoch`` (what :meth:`_restore` reads)."""
        if self.state_path is None:
            return
        atomic_torch_save(
            {
                **self.identity,
                "epoch": epoch + 1,
                "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "rng": self.rng.bit_generator.state,
                "generator": self.generator.get_state(),
                "history": self.history,
                "best_loss": self.best_loss,
                "best_epoch": self.best_epoch,
                "best_state": self.best_state,
                "wall_time_s": time.perf_counter() - self.start,
            },
            self.state_path,
        )

    def _metadata(self) -> dict[str, Any]:
        """Return the checkpoint's metadata as of now."""
        return _metadata(self.base_meta, self.history, self.best_epoch, self.best_loss, self.start)

    def _finish(self) -> TrainResult:
        """Load the best weights, write the checkpoint and its loss curves; return the result."""
        if self.best_state is None:
            raise RuntimeError("training diverged: no finite loss in any epoch")
        if self.finished and self.state_path is not None:
            self.state_path.unlink(missing_ok=True)
        model = self.model
        model.load_state_dict(self.best_state)
        model.set_conv_precision("float32")
        model.eval()
        wall = time.perf_counter() - self.start
        meta = self._metadata()
        path = None
        if self.out is not None:
            path = save_checkpoint(self.out, model, self.normalizer, meta)
            if self.plot:
                from dpl_aug_env.policies.visualize import plot_losses

                plot_losses(self.history, loss_plot_path(path))
        return TrainResult(
            model, self.normalizer, self.history, self.best_epoch, self.best_loss, wall, path, meta
        )


def train_sarnn(
    episodes: Sequence[Episode],
    config: TrainConfig | None = None,
    *,
    val_episodes: Sequence[Episode] | None = None,
    model_config: SARNNConfig | None = None,
    init: str | Path | Checkpoint | None = None,
    attention_init: str | Path | Checkpoint | None = None,
    normalizer: JointNormalizer | None = None,
    out: str | Path | None = None,
    plot: bool = True,
    progress: bool = True,
    metadata: dict[str, Any] | None = None,
    resume: bool = False,
) -> TrainResult:
    """Train a SARNN (or fine-tune one: continual learning) and keep the best weights.

    Parameters
    ----------
    episodes : sequence of Episode
        Training episodes; when ``val_episodes`` is None, ``config.val_fraction`` of them are
        held out by episode.
    config : TrainConfig, optional
        Hyperparameters.
    val_episodes : sequence of Episode, optional
        Held-out episodes (e.g. a dataset's own split).
    model_config : SARNNConfig, optional
        Architecture of a fresh model (default :class:`SARNNConfig` with J from the data, image
        size from the data). Not allowed with ``init``.
    init : path or Checkpoint, optional
        Start from this checkpoint's weights, config and normalisation (fine-tuning).
    attention_init : path or Checkpoint, optional
        Start a fresh model (its architecture from this checkpoint unless ``model_config`` is
        given, every other weight drawn under ``config.seed``, the normalisation fitted on the
        data) whose position encoder is this checkpoint's: its attention points, e.g. those of
        an encoder trained to find chosen targets or of a packaged policy. A ``model_config``
        given with it must agree on :data:`POSITION_ENCODER_FIELDS` (see
        :func:`config_around_encoder`). Not allowed with ``init``.
    normalizer : JointNormalizer, optional
        Joint normalisation; default: ``init``'s, else fitted on the training episodes' joints
        and targets (held-out ones are not looked at).
    out : path, optional
        Checkpoint file, rewritten whenever the selection loss improves; the loss curves go
        beside it as ``<stem>.losses.png`` when ``plot``, and the run's state after every epoch
        as ``<stem>.resume.pt`` (see ``resume``; removed when the last epoch is done, kept when
        the time limit stops the run).
    plot : bool
        Write the loss-curve PNG (needs matplotlib).
    progress : bool
        Show a progress bar (tqdm).
    metadata : dict, optional
        Extra entries for the checkpoint's metadata (e.g. the data sets' names, the command).
    resume : bool
        Continue the run whose state :func:`resume_state_path` of ``out`` holds (written after
        every epoch; removed when the last epoch is done): same data and configuration
        (``time_limit_s`` aside), and the result is bit-identical to an uninterrupted run.
        Without a state file the run starts from scratch, unless ``out`` exists (a finished
        run: an error).

    Returns
    -------
    TrainResult

    Raises
    ------
    ValueError
        No episodes, images or joints that do not fit the model, or invalid options.

    Notes
    -----
    Bit-identical under ``config.seed`` for the same data, thread count and torch build.
    """
    return SARNNTrainer(
        episodes, config, val_episodes=val_episodes, model_config=model_config, init=init,
        attention_init=attention_init, normalizer=normalizer, out=out, plot=plot,
        progress=progress, metadata=metadata, resume=resume,
    ).run()  # fmt: skip


_HISTORY_KEYS = (
    "epoch",
    "lr",
    "point_weight",
    "train_loss",
    "train_image",
    "train_joint",
    "train_point",
    "val_loss",
    "val_image",
    "val_joint",
    "val_point",
    "epoch_time_s",
)


def loss_plot_path(checkpoint: str | Path) -> Path:
    """Where :func:`train_sarnn` writes the loss curves of ``checkpoint``: ``<stem>.losses.png``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.stem + ".losses.png")


TRAIN_STATE_FORMAT = "dpl_aug_env.sarnn.train_state"


def resume_state_path(checkpoint: str | Path) -> Path:
    """Return where :func:`train_sarnn` keeps a run's state: ``<checkpoint stem>.resume.pt``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.stem + ".resume.pt")


def _run_identity(
    config: TrainConfig,
    train_eps: Sequence[Episode],
    val_eps: Sequence[Episode],
    **resolved: Any,
) -> dict[str, Any]:
    """Return what a resumed run must share with the saved one (the time limit may differ).

    ``resolved``: what the configuration leaves to the call (model, normalisation, point ramp,
    targets, init checkpoint, threads, torch build).
    """
    settings = {k: v for k, v in config.to_dict().items() if k != "time_limit_s"}
    settings.update(plain_values(resolved))
    return {
        "format": TRAIN_STATE_FORMAT,
        "settings": settings,
        "train_episodes": [f"{ep.name}:{len(ep)}" for ep in train_eps],
        "val_episodes": [f"{ep.name}:{len(ep)}" for ep in val_eps],
    }


def _load_train_state(path: Path, identity: dict[str, Any]) -> dict[str, Any]:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(
            f"{path} is not a readable training state ({exc}); delete it to start afresh"
        ) from exc
    if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT:
        raise ValueError(f"{path} is not a SARNN training state; delete it to start afresh")
    for key in ("train_episodes", "val_episodes", "settings"):
        if state.get(key) != identity[key]:
            if key == "settings":
                theirs, ours = state.get(key) or {}, identity[key]
                what = ", ".join(
                    f"{k}: {theirs.get(k)!r} there, {ours.get(k)!r} now"
                    for k in sorted(set(theirs) | set(ours))
                    if theirs.get(k) != ours.get(k)
                )
            else:
                theirs, ours = state.get(key) or [], identity[key]
                differ = sorted(set(theirs) ^ set(ours))[:3]
                what = f"other {key.replace('_', ' ')}: {', '.join(differ) or 'another order'}"
            raise ValueError(
                f"{path} belongs to another run ({what}); resume with the same data and "
                "settings, or delete it to start afresh"
            )
    return state


def _out_of_time(start: float, config: TrainConfig) -> bool:
    return config.time_limit_s is not None and time.perf_counter() - start > config.time_limit_s


def _metadata(
    base: dict[str, Any],
    history: dict[str, list[float]],
    best_epoch: int,
    best_loss: float,
    start: float,
) -> dict[str, Any]:
    return {
        **base,
        "epochs_run": len(history["epoch"]),
        "best_epoch": best_epoch,
        "best_loss": best_loss,
        "wall_time_s": time.perf_counter() - start,
        "history": {k: list(v) for k, v in history.items()},
    }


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


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional for this sub-package
        return _NoBar()
    return tqdm(total=total, desc="train SARNN", unit="epoch")


def episodes_from_arrays(
    images: Sequence[np.ndarray],
    joints: Sequence[np.ndarray],
    targets: Sequence[np.ndarray | None] | None = None,
    names: Sequence[str] | None = None,
) -> list[Episode]:
    """Build :class:`Episode` objects from parallel lists of arrays (validating each)."""
    if len(images) != len(joints):
        raise ValueError(f"{len(images)} image sequences but {len(joints)} joint sequences")
    targets = list(targets) if targets is not None else [None] * len(images)
    names = list(names) if names is not None else [str(i) for i in range(len(images))]
    return [Episode(i, j, t, n) for i, j, t, n in zip(images, joints, targets, names, strict=True)]


def load_npz_episodes(path: str | Path, successful_only: bool = True) -> list[Episode]:
    """Read episodes from an ``.npz`` archive (a simple exchange format, e.g. for tests).

    Keys ``images_<name>`` (T, H, W, 3) uint8 and ``joints_<name>`` (T, J), optionally
    ``actions_<name>`` (T - 1, J) (the joint targets) and ``success_<name>`` (bool; failed
    episodes are skipped when ``successful_only``). Episodes come in sorted name order.

    Raises
    ------
    ValueError
        No episodes, or an ``images_`` key without its ``joints_``.
    """
    path = Path(path)
    with np.load(path) as archive:
        names = sorted(k.removeprefix("images_") for k in archive.files if k.startswith("images_"))
        episodes = []
        for name in names:
            if f"joints_{name}" not in archive.files:
                raise ValueError(f"{path}: images_{name} has no joints_{name}")
            if successful_only and f"success_{name}" in archive.files:
                if not bool(archive[f"success_{name}"]):
                    continue
            targets = archive[f"actions_{name}"] if f"actions_{name}" in archive.files else None
            episodes.append(
                Episode(archive[f"images_{name}"], archive[f"joints_{name}"], targets, name)
            )
    if not episodes:
        raise ValueError(f"{path} holds no (successful) episodes")
    return episodes


__all__ = [
    "BACKGROUND_FRAMES",
    "FOREGROUND_SCALE",
    "POSITION_ENCODER_FIELDS",
    "TARGET_MODES",
    "Episode",
    "TrainConfig",
    "TrainResult",
    "config_around_encoder",
    "cosine_lr",
    "default_threads",
    "episodes_from_arrays",
    "foreground_weights",
    "fresh_model_config",
    "load_npz_episodes",
    "loss_plot_path",
    "median_frame",
    "point_loss_weight",
    "split_episodes",
    "torch_threads",
    "train_sarnn",
]
