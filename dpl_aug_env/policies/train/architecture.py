"""The architecture of a fresh model: :func:`fresh_model_config`, :func:`config_around_encoder`.

A model that takes another checkpoint's position encoder (``attention_init``) keeps the
:data:`POSITION_ENCODER_FIELDS` of its :class:`~dpl_aug_env.policies.sarnn.SARNNConfig`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from dpl_aug_env.policies.sarnn import SARNNConfig
from dpl_aug_env.policies.train.episodes import Episode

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
