"""SARNN policies: the model, its training, and the policy wrapper that runs it.

Depends only on torch and numpy (matplotlib for the plots, imported when called).

* :class:`SARNN` (:class:`SARNNConfig`): the spatial-attention RNN.
* :func:`train_sarnn` (:class:`TrainConfig`, :class:`Episode`): training and fine-tuning.
* :func:`save_checkpoint`, :func:`load_checkpoint`: safe checkpoints (``weights_only``).
* :class:`SARNNPolicy`: ``reset()``, ``act(obs)``, ``reference(obs, horizon)``, ``predict``.
"""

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
