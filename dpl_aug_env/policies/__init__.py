"""SARNN policies: the model, its training, and the policy wrapper that runs it; named policies.

Depends only on torch and numpy (matplotlib for the plots, imported when called). The names
below are imported when first used, so that the modules that need no torch
(:mod:`.factory`, :mod:`.replay`, :mod:`.identity`) load without it.

* :class:`SARNN` (:class:`SARNNConfig`): the spatial-attention RNN.
* :func:`train_sarnn` (:class:`TrainConfig`, :class:`Episode`): training and fine-tuning.
* :func:`save_checkpoint`, :func:`load_checkpoint`: safe checkpoints (``weights_only``).
* :class:`SARNNPolicy`: ``reset()``, ``act(obs)``, ``reference(obs, horizon)``, ``predict``.
* :mod:`.factory`: the policies built by name (:func:`~.factory.make_policy`,
  :class:`~.factory.NamedPolicy`); :mod:`.replay`: the open-loop replay baseline;
  :mod:`.identity`: how a result names its checkpoint.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dpl_aug_env.policies.checkpoint import (
        Checkpoint,
        CheckpointError,
        default_checkpoint_path,
        load_checkpoint,
        save_checkpoint,
    )
    from dpl_aug_env.policies.normalization import JointNormalizer
    from dpl_aug_env.policies.policy import REFERENCE_MODES, SARNNPolicy
    from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig, count_parameters
    from dpl_aug_env.policies.train import Episode, TrainConfig, TrainResult, train_sarnn

_HOMES = {
    "Checkpoint": "checkpoint",
    "CheckpointError": "checkpoint",
    "default_checkpoint_path": "checkpoint",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
    "JointNormalizer": "normalization",
    "REFERENCE_MODES": "policy",
    "SARNNPolicy": "policy",
    "SARNN": "sarnn",
    "SARNNConfig": "sarnn",
    "count_parameters": "sarnn",
    "Episode": "train",
    "TrainConfig": "train",
    "TrainResult": "train",
    "train_sarnn": "train",
}


def __getattr__(name: str) -> Any:
    """Import ``name`` from its module on first use (PEP 562)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})


__all__ = [
    "REFERENCE_MODES",
    "SARNN",
    "Checkpoint",
    "CheckpointError",
    "Episode",
    "JointNormalizer",
    "SARNNConfig",
    "SARNNPolicy",
    "TrainConfig",
    "TrainResult",
    "count_parameters",
    "default_checkpoint_path",
    "load_checkpoint",
    "save_checkpoint",
    "train_sarnn",
]
