"""The episodes as the model's tensors: :class:`_Prepared`, made by :func:`_prepare`.

Images stay uint8 (T, 3, H, W); joints and targets are normalised; which targets are used is
:func:`_resolve_targets`'s choice; a frozen position encoder's points can be computed once
(:func:`_cache_points`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.sarnn import SARNN
from dpl_aug_env.policies.train.episodes import Episode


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


def _resolve_targets(episodes: Sequence[Episode], mode: str) -> bool:
    have = [ep.targets is not None for ep in episodes]
    if mode == "targets" and not all(have):
        raise ValueError("targets='targets' but some episodes carry no joint targets")
    return mode == "targets" or (mode == "auto" and all(have))
