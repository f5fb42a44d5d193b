"""Downsampled demonstrations: every k-th frame of a dataset, at the same dataset period.

The simpler alternative to MPC augmentation for a natively fast policy (DemoSpeedup; the
same-lab result that trains on slow teaching and infers fast): keep every ``factor``-th frame of
each episode and store the result at the source's dataset period, so a policy trained on it
moves ``factor`` times as fast. Nothing is smoothed or re-simulated: the images jump and the
joint stream is the recorded one, sub-sampled. A fractional factor (1.5, the pace of a
continual-learning round at 1.5x) keeps the source frame nearest to every ``factor`` source
steps, so its steps cover 1 or 2 source steps in turn (:func:`kept_frames`).

What one downsampled step holds (the source steps between two kept frames; ``k = factor``):

* ``observations``: the kept source frames (``0, k, 2k, ...`` for a whole ``k``) and always
  the source's last frame (the last step then covers fewer than ``k`` source steps);
* ``actions``: the source action of the step's last source step (the setpoint at its end);
* ``rewards``: the sum over the covered source steps; ``terminations`` / ``truncations``: the
  source's, on the last step;
* ``infos``: the per-frame infos at the kept frames (the per-policy-step ``waypoints`` and the
  per-tick ``ticks`` logs are not carried over).

The dataset's metadata records the source, the factor and the resulting ``speed`` (the source's
times ``factor``); each episode keeps its seed and source episode id. Like a collection, a rerun
with the same arguments resumes where an interruption left it.
"""

from __future__ import annotations

import math
import numbers
import os
import shlex
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from dpl_aug_env.data.store import (
    DatasetError,
    DatasetWriter,
    EpisodeRecord,
    episode_metadata,
    open_dataset,
    package_metadata,
    resolve_root,
)
from dpl_aug_env.validation import check_positive_int

PER_STEP_INFOS = ("waypoints", "ticks")
"""Infos logged per policy step or per control tick, not per frame: not carried over."""


def check_factor(factor: Any) -> int | float:
    """Return a downsampling factor (a real number > 1), an int when it is a whole number.

    Raises
    ------
    ValueError
        If ``factor`` is not a finite real number > 1.
    """
    if (
        isinstance(factor, bool)
        or not isinstance(factor, numbers.Real)
        or not math.isfinite(factor)
        or not factor > 1
    ):
        raise ValueError(f"factor must be a real number > 1 (2: every 2nd frame), got {factor!r}")
    return int(factor) if float(factor).is_integer() else float(factor)


def kept_frames(steps: int, factor: float) -> np.ndarray:
    """Source frame indices a downsampled episode keeps: ``round(i k)`` for ``i = 0, 1, ...``.

    For a whole ``k`` these are ``0, k, 2k, ...``; for a fractional one the nearest source
    frame to each instant ``i k`` (halves rounded up: 1.5 keeps ``0, 2, 3, 5, 6, ...``), so the
    kept frames are ``k`` source steps apart on average. The source's last frame is always kept.

    Parameters
    ----------
    steps : int
        Source steps T (T + 1 frames), >= 1.
    factor : float
        Source steps per kept step, > 1 (or exactly 1: every frame).

    Returns
    -------
    numpy.ndarray
        Strictly increasing int indices in ``[0, T]``, first 0 and last T.
    """
    count = math.floor(steps / factor + 1e-9) + 1
    frames = np.unique(np.floor(np.arange(count) * factor + 0.5 + 1e-9).astype(np.int64))
    frames = frames[frames <= steps]
    if frames[-1] != steps:
        frames = np.append(frames, steps)
    return frames


def downsample_episode(episode: Any, factor: int) -> dict[str, Any]:
    """Return the arrays of one downsampled episode, from a Minari ``EpisodeData``-like object.

    Parameters
    ----------
    episode
        Has ``observations`` (dict of (T + 1, ...) arrays), ``actions`` (T, ...), ``rewards``,
        ``terminations``, ``truncations`` (T,) and ``infos`` (dict).
    factor : float
        Source steps per kept step (:func:`kept_frames`).

    Returns
    -------
    dict
        ``observations``, ``actions``, ``rewards``, ``terminations``, ``truncations``,
        ``infos`` and ``frames`` (the kept source frame indices).
    """
    actions = np.asarray(episode.actions)
    steps = len(actions)
    frames = kept_frames(steps, factor)
    ends = frames[1:]  # a downsampled step ends on these source frames
    rewards = np.add.reduceat(np.asarray(episode.rewards, dtype=np.float64), frames[:-1])
    terminations = np.zeros(len(ends), dtype=bool)
    truncations = np.zeros(len(ends), dtype=bool)
    terminations[-1] = bool(np.asarray(episode.terminations)[-1])
    truncations[-1] = bool(np.asarray(episode.truncations)[-1])
    infos = {
        key: np.asarray(value)[frames]
        for key, value in episode.infos.items()
        if key not in PER_STEP_INFOS and not isinstance(value, dict)
    }
    return {
        "observations": {key: np.asarray(v)[frames] for key, v in episode.observations.items()},
        "actions": actions[ends - 1],
        "rewards": rewards,
        "terminations": terminations,
        "truncations": truncations,
        "infos": infos,
        "frames": frames,
    }


@dataclass(frozen=True)
class DownsampleResult:
    """What :func:`downsample` wrote.

    Attributes
    ----------
    dataset_id, source_id : str
        The written dataset and its source.
    root : str
        The datasets directory it was written to.
    factor : int or float
        Source steps per kept step (every ``factor``-th frame for a whole number).
    episodes : int
        Episodes in the written dataset.
    resumed_from : int
        Episodes it held before this run.
    dataset_steps, source_steps : int
        Steps in the written dataset and in the source's episodes used.
    """

    dataset_id: str
    source_id: str
    root: str
    factor: int | float
    episodes: int
    resumed_from: int
    dataset_steps: int
    source_steps: int

    def to_json(self) -> dict[str, Any]:
        """Return the fields as a JSON-ready dict."""
        return dict(self.__dict__)


def default_downsampled_id(source_id: str, factor: float) -> str:
    """``dpl_aug_env/demos-v1`` downsampled by 2 is ``dpl_aug_env/demos-v1-every2-v0``.

    A fractional factor writes its point as ``p`` (1.5: ``-every1p5-v0``), since a Minari id
    has no dots.
    """
    return f"{source_id}-every{check_factor(factor):g}-v0".replace(".", "p")


def _downsampled_metadata(
    ours: dict[str, Any], source_id: str, factor: float, source_speed: float
) -> dict[str, Any]:
    """Return the written dataset's metadata: the source's, with the factor and the new pace."""
    return {
        **{k: v for k, v in ours.items() if k not in ("runs", "summary", "fingerprint")},
        "downsampled_from": source_id,
        "downsample_factor": factor,
        "speed": source_speed * factor,
        "frames_per_dataset_period": None,
        "recording": f"every {factor:g}-th frame of {source_id}",
    }


def _downsampled_record(
    episode: Any,
    meta: dict[str, Any],
    index: int,
    factor: float,
    period: float,
    source_speed: float,
) -> EpisodeRecord:
    """Return source episode ``index`` downsampled by ``factor`` (dataset period ``period`` [s])."""
    arrays = downsample_episode(episode, factor)
    return EpisodeRecord(
        attempt=index,
        seed=int(meta.get("seed", index)),
        success=bool(meta.get("success", True)),
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        terminations=arrays["terminations"],
        truncations=arrays["truncations"],
        infos=arrays["infos"],
        metadata={
            "attempt": index,
            "seed": meta.get("seed"),
            "success": meta.get("success"),
            # The recorded motion at its new pace: it ends after its last step.
            "task_time_s": len(arrays["actions"]) * period,
            "source_task_time_s": meta.get("task_time_s"),
            "source_episode_id": index,
            "downsample_factor": factor,
            "speed": float(meta.get("speed", source_speed)) * factor,
            "dataset_steps": len(arrays["actions"]),
            "source_dataset_steps": len(episode.actions),
        },
    )


def _run_entry(command: str | None, count: int) -> dict[str, Any]:
    """Return this run's entry in the written dataset's ledger."""
    return {
        "command": command if command is not None else shlex.join(sys.argv),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "episodes_requested": count,
    }


def _write_episodes(
    writer: DatasetWriter,
    source: Any,
    metas: list[dict[str, Any]],
    count: int,
    factor: float,
    period: float,
    source_speed: float,
) -> int:
    """Append the source's first ``count`` episodes not written yet; return their source steps."""
    source_steps = 0
    for index, (episode, meta) in enumerate(zip(source.iterate_episodes(), metas, strict=True)):
        if index >= count:
            break
        source_steps += len(episode.actions)
        if index < writer.resolved:
            continue
        record = _downsampled_record(episode, meta, index, factor, period, source_speed)
        writer.resolve(record, keep=True)
    return source_steps


def downsample(
    source_id: str,
    factor: float,
    root: str | os.PathLike | None = None,
    *,
    out_root: str | os.PathLike | None = None,
    dataset_id: str | None = None,
    max_episodes: int | None = None,
    overwrite: bool = False,
    command: str | None = None,
) -> DownsampleResult:
    """Write every ``factor``-th frame of each episode of ``source_id`` as a new dataset.

    Parameters
    ----------
    source_id : str
        A dataset written by :mod:`dpl_aug_env.data` under ``root``.
    factor : float
        > 1: keep every ``factor``-th frame (the policy trained on it runs ``factor`` x faster);
        a fractional factor keeps the nearest frame to every ``factor`` source steps
        (:func:`kept_frames`).
    root : path, optional
        The datasets directory of the source (and of the written dataset, by default).
    out_root : path, optional
        Where to write the downsampled dataset instead.
    dataset_id : str, optional
        The written dataset (default :func:`default_downsampled_id`).
    max_episodes : int, optional
        Only the source's first ``max_episodes`` episodes.
    overwrite : bool
        Delete an existing dataset of that id first (otherwise a rerun resumes it).
    command : str, optional
        Recorded in the metadata (default: this process's command line).

    Returns
    -------
    DownsampleResult

    Raises
    ------
    ValueError
        For a bad factor or episode count.
    DatasetError
        For a missing or foreign source, or an existing dataset written with other settings.
    """
    factor = check_factor(factor)
    if max_episodes is not None:
        check_positive_int(max_episodes, "max_episodes")
    import gymnasium as gym

    import dpl_aug_env  # noqa: F401  (registers the envs)

    root_path = resolve_root(root)
    out_path = root_path if out_root is None else resolve_root(out_root)
    source = open_dataset(source_id, root_path)
    ours = package_metadata(source)
    dataset_id = dataset_id or default_downsampled_id(source_id, factor)
    if dataset_id == source_id and out_path == root_path:
        raise ValueError("dataset_id must differ from source_id")
    metas = episode_metadata(source)
    count = len(metas) if max_episodes is None else max_episodes
    if count > len(metas):
        raise DatasetError(
            f"dataset {source_id!r} holds {len(metas)} episodes, fewer than "
            f"max_episodes={max_episodes}"
        )
    source_speed = float(ours.get("collection", {}).get("speed", 1.0))
    period = float(ours["dataset_period"])
    metadata = _downsampled_metadata(ours, source_id, factor, source_speed)
    env = gym.make(str(ours["env_id"]), **dict(ours.get("env_kwargs") or {}))
    try:
        writer = DatasetWriter(
            out_path,
            dataset_id,
            fingerprint={
                "downsampled_from": source_id,
                "source_fingerprint": ours.get("fingerprint"),
                "factor": factor,
            },
            metadata=metadata,
            env=env,
            observation_space=source.observation_space,
            action_space=source.action_space,
            overwrite=overwrite,
            description=f"{source_id}, every {factor:g}-th frame at the same dataset period",
            algorithm_name=f"downsampled x{factor:g}",
        )
        writer.open(_run_entry(command, count))
        resumed = writer.kept
        source_steps = _write_episodes(writer, source, metas, count, factor, period, source_speed)
        result = DownsampleResult(
            dataset_id=dataset_id,
            source_id=source_id,
            root=str(out_path),
            factor=factor,
            episodes=writer.kept,
            resumed_from=resumed,
            dataset_steps=int(writer.dataset.total_steps),
            source_steps=source_steps,
        )
        writer.finish({"episodes": result.episodes, "dataset_steps": result.dataset_steps})
    finally:
        env.close()
    return result
