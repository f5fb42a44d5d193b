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

The package has one module per concept: :mod:`.episodes` (:class:`Episode`, its loaders and
the split), :mod:`.config` (:class:`TrainConfig`), :mod:`.architecture` (a fresh model's
:class:`~dpl_aug_env.policies.sarnn.SARNNConfig`), :mod:`.prepare` (the episodes as tensors),
:mod:`.losses` (one episode's losses, the foreground weight), :mod:`.epoch` (one pass in
batches), :mod:`.schedules` (learning rate, point-loss ramp), :mod:`.threads`, :mod:`.state`
(a stopped run's state), :mod:`.report` (curves, metadata, progress) and :mod:`.trainer`
(:class:`SARNNTrainer`, :func:`train_sarnn`); the public names, and the private helpers
that benchmarks and studies use, are importable from here.
"""

from dpl_aug_env.policies.train.architecture import (
    POSITION_ENCODER_FIELDS,
    config_around_encoder,
    fresh_model_config,
)
from dpl_aug_env.policies.train.config import TARGET_MODES, TrainConfig
from dpl_aug_env.policies.train.episodes import (
    Episode,
    episodes_from_arrays,
    load_npz_episodes,
    split_episodes,
)
from dpl_aug_env.policies.train.losses import (
    BACKGROUND_FRAMES,
    FOREGROUND_SCALE,
    foreground_weights,
    median_frame,
)
from dpl_aug_env.policies.train.losses import _episode_losses as _episode_losses
from dpl_aug_env.policies.train.prepare import _cache_points as _cache_points
from dpl_aug_env.policies.train.prepare import _prepare as _prepare
from dpl_aug_env.policies.train.prepare import _Prepared as _Prepared
from dpl_aug_env.policies.train.report import loss_plot_path
from dpl_aug_env.policies.train.schedules import cosine_lr, point_loss_weight
from dpl_aug_env.policies.train.state import TRAIN_STATE_FORMAT as TRAIN_STATE_FORMAT
from dpl_aug_env.policies.train.state import resume_state_path as resume_state_path
from dpl_aug_env.policies.train.threads import default_threads, torch_threads
from dpl_aug_env.policies.train.trainer import SARNNTrainer as SARNNTrainer
from dpl_aug_env.policies.train.trainer import TrainResult, train_sarnn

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
