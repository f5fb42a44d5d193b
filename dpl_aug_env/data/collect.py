"""Roll out a policy and write the episodes to a Minari dataset, resumably and in parallel.

:func:`collect` runs any policy (the scripted demonstrator, a SARNN checkpoint, an SB3 model: any
object with ``act(obs)`` or ``predict(obs)``) in ``GarmentPickPlace``, either through the env's own
10 Hz linear interpolation (demonstrations: no ``playback``) or through
:class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` (augmented data:
``playback=Playback(2.0, "mpc", preview=5)``), and appends each finished episode to a Minari
dataset.

What one dataset step holds (T steps, T + 1 observations per episode; period ``dataset_period``):

========================  ==================================================================
``observations``          the env's observation dict on the dataset grid: ``pixels`` uint8
                          (T+1, H, W, 3), stored raw (no JPEG), and ``agent_pos`` float32
                          (T+1, 9) = 8 measured arm joints [rad] + gripper opening [m], both
                          at the same instant (see :mod:`dpl_aug_env.data.resample`)
``actions``               float32 (T, 9): the arm setpoint [rad] and gripper target [m] the
                          servo had at the end of the step (at 1x: the policy's clipped target)
``rewards``               the env's rewards summed over the step
``terminations`` /        True on the last step only: success, or truncation (time limit or
``truncations``           ``max_steps``)
``infos``                 per observation (T+1,): the env's scalar infos (``is_success``,
                          ``task_time`` [s], reward terms, ...) and ``policy_step`` (policy
                          steps before the frame); per policy step (S,): ``waypoints``, the
                          policy's raw actions; with the wrapper, per control tick (n,):
                          ``ticks`` (its dense log: ``time``, ``position``, ``velocity``,
                          setpoints, ``gripper_opening``, ``gripper_target``, ``qp_sent``,
                          ``fallback``) and ``tick_index`` (T+1,), ticks before each frame
========================  ==================================================================

Seeds: attempt ``k`` resets the env and the policy with ``first_seed + k``. With
``keep="success"`` the collection runs attempts in order until ``episodes`` of them succeeded
(at most ``max_attempts``); failed attempts are recorded in the ledger but not in the dataset.

Parallel runs (``workers > 1``, a process pool, or ``backend="ray"``) run the same attempts with
the same seeds and append them in attempt order, so the dataset is the one ``workers=1`` writes.
Policies run with one torch thread in every mode, so results do not depend on the worker count.

The pieces: :mod:`.config` (the settings, env and policy of a collection), :mod:`.episode` (one
attempt through the episode runner, resampled), :mod:`.workers` (where attempts run), and this
module (the orchestration: resume, scheduling, the ledger).
"""

from __future__ import annotations

import math
import os
import shlex
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import dpl_aug_env
from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.data.config import (
    KEEP_MODES,
    CollectionConfig,
    PolicySpec,
    build_policy,
    make_env,
)
from dpl_aug_env.data.episode import run_attempt
from dpl_aug_env.data.resample import observations_per_dataset_period
from dpl_aug_env.data.store import (
    DatasetError,
    DatasetWriter,
    EpisodeRecord,
    check_dataset_id,
    resolve_root,
)
from dpl_aug_env.data.workers import BACKENDS, make_backend
from dpl_aug_env.playback import Playback
from dpl_aug_env.validation import check_positive_int


@dataclass
class CollectionResult:
    """What :func:`collect` did.

    Attributes
    ----------
    dataset_id : str
    root : str
        The datasets directory (use it as ``MINARI_DATASETS_PATH``).
    episodes : int
        Episodes in the dataset now.
    requested : int
        Episodes asked for.
    added : int
        Episodes this run appended.
    resumed_from : int
        Episodes that were in the dataset when this run started.
    attempts : int
        Attempts resolved in total (all runs).
    successes : int
        Successful attempts among them.
    complete : bool
        Whether the dataset holds the episodes requested (False if ``max_attempts`` ran out).
    elapsed_s : float
        Wall-clock time of this run [s].
    dataset_steps : int
        Dataset steps over all episodes.
    workers : int
    backend : str
    episode_wall_s : list of float
        Wall-clock time of each attempt this run rolled out [s].
    """

    dataset_id: str
    root: str
    episodes: int
    requested: int
    added: int
    resumed_from: int
    attempts: int
    successes: int
    complete: bool
    elapsed_s: float
    dataset_steps: int
    workers: int
    backend: str
    episode_wall_s: list[float] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        """Successful attempts over attempts (NaN before any attempt)."""
        return self.successes / self.attempts if self.attempts else float("nan")

    def to_json(self) -> dict[str, Any]:
        """JSON object: ``dataset_id``, ``root``, ``episodes``, ``attempts``, ..."""
        rate = self.success_rate
        return {
            "dataset_id": self.dataset_id,
            "root": self.root,
            "episodes": self.episodes,
            "requested": self.requested,
            "added": self.added,
            "resumed_from": self.resumed_from,
            "attempts": self.attempts,
            "successes": self.successes,
            "success_rate": None if math.isnan(rate) else rate,
            "complete": self.complete,
            "dataset_steps": self.dataset_steps,
            "elapsed_s": self.elapsed_s,
            "workers": self.workers,
            "backend": self.backend,
        }


@dataclass(frozen=True)
class CollectionRun:
    """How a collection runs: what it does not record among the dataset's settings.

    Attributes
    ----------
    episodes : int
        Episodes wanted in the dataset (>= 1).
    max_attempts : int, optional
        Cap on attempts over all runs; default ``episodes`` with ``keep="all"`` and
        ``3 * episodes`` with ``keep="success"``.
    workers : int
        Parallel rollouts (1: in this process).
    backend : {"process", "ray"}
        ``process``: a pool of spawned processes (when ``workers > 1``); ``ray``: one Ray task
        per episode (a local Ray instance is started if none is connected).
    overwrite : bool
        Replace whatever dataset is at the path.
    progress : bool
        Show a progress bar (episodes, success rate, time left).
    command : str, optional
        Command line recorded in the dataset metadata (default: ``sys.argv``).
    description : str, optional
        Minari description of the dataset.
    """

    episodes: int = 20
    max_attempts: int | None = None
    workers: int = 1
    backend: str = "process"
    overwrite: bool = False
    progress: bool = True
    command: str | None = None
    description: str | None = None

    def checked(self, keep: str) -> CollectionRun:
        """Return the run with ``max_attempts`` resolved for ``keep``.

        Raises
        ------
        ValueError
            A count below 1 or an unknown backend (the message lists the known ones).
        """
        check_positive_int(self.episodes, "episodes")
        check_positive_int(self.workers, "workers")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        attempts = self.max_attempts
        if attempts is None:
            attempts = self.episodes if keep == "all" else 3 * self.episodes
        check_positive_int(attempts, "max_attempts")
        return replace(self, max_attempts=attempts)

    @property
    def backend_used(self) -> str:
        """The backend the attempts run on: ``serial`` for one worker in this process."""
        return self.backend if (self.workers > 1 or self.backend == "ray") else "serial"


def collect(
    policy: PolicySpec,
    dataset_id: str,
    *,
    root: str | os.PathLike | None = None,
    episodes: int = 20,
    first_seed: int = 0,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    playback: Playback | None = None,
    dataset_period: float = 0.1,
    keep: str = "success",
    max_attempts: int | None = None,
    max_steps: int | None = None,
    governor: Mapping[str, Any] | None = None,
    workers: int = 1,
    backend: str = "process",
    overwrite: bool = False,
    progress: bool = True,
    command: str | None = None,
    description: str | None = None,
) -> CollectionResult:
    """Collect ``episodes`` episodes of ``policy`` into the Minari dataset ``dataset_id``.

    The keyword form of :func:`run_collection`: the dataset's settings go into a
    :class:`~dpl_aug_env.data.config.CollectionConfig`, the run's into a
    :class:`CollectionRun`. A dataset already at ``root/dataset_id`` that this function wrote
    with the same settings is resumed (or extended, if ``episodes`` grew); anything else there
    is an error unless ``overwrite``. See the module notes for what an episode holds.

    Parameters
    ----------
    policy : str, path or callable
        ``"expert"``/``"expert-clean"``, a SARNN checkpoint, or ``factory(env, seed)``.
    dataset_id : str
        ``(namespace/)name-vN``.
    root : path, optional
        Datasets directory (default ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).
    first_seed : int
        Seed of the first attempt; attempt k uses ``first_seed + k``.
    env_id, env_kwargs
        The env (``env_kwargs`` over ``{"obs_mode": "pixels"}``; JSON-ready).
    playback : Playback, optional
        Speed, smoother, preview and smoother options of
        :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`; None runs the bare env (1x).
    dataset_period : float
        Period of the dataset [s] (default 0.1 s: 10 Hz).
    keep : {"success", "all"}
        Keep only successful episodes (the default: failed ones hurt training), or all.
    max_steps : int, optional
        Cap on policy steps per episode.
    governor : mapping, optional
        A speed per step instead of ``playback.speed``
        (:class:`~dpl_aug_env.wrappers.SpeedGovernor` settings: ``max_speed``,
        ``velocity_fraction``, ...); needs a playback. Each frame's ``speed`` info is the
        speed of the step it fell in.
    episodes, max_attempts, workers, backend, overwrite, progress, command, description
        See :class:`CollectionRun`.

    Returns
    -------
    CollectionResult

    Raises
    ------
    ValueError
        Bad settings, policies or checkpoints (checked before anything is written; the policy
        is built once up front), and :class:`~dpl_aug_env.data.store.DatasetError` for dataset
        problems. Exceptions of the policy or env during a rollout propagate; finished episodes
        stay in the dataset and a rerun resumes.
    """
    started = time.perf_counter()
    config = CollectionConfig(
        policy=policy,
        env_id=env_id,
        env_kwargs=dict(env_kwargs or {}),
        speed=1.0 if playback is None else playback.speed,
        smoother=None if playback is None else playback.smoother,
        smoother_options={} if playback is None else dict(playback.options),
        preview=1 if playback is None else playback.preview,
        dataset_period=dataset_period,
        keep=keep,
        first_seed=first_seed,
        max_steps=max_steps,
        governor=None if governor is None else dict(governor),
    )
    run = CollectionRun(
        episodes, max_attempts, workers, backend, overwrite, progress, command, description
    )
    return run_collection(config, dataset_id, root=root, run=run, started=started)


def run_collection(
    config: CollectionConfig,
    dataset_id: str,
    *,
    root: str | os.PathLike | None = None,
    run: CollectionRun | None = None,
    started: float | None = None,
) -> CollectionResult:
    """Collect the episodes ``run`` asks for with the settings ``config`` into ``dataset_id``.

    Parameters
    ----------
    config : CollectionConfig
        The dataset's settings (compared on resume).
    dataset_id : str
        ``(namespace/)name-vN``.
    root : path, optional
        Datasets directory (default ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).
    run : CollectionRun, optional
        How the collection runs (default :class:`CollectionRun`).
    started : float, optional
        ``time.perf_counter()`` when the call began (for ``elapsed_s``; default: now).

    Returns
    -------
    CollectionResult

    Raises
    ------
    ValueError
        As :func:`collect`.
    """
    caller = 2 if started is None else 3  # the warning names the caller of collect
    started = time.perf_counter() if started is None else started
    run = (run or CollectionRun()).checked(config.keep)
    check_dataset_id(dataset_id)
    root_path = resolve_root(root)
    env = make_env(config)
    try:
        # Build the policy once before anything is written: a bad checkpoint or factory fails
        # here, not after the dataset was created.
        build_policy(config.policy, env, config.first_seed)
        writer = _open_writer(config, run, env, root_path, dataset_id)
        runner = make_backend(config, run.workers, run.backend, env)
        walls: list[float] = []
        try:
            _schedule(
                writer, runner, config, run.episodes, run.max_attempts, run.workers,
                run.progress, walls,
            )  # fmt: skip
        finally:
            runner.close()
        result = _finish(writer, run, dataset_id, root_path, started, walls)
        if not result.complete:
            warnings.warn(
                f"{dataset_id}: {result.episodes} of {run.episodes} episodes after "
                f"{result.attempts} attempts (max_attempts={run.max_attempts})",
                stacklevel=caller,
            )
        return result
    finally:
        env.close()


def _dataset_metadata(config: CollectionConfig, env: Any) -> dict[str, Any]:
    """Return the dataset's metadata: the package, the env, its periods and the recording."""
    base = env.unwrapped
    frames = observations_per_dataset_period(
        config.dataset_period,
        base.config.policy_period,
        config.speed,
        base.config.control_period,
    )
    if config.governor is not None:
        frames = None  # the speed varies: the frames are the captures
    return {
        "package_version": dpl_aug_env.__version__,
        "env_id": config.env_id,
        "env_kwargs": config.env_kwargs,
        "dataset_period": config.dataset_period,
        "frames_per_dataset_period": frames,
        "recording": "steps" if frames is not None else "captures",
        "policy_period": base.config.policy_period,
        "control_period": base.config.control_period,
        "requirements": _requirements(),
        **({} if config.governor is None else {"governor": dict(config.governor)}),
    }


def _open_writer(
    config: CollectionConfig, run: CollectionRun, env: Any, root: Path, dataset_id: str
) -> DatasetWriter:
    """Create or resume the dataset and open this run's entry in its ledger."""
    from dpl_aug_env.rollout import env_task_fingerprint

    writer = DatasetWriter(
        root,
        dataset_id,
        fingerprint={
            **config.fingerprint(),
            "task_fingerprint": env_task_fingerprint(env, config.first_seed),
        },
        metadata=_dataset_metadata(config, env),
        env=env,
        observation_space=env.observation_space,
        action_space=env.unwrapped.action_space,
        overwrite=run.overwrite,
        description=run.description or _description(config),
        algorithm_name=_algorithm_name(config),
    )
    writer.open(
        {
            "command": run.command if run.command is not None else shlex.join(sys.argv),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "episodes_requested": run.episodes,
            "workers": run.workers,
            "backend": run.backend_used,
        }
    )
    return writer


def _finish(
    writer: DatasetWriter,
    run: CollectionRun,
    dataset_id: str,
    root: Path,
    started: float,
    walls: list[float],
) -> CollectionResult:
    """Close the run's ledger entry; return what the run did."""
    successes = sum(1 for a in writer.attempts if a.get("success"))
    result = CollectionResult(
        dataset_id=dataset_id,
        root=str(root),
        episodes=writer.kept,
        requested=run.episodes,
        added=writer.kept - writer.resumed_episodes,
        resumed_from=writer.resumed_episodes,
        attempts=writer.resolved,
        successes=successes,
        complete=writer.kept >= run.episodes,
        elapsed_s=time.perf_counter() - started,
        dataset_steps=int(writer.dataset.total_steps),
        workers=run.workers,
        backend=run.backend_used,
        episode_wall_s=walls,
    )
    writer.finish(
        {
            "episodes": result.episodes,
            "attempts": result.attempts,
            "successes": result.successes,
            "dataset_steps": result.dataset_steps,
        }
    )
    return result


def _schedule(
    writer: DatasetWriter,
    runner: Any,
    config: CollectionConfig,
    target: int,
    max_attempts: int,
    workers: int,
    progress: bool,
    walls: list[float],
) -> None:
    """Run attempts and resolve them in order until ``target`` episodes are kept.

    At most ``workers`` attempts run at once, and never more than the episodes still missing
    (counting running attempts as successes), so a parallel run rolls out exactly the attempts a
    serial one does.
    """
    from tqdm import tqdm

    ready = writer.staged_records()
    submitted = writer.resolved
    bar = tqdm(
        total=target,
        initial=min(writer.kept, target),
        desc=f"collect {writer.dataset_id}",
        unit="ep",
        disable=not progress,
        dynamic_ncols=True,
    )

    def keepable(record: EpisodeRecord) -> bool:
        return record.dataset_steps >= 1 and (config.keep == "all" or record.success)

    def postfix() -> None:
        tried = writer.resolved
        won = sum(1 for a in writer.attempts if a.get("success"))
        bar.set_postfix_str(f"success {won}/{tried}" if tried else "")

    try:
        postfix()
        while writer.kept < target:
            while writer.resolved in ready and writer.kept < target:
                record = ready.pop(writer.resolved)
                entry = writer.resolve(record, keepable(record))
                if entry["kept"]:
                    bar.update(1)
                postfix()
            if writer.kept >= target:
                break
            # Optimistic count: every running attempt is taken to succeed.
            submitted = max(submitted, writer.resolved)
            expected = writer.kept + len(runner)
            expected += sum(1 for a, r in ready.items() if a < submitted and keepable(r))
            while len(runner) < workers and expected < target and submitted < max_attempts:
                attempt = submitted
                submitted += 1
                if attempt in ready:  # staged by an earlier run
                    expected += keepable(ready[attempt])
                    continue
                runner.submit(attempt)
                expected += 1
            if not len(runner):
                if writer.resolved in ready:
                    continue
                break
            try:
                record = runner.next_result()
            except KeyboardInterrupt:
                raise
            except BaseException:
                for finished in runner.drain():
                    if finished.attempt >= writer.resolved:
                        writer.stage(finished)
                raise
            walls.append(record.wall_time_s)
            if record.attempt != writer.resolved:
                writer.stage(record)
            ready[record.attempt] = record
    finally:
        bar.close()


def _requirements() -> list[str]:
    from importlib import metadata

    out = []
    for name in ("dpl-aug-env", "mujoco", "gymnasium", "minari"):
        try:
            out.append(f"{name}=={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            continue
    return out


def _algorithm_name(config: CollectionConfig) -> str:
    identity = config.policy_id
    if isinstance(identity, str):
        name = identity
    else:
        name = identity.get("name") or Path(identity.get("checkpoint", "policy")).name
    if config.wrapped:
        return f"{name} at {config.speed:g}x, {config.smoother} smoothing"
    return f"{name} at 1x"


def _description(config: CollectionConfig) -> str:
    return (
        f"GarmentPickPlace episodes of {_algorithm_name(config)}, resampled to "
        f"{config.dataset_period:g} s (dpl_aug_env.data)"
    )


__all__ = [
    "BACKENDS",
    "KEEP_MODES",
    "CollectionConfig",
    "CollectionResult",
    "DatasetError",
    "collect",
    "make_env",
    "run_attempt",
]
