"""The data interface of training: :class:`Episode`, built, read and split.

An episode is in memory: images (T, H, W, 3) uint8 and joints (T, J) float32, optionally the
joint targets that were commanded and a mask of the labelled steps. Any loader can produce it
(``dpl_aug_env.data`` for Minari datasets; :func:`episodes_from_arrays` and
:func:`load_npz_episodes` here); :func:`split_episodes` holds some out by whole episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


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
