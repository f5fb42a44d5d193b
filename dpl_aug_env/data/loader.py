"""Read collected datasets for training: (image, joints) sequences split by episode.

:func:`load_sequences` reads one or several datasets (demonstrations and augmented data) written
by :func:`dpl_aug_env.data.collect`, checks that they fit together (same dataset period, same
image and joint shapes), splits them **by episode** (whole episodes go to training or to
validation, never single frames: neighbouring frames are nearly equal, so a frame split would
leak), and computes per-joint min/max over the training episodes (the normalisation SARNN uses,
:meth:`TrainingData.normalize`).

Example::

    from dpl_aug_env.data import load_sequences

    data = load_sequences(["dpl_aug_env/demos-v0", "dpl_aug_env/augmented-2x-mpc-v0"],
                          root="data", validation_fraction=0.2)
    images, joints, lengths = data.stack("train")      # (N, T, H, W, 3), (N, T, 9), (N,)
    x = data.normalize(joints)                          # per joint to [0, 1]
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dpl_aug_env.data.store import (
    DatasetError,
    episode_metadata,
    open_dataset,
    package_metadata,
    resolve_root,
)

SPLITS = ("train", "validation")


@dataclass
class EpisodeSequence:
    """One episode at the dataset period.

    Attributes
    ----------
    dataset_id : str
        The dataset it comes from.
    episode_id : int
        Its index in that dataset.
    seed : int or None
        Seed of its ``env.reset``.
    images : numpy.ndarray
        uint8 (T, H, W, 3): the head camera.
    joints : numpy.ndarray
        float32 (T, D): ``agent_pos`` (8 arm joints [rad] + gripper opening [m]).
    actions : numpy.ndarray
        float32 (T - 1, 9): the joint targets commanded over each step (the dataset's actions:
        the servo's setpoint at the end of the step).
    metadata : dict
        The episode's metadata (speed, smoother, success, task time, ...).
    labelled : numpy.ndarray or None
        bool (T - 1,): the steps whose action is the demonstrator's, in a takeover episode
        (:mod:`dpl_aug_env.takeover`: the steps from its hand-over on); None: every step.
    """

    dataset_id: str
    episode_id: int
    seed: int | None
    images: np.ndarray
    joints: np.ndarray
    actions: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    labelled: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.joints)


@dataclass
class TrainingData:
    """Training and validation episodes with the joint statistics of the training split.

    Attributes
    ----------
    train, validation : list of EpisodeSequence
    joint_min, joint_max : numpy.ndarray
        float32 (D,): per-joint minimum and maximum over the training episodes (the validation
        episodes are not looked at, so nothing leaks).
    period : float
        Dataset period [s] shared by every dataset.
    dataset_ids : list of str
    env_ids : list of str
        The env id each dataset was recorded on (same order as ``dataset_ids``).
    env_kwargs : list of dict
        The ``gym.make`` keyword arguments each dataset was recorded with.
    """

    train: list[EpisodeSequence]
    validation: list[EpisodeSequence]
    joint_min: np.ndarray
    joint_max: np.ndarray
    period: float
    dataset_ids: list[str]
    env_ids: list[str] = field(default_factory=list)
    env_kwargs: list[dict[str, Any]] = field(default_factory=list)

    def split(self, name: str) -> list[EpisodeSequence]:
        """Return the episodes of ``"train"`` or ``"validation"``."""
        if name not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
        return self.train if name == "train" else self.validation

    def normalize(self, joints: np.ndarray, low: float = 0.0, high: float = 1.0) -> np.ndarray:
        """Map joints per joint from [joint_min, joint_max] to [low, high] (float32).

        A joint that never moved (max == min) maps to ``low``.
        """
        span = self.joint_max - self.joint_min
        scale = np.where(span > 0, span, 1.0)
        out = (np.asarray(joints, dtype=np.float64) - self.joint_min) / scale
        return (low + (high - low) * out).astype(np.float32)

    def denormalize(self, values: np.ndarray, low: float = 0.0, high: float = 1.0) -> np.ndarray:
        """Inverse of :meth:`normalize` (float32)."""
        span = self.joint_max - self.joint_min
        unit = (np.asarray(values, dtype=np.float64) - low) / (high - low)
        return (self.joint_min + unit * span).astype(np.float32)

    def stack(
        self, split: str = "train", pad: str = "last"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stack a split's episodes into arrays padded to the longest one.

        Parameters
        ----------
        split : {"train", "validation"}
        pad : {"last", "zero"}
            Pad by repeating the last frame (as EIPL's SARNN training does) or with zeros.

        Returns
        -------
        images : numpy.ndarray
            uint8 (N, T, H, W, 3).
        joints : numpy.ndarray
            float32 (N, T, D).
        lengths : numpy.ndarray
            int64 (N,): the true length of each episode.
        """
        episodes = self.split(split)
        if pad not in ("last", "zero"):
            raise ValueError(f"pad must be 'last' or 'zero', got {pad!r}")
        if not episodes:
            raise ValueError(f"the {split} split is empty")
        length = max(len(e) for e in episodes)
        first = episodes[0]
        images = np.zeros((len(episodes), length, *first.images.shape[1:]), dtype=np.uint8)
        joints = np.zeros((len(episodes), length, first.joints.shape[1]), dtype=np.float32)
        for i, e in enumerate(episodes):
            n = len(e)
            images[i, :n] = e.images
            joints[i, :n] = e.joints
            if pad == "last":
                images[i, n:] = e.images[-1]
                joints[i, n:] = e.joints[-1]
        lengths = np.array([len(e) for e in episodes], dtype=np.int64)
        return images, joints, lengths

    def summary(self) -> dict[str, Any]:
        """JSON-ready counts and statistics."""
        return {
            "dataset_ids": self.dataset_ids,
            "env_ids": self.env_ids,
            "env_kwargs": self.env_kwargs,
            "period_s": self.period,
            "train_episodes": len(self.train),
            "validation_episodes": len(self.validation),
            "train_frames": int(sum(len(e) for e in self.train)),
            "validation_frames": int(sum(len(e) for e in self.validation)),
            "joint_min": self.joint_min.tolist(),
            "joint_max": self.joint_max.tolist(),
        }


def check_dataset_matches_env(dataset: Any, env: Any) -> None:
    """Check that a dataset's observation and action spaces are those of ``env``.

    Raises
    ------
    DatasetError
        Naming the space that differs and both values.
    """
    from minari.serialization import serialize_space

    base = env.unwrapped
    for name, have, want in (
        ("observation", dataset.observation_space, env.observation_space),
        ("action", dataset.action_space, base.action_space),
    ):
        if serialize_space(have) != serialize_space(want):
            raise DatasetError(
                f"the {name} space of dataset {dataset.spec.dataset_id!r} ({have}) does not "
                f"match the env's ({want})"
            )


def _check_layout(dataset: Any, dataset_id: str, image_key: str, joint_key: str) -> None:
    from gymnasium import spaces

    space = dataset.observation_space
    if not isinstance(space, spaces.Dict):
        raise DatasetError(f"dataset {dataset_id!r} has no Dict observations ({space})")
    for key, ndim in ((image_key, 3), (joint_key, 1)):
        sub = space.spaces.get(key)
        if not isinstance(sub, spaces.Box) or len(sub.shape) != ndim:
            raise DatasetError(
                f"dataset {dataset_id!r} has no {key!r} observation of {ndim} dimension(s) "
                f"(observation keys: {sorted(space.spaces)}); collect it with "
                "env_kwargs={'obs_mode': 'pixels'}"
            )


def load_sequences(
    dataset_ids: str | Sequence[str],
    root: str | os.PathLike | None = None,
    *,
    validation_fraction: float = 0.2,
    seed: int = 0,
    image_key: str = "pixels",
    joint_key: str = "agent_pos",
    env: Any = None,
    max_episodes: int | None = None,
) -> TrainingData:
    """Load datasets as (image, joints) sequences split by episode.

    Parameters
    ----------
    dataset_ids : str or sequence of str
        One or several dataset ids under ``root``.
    root : path, optional
        The datasets directory (default ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).
    validation_fraction : float
        In [0, 1): the share of each dataset's episodes held out (rounded; at least one when
        the fraction is positive and the dataset has two episodes or more). Episodes are drawn
        at random with ``seed``, per dataset, so every dataset is represented in both splits.
    seed : int
        Seed of the split.
    image_key, joint_key : str
        Observation keys of the images and joints.
    env : gymnasium.Env, optional
        If given, every dataset's spaces must match this env's.
    max_episodes : int, optional
        Use only each dataset's first ``max_episodes`` episodes (in recorded order). The split
        is drawn over the whole dataset, then both sides are cut to those episodes: the
        training and the validation sets of a smaller count are subsets of a larger count's
        (a learning curve over the number of demonstrations); a small count may hold no
        validation episode.

    Returns
    -------
    TrainingData

    Raises
    ------
    DatasetError
        A dataset is missing, corrupt, not written by :mod:`dpl_aug_env.data`, empty, lacks the
        image or joint observations, or does not fit the others (period, shapes) or ``env``.
    ValueError
        Bad arguments.
    """
    ids = [dataset_ids] if isinstance(dataset_ids, str) else list(dataset_ids)
    _check_load_arguments(ids, validation_fraction, max_episodes)
    base = resolve_root(root)
    rng = np.random.default_rng(seed)
    train: list[EpisodeSequence] = []
    validation: list[EpisodeSequence] = []
    period: float | None = None
    shapes: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    env_ids: list[str] = []
    env_kwargs: list[dict[str, Any]] = []
    for dataset_id in ids:
        dataset = open_dataset(dataset_id, base)
        ours = package_metadata(dataset)
        env_ids.append(str(ours["env_id"]))
        env_kwargs.append(dict(ours.get("env_kwargs") or {}))
        if env is not None:
            check_dataset_matches_env(dataset, env)
        _check_layout(dataset, dataset_id, image_key, joint_key)
        this_period = float(ours["dataset_period"])
        if period is None:
            period = this_period
        elif not math.isclose(period, this_period, rel_tol=1e-9):
            raise DatasetError(
                f"dataset {dataset_id!r} has period {this_period} s, {ids[0]!r} has {period} s: "
                "datasets trained together must share one period"
            )
        space = dataset.observation_space.spaces
        this_shapes = (space[image_key].shape, space[joint_key].shape)
        if shapes is None:
            shapes = this_shapes
        elif this_shapes != shapes:
            raise DatasetError(
                f"dataset {dataset_id!r} has images {this_shapes[0]} and joints "
                f"{this_shapes[1]}, {ids[0]!r} has {shapes[0]} and {shapes[1]}"
            )
        part_train, part_validation = _split_dataset(
            dataset, dataset_id, rng, validation_fraction, max_episodes, image_key, joint_key
        )
        train += part_train
        validation += part_validation
    stacked = np.concatenate([e.joints for e in train])
    return TrainingData(
        train=train,
        validation=validation,
        joint_min=stacked.min(axis=0),
        joint_max=stacked.max(axis=0),
        period=float(period),
        dataset_ids=ids,
        env_ids=env_ids,
        env_kwargs=env_kwargs,
    )


def _check_load_arguments(ids: list[str], validation_fraction: Any, max_episodes: Any) -> None:
    """Refuse no or repeated dataset ids, a fraction outside [0, 1) or a count below 1."""
    if not ids:
        raise ValueError("give at least one dataset id")
    if len(set(ids)) != len(ids):
        raise ValueError(f"dataset ids repeat: {ids}")
    if not (
        isinstance(validation_fraction, int | float)
        and not isinstance(validation_fraction, bool)
        and 0 <= validation_fraction < 1
    ):
        raise ValueError(f"validation_fraction must be in [0, 1), got {validation_fraction!r}")
    if max_episodes is not None and (
        isinstance(max_episodes, bool) or not isinstance(max_episodes, int) or max_episodes < 1
    ):
        raise ValueError(f"max_episodes must be an int >= 1 or None, got {max_episodes!r}")


def _split_dataset(
    dataset: Any,
    dataset_id: str,
    rng: np.random.Generator,
    validation_fraction: float,
    max_episodes: int | None,
    image_key: str,
    joint_key: str,
) -> tuple[list[EpisodeSequence], list[EpisodeSequence]]:
    """Return one dataset's training and held-out sequences (see :func:`load_sequences`).

    Raises
    ------
    DatasetError
        If the dataset is empty, holds fewer than ``max_episodes`` episodes, or its first
        ``max_episodes`` are all held out.
    """
    if dataset.total_episodes == 0:
        raise DatasetError(f"dataset {dataset_id!r} holds no episodes")
    if max_episodes is not None and max_episodes > dataset.total_episodes:
        raise DatasetError(
            f"dataset {dataset_id!r} holds {dataset.total_episodes} episodes, fewer than "
            f"max_episodes={max_episodes}"
        )
    metas = episode_metadata(dataset)
    n = dataset.total_episodes
    n_validation = round(validation_fraction * n)
    if validation_fraction > 0 and n >= 2:
        n_validation = max(1, n_validation)
    n_validation = min(n_validation, n - 1)
    held_out = set(rng.permutation(n)[:n_validation].tolist())
    limit = n if max_episodes is None else max_episodes
    pairs = itertools.islice(zip(dataset.iterate_episodes(), metas, strict=True), limit)
    train: list[EpisodeSequence] = []
    validation: list[EpisodeSequence] = []
    for index, (episode, meta) in enumerate(pairs):
        sequence = EpisodeSequence(
            dataset_id=dataset_id,
            episode_id=index,
            seed=meta.get("seed"),
            images=np.asarray(episode.observations[image_key], dtype=np.uint8),
            joints=np.asarray(episode.observations[joint_key], dtype=np.float32),
            actions=np.asarray(episode.actions, dtype=np.float32),
            metadata=meta,
            labelled=_labelled_steps(episode, meta),
        )
        (validation if index in held_out else train).append(sequence)
    if not train:
        raise DatasetError(
            f"the first {limit} episodes of dataset {dataset_id!r} are all held out for "
            "validation: use more episodes or a smaller validation fraction"
        )
    return train, validation


def _labelled_steps(episode: Any, meta: dict[str, Any]) -> np.ndarray | None:
    """Mark the steps of a takeover episode from its hand-over on (None: any other episode)."""
    record = meta.get("policy_record")
    if not isinstance(record, dict) or record.get("switch_step") is None:
        return None
    policy_step = np.asarray(episode.infos["policy_step"])
    return policy_step[:-1] >= int(record["switch_step"])


def load_training_episodes(
    specs: list[str],
    root: str | None,
    val_fraction: float,
    seed: int,
    max_episodes: int | None = None,
) -> tuple[list[Any], list[Any] | None, dict[str, Any]]:
    """Read training data: Minari dataset ids (via :mod:`dpl_aug_env.data`) or ``.npz`` files.

    Parameters
    ----------
    specs : list of str
        Dataset ids (under ``root``) or paths ending in ``.npz``; not mixed.
    root : str, optional
        Minari datasets directory.
    val_fraction : float
        Share of episodes held out, per dataset, by episode.
    seed : int
        Seed of the split.
    max_episodes : int, optional
        Only each dataset's first episodes (see :func:`load_sequences`); not for ``.npz``.

    Returns
    -------
    train, validation : list of Episode
        ``validation`` is None for ``.npz`` input (:func:`train_sarnn` then splits).
    summary : dict
        What was read (for the checkpoint's metadata).
    """
    from dpl_aug_env.policies.train import Episode, load_npz_episodes

    npz = [s for s in specs if s.endswith(".npz")]
    if npz and len(npz) != len(specs):
        raise ValueError("give either Minari dataset ids or .npz files, not both")
    if npz:
        if max_episodes is not None:
            raise ValueError("max_episodes applies to Minari datasets, not .npz files")
        episodes = [ep for path in npz for ep in load_npz_episodes(path)]
        return episodes, None, {"files": npz, "episodes": len(episodes)}
    data = load_sequences(
        specs, root, validation_fraction=val_fraction, seed=seed, max_episodes=max_episodes
    )

    def convert(seq: Any) -> Episode:
        targets = getattr(seq, "actions", None)
        if targets is not None and len(targets) != len(seq.joints) - 1:
            targets = None
        return Episode(
            seq.images,
            seq.joints,
            targets,
            name=f"{seq.dataset_id}#{seq.episode_id}",
            joint_mask=seq.labelled,
        )

    return (
        [convert(s) for s in data.train],
        [convert(s) for s in data.validation],
        {**data.summary(), "root": root, "max_episodes": max_episodes},
    )


__all__ = [
    "EpisodeSequence",
    "TrainingData",
    "check_dataset_matches_env",
    "load_sequences",
    "load_training_episodes",
]
