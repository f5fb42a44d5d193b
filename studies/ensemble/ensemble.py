"""Merge SARNNs that share a position encoder into one SARNN that runs them side by side.

Recurrent halves trained around the same frozen position encoder (``dpl-aug train
--attention-init CKPT --freeze-attention``) differ in their LSTM and heads only. Their
average is itself a :class:`~dpl_aug_env.policies.sarnn.SARNN`: one LSTM cell whose hidden
state stacks the members' (``rec_dim`` the sum of theirs), its input weights stacked gate by
gate, its recurrent weights block-diagonal, so that each member's block evolves exactly as the
member would; the joint head averages the members' joint predictions in physical units; the
point head averages their point pre-activations. Members normalised with different joint
ranges are folded onto the union of those ranges (an affine map of each member's joint inputs
and outputs), so the merged model's joints are exactly the mean of the members' (clipping
aside: the packaged policy clips to the union range).

The result is an ordinary checkpoint: every command and :class:`SARNNPolicy` take it, and it
costs one encoder pass per step like each member (the LSTM is ``K`` times wider). Fed back in
:meth:`SARNNPolicy.reference`, the averaged points and joints drive every member's next step,
so a recursive reference beyond one step is the ensemble's own, not the mean of the members'
recursions. Fine-tuning a merged checkpoint trains the block-diagonal cell as one wider LSTM.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dpl_aug_env.policies.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.sarnn import SARNN

GATES = 4
"""Gates of an LSTM cell, stacked in its weights in the order input, forget, cell, output."""

MEMBER_PARTS = ("rec.", "joint_decoder.", "point_decoder.")
"""State-dict prefixes that belong to each member; every other weight is shared."""


def _as_checkpoint(source: str | Path | Checkpoint) -> Checkpoint:
    return source if isinstance(source, Checkpoint) else load_checkpoint(source)


def _check_members(members: Sequence[Checkpoint]) -> None:
    if len(members) < 2:
        raise ValueError(f"an ensemble needs at least 2 checkpoints, got {len(members)}")
    first = members[0].model_config.to_dict()
    first.pop("rec_dim")
    for index, member in enumerate(members[1:], start=1):
        config = member.model_config.to_dict()
        config.pop("rec_dim")
        differ = sorted(k for k in first if first[k] != config[k])
        if differ:
            raise ValueError(
                f"checkpoint {index} differs from checkpoint 0 in {', '.join(differ)}: members "
                "may differ in rec_dim only"
            )
        shared = [
            key
            for key, value in members[0].state_dict.items()
            if key.startswith("pos_encoder.") and not torch.equal(value, member.state_dict[key])
        ]
        if shared:
            raise ValueError(
                f"checkpoint {index} has another position encoder than checkpoint 0 ({shared[0]} "
                "differs): an ensemble needs members trained around the same frozen encoder "
                "(dpl-aug train --attention-init CKPT --freeze-attention)"
            )


def union_normalizer(normalizers: Sequence[JointNormalizer]) -> JointNormalizer:
    """Return the smallest normalisation that contains every one of ``normalizers``' ranges."""
    low = np.min([n.low for n in normalizers], axis=0)
    high = np.max([n.high for n in normalizers], axis=0)
    return JointNormalizer(low, high)


def merge_recurrent(
    checkpoints: Sequence[str | Path | Checkpoint],
) -> tuple[SARNN, JointNormalizer, dict[str, Any]]:
    """Merge checkpoints that share a position encoder into one SARNN (see the module).

    Parameters
    ----------
    checkpoints : sequence of path or Checkpoint
        At least two, equal in architecture except ``rec_dim`` and equal (bit for bit) in their
        position encoder; the image encoder and decoder are taken from the first.

    Returns
    -------
    model : SARNN
        ``rec_dim`` the members' sum, in eval mode.
    normalizer : JointNormalizer
        The union of the members' joint ranges.
    metadata : dict
        ``ensemble`` (each member's path, ``rec_dim`` and metadata), the members' common
        ``env_id``, ``train_config`` and ``attention_init`` (the first member's), and the
        episodes any member trained on (``train_episodes``) or none did (``val_episodes``).

    Raises
    ------
    ValueError
        Fewer than two checkpoints, or members that differ in more than ``rec_dim`` or in
        their position encoder.
    """
    members = [_as_checkpoint(c) for c in checkpoints]
    _check_members(members)
    normalizer = union_normalizer([m.normalizer for m in members])
    low, scale = (torch.as_tensor(v, dtype=torch.float64) for v in normalizer.torch_scale())
    sizes = [m.model_config.rec_dim for m in members]
    total = sum(sizes)
    config = replace(members[0].model_config, rec_dim=total)
    points = 2 * config.k_dim
    merged = {k: v.clone() for k, v in members[0].state_dict.items()
              if not k.startswith(MEMBER_PARTS)}  # fmt: skip
    weight_ih = torch.zeros(GATES * total, points + config.joint_dim, dtype=torch.float64)
    weight_hh = torch.zeros(GATES * total, total, dtype=torch.float64)
    bias_ih = torch.zeros(GATES * total, dtype=torch.float64)
    bias_hh = torch.zeros(GATES * total, dtype=torch.float64)
    joint_weight = torch.zeros(config.joint_dim, total, dtype=torch.float64)
    joint_bias = torch.zeros(config.joint_dim, dtype=torch.float64)
    point_weight = torch.zeros(points, total, dtype=torch.float64)
    point_bias = torch.zeros(points, dtype=torch.float64)
    count = len(members)
    offset = 0
    for member, size in zip(members, sizes, strict=True):
        state = {k: v.to(torch.float64) for k, v in member.state_dict.items()
                 if k.startswith(MEMBER_PARTS)}  # fmt: skip
        own_low, own_scale = (
            torch.as_tensor(v, dtype=torch.float64) for v in member.normalizer.torch_scale()
        )
        # The member's normalised joints from the union's: x_m = gain * x + shift.
        gain, shift = scale / own_scale, (low - own_low) / own_scale
        w_ih = state["rec.weight_ih"].clone()
        w_joints = w_ih[:, points:]
        b_ih = state["rec.bias_ih"] + w_joints @ shift
        w_ih[:, points:] = w_joints * gain
        for gate in range(GATES):
            rows = slice(gate * total + offset, gate * total + offset + size)
            own = slice(gate * size, (gate + 1) * size)
            weight_ih[rows] = w_ih[own]
            weight_hh[rows, offset : offset + size] = state["rec.weight_hh"][own]
            bias_ih[rows] = b_ih[own]
            bias_hh[rows] = state["rec.bias_hh"][own]
        # The member's joint prediction in the union's normalised units, averaged.
        out_gain = own_scale / scale
        columns = slice(offset, offset + size)
        joint_weight[:, columns] = out_gain[:, None] * state["joint_decoder.weight"] / count
        joint_bias += (out_gain * state["joint_decoder.bias"] + (own_low - low) / scale) / count
        point_weight[:, columns] = state["point_decoder.0.weight"] / count
        point_bias += state["point_decoder.0.bias"] / count
        offset += size
    merged.update({
        "rec.weight_ih": weight_ih,
        "rec.weight_hh": weight_hh,
        "rec.bias_ih": bias_ih,
        "rec.bias_hh": bias_hh,
        "joint_decoder.weight": joint_weight,
        "joint_decoder.bias": joint_bias,
        "point_decoder.0.weight": point_weight,
        "point_decoder.0.bias": point_bias,
    })  # fmt: skip
    model = SARNN(config)
    model.load_state_dict({k: v.to(torch.float32) for k, v in merged.items()})
    return model.eval(), normalizer, _metadata(members)


def _metadata(members: Sequence[Checkpoint]) -> dict[str, Any]:
    env_ids = {m.env_id for m in members}
    trained = sorted({e for m in members for e in m.metadata.get("train_episodes", [])})
    held = sorted({e for m in members for e in m.metadata.get("val_episodes", [])} - set(trained))
    first = members[0].metadata
    return {
        "env_id": env_ids.pop() if len(env_ids) == 1 else None,
        "ensemble": [
            {
                "path": None if m.path is None else str(m.path),
                "rec_dim": m.model_config.rec_dim,
                "metadata": m.metadata,
            }
            for m in members
        ],
        "train_config": first.get("train_config"),
        "attention_init": first.get("attention_init"),
        "train_episodes": trained,
        "val_episodes": held,
    }


def save_ensemble(
    checkpoints: Sequence[str | Path | Checkpoint],
    out: str | Path,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Merge ``checkpoints`` (:func:`merge_recurrent`) and write the result atomically to ``out``.

    ``metadata`` entries are added to the merged checkpoint's (e.g. the command line).
    """
    model, normalizer, merged = merge_recurrent(checkpoints)
    return save_checkpoint(out, model, normalizer, {**merged, **(metadata or {})})


__all__ = ["MEMBER_PARTS", "merge_recurrent", "save_ensemble", "union_normalizer"]
