"""Rollout collection and datasets: demonstrations and augmented data as Minari datasets.

* :func:`collect` runs a policy (with or without
  :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`) and writes a Minari dataset resampled to
  the dataset period, resumably, with parallel workers or on Ray (:mod:`.collect`); its
  playback settings are a :class:`~dpl_aug_env.playback.Playback`; :func:`run_collection`
  takes the settings grouped (:class:`CollectionConfig`, :class:`CollectionRun`);
* :func:`load_sequences` reads one or several datasets for training: (image, joints) sequences
  split by episode, with per-joint min/max statistics; :func:`load_training_episodes` turns
  dataset ids or ``.npz`` files into SARNN training episodes (:mod:`.loader`);
* :func:`open_dataset` opens a dataset with clear errors; :func:`episode_metadata` reads the
  per-episode metadata (:mod:`.store`);
* :func:`grid_indices`, :func:`frames_per_dataset_period` and
  :func:`observations_per_dataset_period` are the resampling rule (:mod:`.resample`).

Minari and h5py come with the ``data`` extra (``pip install 'dpl-aug-env[data]'``), Ray with
``ray``.
"""

from dpl_aug_env.data.collect import CollectionResult, CollectionRun, collect, run_collection
from dpl_aug_env.data.config import KEEP_MODES, CollectionConfig, make_env
from dpl_aug_env.data.episode import run_attempt
from dpl_aug_env.data.loader import (
    EpisodeSequence,
    TrainingData,
    check_dataset_matches_env,
    load_sequences,
    load_training_episodes,
)
from dpl_aug_env.data.resample import (
    frames_per_dataset_period,
    grid_indices,
    observations_per_dataset_period,
)
from dpl_aug_env.data.store import (
    DEMOS_DATASET_ID,
    DEMOS_DATASET_IDS,
    DatasetError,
    EpisodeRecord,
    dataset_path,
    default_root,
    demos_dataset_id,
    episode_metadata,
    open_dataset,
    package_metadata,
)
from dpl_aug_env.data.workers import BACKENDS

__all__ = [
    "BACKENDS",
    "DEMOS_DATASET_ID",
    "DEMOS_DATASET_IDS",
    "KEEP_MODES",
    "CollectionConfig",
    "CollectionResult",
    "CollectionRun",
    "DatasetError",
    "EpisodeRecord",
    "EpisodeSequence",
    "TrainingData",
    "check_dataset_matches_env",
    "collect",
    "dataset_path",
    "default_root",
    "demos_dataset_id",
    "episode_metadata",
    "frames_per_dataset_period",
    "grid_indices",
    "load_sequences",
    "load_training_episodes",
    "make_env",
    "observations_per_dataset_period",
    "open_dataset",
    "package_metadata",
    "run_attempt",
    "run_collection",
]
