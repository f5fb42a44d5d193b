"""Rollout collection and datasets: demonstrations and augmented data as Minari datasets.

* :func:`collect` runs a policy (with or without
  :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`) and writes a Minari dataset resampled to
  the dataset period, resumably, with parallel workers or on Ray (:mod:`.collect`);
* :func:`load_sequences` reads one or several datasets for training: (image, joints) sequences
  split by episode, with per-joint min/max statistics (:mod:`.loader`);
* :func:`open_dataset` opens a dataset with clear errors; :func:`episode_metadata` reads the
  per-episode metadata (:mod:`.store`);
* :func:`grid_indices` and :func:`frames_per_dataset_period` are the resampling rule
  (:mod:`.resample`).

Minari and h5py come with the ``data`` extra (``pip install 'dpl-aug-env[data]'``), Ray with
``ray``.
"""

from dpl_aug_env.data.collect import (
    BACKENDS,
    ENV_ID,
    KEEP_MODES,
    CollectionConfig,
    CollectionResult,
    collect,
    make_env,
    run_attempt,
)
from dpl_aug_env.data.loader import (
    EpisodeSequence,
    TrainingData,
    check_dataset_matches_env,
    load_sequences,
)
from dpl_aug_env.data.resample import frames_per_dataset_period, grid_indices
from dpl_aug_env.data.store import (
    DatasetError,
    EpisodeRecord,
    dataset_path,
    default_root,
    episode_metadata,
    open_dataset,
    package_metadata,
)

__all__ = [
    "BACKENDS",
    "ENV_ID",
    "KEEP_MODES",
    "CollectionConfig",
    "CollectionResult",
    "DatasetError",
    "EpisodeRecord",
    "EpisodeSequence",
    "TrainingData",
    "check_dataset_matches_env",
    "collect",
    "dataset_path",
    "default_root",
    "episode_metadata",
    "frames_per_dataset_period",
    "grid_indices",
    "load_sequences",
    "make_env",
    "open_dataset",
    "package_metadata",
    "run_attempt",
]
