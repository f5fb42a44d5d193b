"""Roll out a policy and write the episodes to a Minari dataset, resumably and in parallel.

:func:`collect` runs any policy (the scripted demonstrator, a SARNN checkpoint, an SB3 model: any
object with ``act(obs)`` or ``predict(obs)``) in ``GarmentPickPlace``, either through the env's own
10 Hz linear interpolation (demonstrations, ``speed=1`` and no smoother) or through
:class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` (augmented data: ``speed=2,
smoother="mpc"``), and appends each finished episode to a Minari dataset.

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
"""

from __future__ import annotations

import atexit
import concurrent.futures
import hashlib
import inspect
import json
import math
import multiprocessing
import numbers
import os
import shlex
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env.data.resample import frames_per_dataset_period, grid_indices
from dpl_aug_env.data.store import (
    DatasetError,
    DatasetWriter,
    EpisodeRecord,
    check_dataset_id,
    resolve_root,
)
from dpl_aug_env.robot import N_ARM_JOINTS

ENV_ID = "dpl_aug_env/GarmentPickPlace-v0"
KEEP_MODES = ("success", "all")
BACKENDS = ("process", "ray")
DEFAULT_ENV_KWARGS: dict[str, Any] = {"obs_mode": "pixels"}
ENV_SMOOTHER = "env-linear"
"""Name recorded as the smoother of episodes driven by the env's own linear interpolation."""

PolicySpec = str | os.PathLike | Callable[[gym.Env, int], Any]
"""A policy name of :data:`dpl_aug_env.evaluation.POLICIES`, a SARNN checkpoint path, or a
factory ``factory(env, seed) -> policy`` (picklable for ``workers > 1``)."""


# ---------------------------------------------------------------------------------- config
def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _json_ready(value: Any, what: str) -> Any:
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{what} must be JSON-ready (str, numbers, lists, dicts): {error}"
        ) from None


def policy_identity(policy: PolicySpec) -> Any:
    """Return what identifies a policy in a dataset's fingerprint.

    A name is itself; a checkpoint is its absolute path and SHA-256; a factory is its
    ``fingerprint`` attribute if it has one, else its qualified name (so a rerun resumes).
    """
    if isinstance(policy, str | os.PathLike):
        text = os.fspath(policy)
        from dpl_aug_env.evaluation import POLICIES

        if text in POLICIES:
            if text == "sarnn":  # the packaged checkpoint: identified by its contents
                from dpl_aug_env.policies.checkpoint import default_checkpoint_path

                packaged = default_checkpoint_path()
                if packaged.is_file():
                    digest = hashlib.sha256(packaged.read_bytes()).hexdigest()
                    return {"name": text, "checkpoint": str(packaged), "sha256": digest}
            return text
        path = Path(text).expanduser()
        if not path.is_file():
            raise ValueError(
                f"unknown policy {text!r}: use one of {', '.join(POLICIES)} or the path of a "
                "SARNN checkpoint file"
            )
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        return {"checkpoint": str(path.resolve()), "sha256": digest}
    if callable(policy):
        custom = getattr(policy, "fingerprint", None)
        if custom is not None:
            return _json_ready(custom, "a policy factory's fingerprint")
        target = policy if inspect.isfunction(policy) or inspect.isclass(policy) else type(policy)
        return f"{target.__module__}:{target.__qualname__}"
    raise ValueError(
        f"policy must be a name, a checkpoint path or a factory(env, seed), got {policy!r}"
    )


@dataclass(frozen=True)
class CollectionConfig:
    """The settings that define a dataset: a rerun with equal settings resumes it.

    Attributes
    ----------
    policy : str, path or callable
        See :data:`PolicySpec`.
    env_id : str
        Gymnasium id of the env.
    env_kwargs : dict
        ``gym.make`` keyword arguments (JSON-ready), over :data:`DEFAULT_ENV_KWARGS`.
    speed : float
        Speed multiplier s; ``1`` with ``smoother=None`` uses the env's own interpolation.
    smoother : str, optional
        Smoother name for :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` (``"mpc"``,
        ``"linear"``, ...); required when ``speed != 1``.
    smoother_options : dict
        Passed to the wrapper (e.g. ``{"solver": "daqp"}``); JSON-ready.
    preview : int
        Waypoints per action; ``> 1`` needs a policy with ``reference(obs, horizon)`` (the next
        waypoints, without advancing) and ``act(obs)`` (which advances and gives the first).
    dataset_period : float
        Period of the dataset [s].
    keep : {"success", "all"}
        Which episodes go into the dataset.
    first_seed : int
        Seed of attempt 0.
    max_steps : int, optional
        Cap on policy steps per episode (below the env's time limit); default: the limit.
    """

    policy: Any
    env_id: str = ENV_ID
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    speed: float = 1.0
    smoother: str | None = None
    smoother_options: Mapping[str, Any] = field(default_factory=dict)
    preview: int = 1
    dataset_period: float = 0.1
    keep: str = "success"
    first_seed: int = 0
    max_steps: int | None = None
    policy_id: Any = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "policy_id", policy_identity(self.policy))
        if not isinstance(self.env_id, str):
            raise ValueError(f"env_id must be a str, got {self.env_id!r}")
        kwargs = {**DEFAULT_ENV_KWARGS, **_json_ready(dict(self.env_kwargs), "env_kwargs")}
        object.__setattr__(self, "env_kwargs", kwargs)
        options = _json_ready(dict(self.smoother_options), "smoother_options")
        object.__setattr__(self, "smoother_options", options)
        if not (_is_real(self.speed) and math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive number, got {self.speed!r}")
        object.__setattr__(self, "speed", float(self.speed))
        if self.smoother is None:
            if self.speed != 1.0:
                raise ValueError(
                    f"speed {self.speed} needs a smoother (e.g. 'mpc', or 'linear' for the "
                    "paper's baseline): the env alone plays waypoints at speed 1"
                )
            if options or self.preview != 1:
                raise ValueError("smoother_options and preview need a smoother")
        elif not isinstance(self.smoother, str):
            raise ValueError(f"smoother must be a name (str), got {self.smoother!r}")
        if isinstance(self.preview, bool) or not isinstance(self.preview, int) or self.preview < 1:
            raise ValueError(f"preview must be an int >= 1, got {self.preview!r}")
        if not (_is_real(self.dataset_period) and self.dataset_period > 0):
            raise ValueError(f"dataset_period must be a positive number, got {self.dataset_period}")
        object.__setattr__(self, "dataset_period", float(self.dataset_period))
        if self.keep not in KEEP_MODES:
            raise ValueError(f"keep must be one of {KEEP_MODES}, got {self.keep!r}")
        if isinstance(self.first_seed, bool) or not isinstance(self.first_seed, int):
            raise ValueError(f"first_seed must be an int, got {self.first_seed!r}")
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool)
            or not isinstance(self.max_steps, int)
            or self.max_steps < 1
        ):
            raise ValueError(f"max_steps must be an int >= 1 or None, got {self.max_steps!r}")

    @property
    def wrapped(self) -> bool:
        """Whether episodes run through :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`."""
        return self.smoother is not None

    def fingerprint(self) -> dict[str, Any]:
        """JSON-ready settings compared on resume (the episode count is not among them)."""
        return {
            "policy": self.policy_id,
            "env_id": self.env_id,
            "env_kwargs": dict(self.env_kwargs),
            "speed": self.speed,
            "smoother": self.smoother or ENV_SMOOTHER,
            "smoother_options": dict(self.smoother_options),
            "preview": self.preview,
            "dataset_period": self.dataset_period,
            "keep": self.keep,
            "first_seed": self.first_seed,
            "max_steps": self.max_steps,
        }

    def env_key(self) -> str:
        """Key of the env this configuration runs in (for the per-process env cache)."""
        return json.dumps(
            [
                self.env_id,
                self.env_kwargs,
                self.speed,
                self.smoother,
                self.smoother_options,
                self.preview,
            ],
            sort_keys=True,
        )


def make_env(config: CollectionConfig) -> gym.Env:
    """Build the env of a collection: ``gym.make`` plus, if a smoother is set, the wrapper."""
    env = gym.make(config.env_id, **config.env_kwargs)
    if config.wrapped:
        from dpl_aug_env.wrappers import SpeedSmoothingWrapper

        try:
            env = SpeedSmoothingWrapper(
                env,
                speed=config.speed,
                smoother=config.smoother,
                preview=config.preview,
                **config.smoother_options,
            )
        except Exception:
            env.close()
            raise
    return env


# ---------------------------------------------------------------------------------- policy
def build_policy(spec: PolicySpec, env: gym.Env, seed: int) -> Any:
    """Instantiate the policy of one episode.

    Raises
    ------
    ValueError
        Unknown name, missing file, or an object with neither ``act`` nor ``predict``.
    """
    if isinstance(spec, str | os.PathLike):
        from dpl_aug_env.evaluation import POLICIES, make_policy

        text = os.fspath(spec)
        if text in POLICIES:
            return make_policy(text, env, seed=seed)
        policy = _load_checkpoint(Path(text), env)
    elif callable(spec):
        policy = spec(env, seed)
    else:
        raise ValueError(f"cannot build a policy from {spec!r}")
    if not (hasattr(policy, "act") or hasattr(policy, "predict")):
        raise ValueError(
            f"a policy needs act(obs) or predict(obs); {type(policy).__name__} has neither"
        )
    return policy


def _load_checkpoint(path: Path, env: gym.Env) -> Any:
    try:
        from dpl_aug_env.policies import SARNNPolicy
    except ImportError as error:
        raise ValueError(
            f"cannot load the checkpoint {path}: dpl_aug_env.policies.SARNNPolicy is not "
            f"available ({error})"
        ) from error
    return SARNNPolicy.load(path)


def _reset_policy(policy: Any, seed: int) -> None:
    reset = getattr(policy, "reset", None)
    if reset is None:
        return
    try:
        parameters = inspect.signature(reset).parameters
    except (TypeError, ValueError):
        parameters = {}
    if "seed" in parameters:
        reset(seed=seed)
    else:
        reset()


def _accepts(method: Any, name: str) -> bool:
    try:
        return name in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


def _actor(policy: Any, preview: int) -> Callable[[Any], np.ndarray]:
    """Return ``obs -> action`` for one episode: (9,) or, with ``preview > 1``, (P, 9) float32.

    With a preview the policy's ``reference(obs, P, advance=True)`` gives the next P waypoints and
    moves the policy on by one step (as :mod:`dpl_aug_env.table1` drives it); a ``reference``
    without ``advance`` is followed by ``act(obs)``, which advances and gives row 0.
    """
    if preview > 1:
        reference = getattr(policy, "reference", None)
        if reference is None:
            raise ValueError(f"preview={preview} needs a policy with reference(obs, horizon)")
        if _accepts(reference, "advance"):
            return lambda obs: np.asarray(reference(obs, preview, advance=True), np.float32)
        if not hasattr(policy, "act"):
            raise ValueError(f"preview={preview} needs reference(obs, horizon) and act(obs)")

        def chunk(obs: Any) -> np.ndarray:
            waypoints = np.array(reference(obs, preview), dtype=np.float32)
            waypoints[0] = policy.act(obs)
            return waypoints

        return chunk
    if hasattr(policy, "act"):
        return lambda obs: np.asarray(policy.act(obs), dtype=np.float32)
    return lambda obs: np.asarray(policy.predict(obs, deterministic=True)[0], dtype=np.float32)


class _OneTorchThread:
    """Run torch (if loaded) on one thread inside the block, then restore the thread count."""

    def __enter__(self) -> None:
        self._before = None
        torch = sys.modules.get("torch")
        if torch is not None:
            self._before = torch.get_num_threads()
            torch.set_num_threads(1)

    def __exit__(self, *exc: Any) -> None:
        torch = sys.modules.get("torch")
        if torch is not None and self._before is not None:
            torch.set_num_threads(self._before)


# ---------------------------------------------------------------------------------- episodes
def _scalar_keys(info: Mapping[str, Any]) -> list[str]:
    return sorted(
        k for k, v in info.items() if isinstance(v, bool | int | float | np.bool_ | np.number)
    )


def run_attempt(
    config: CollectionConfig, attempt: int, env: gym.Env | None = None
) -> EpisodeRecord:
    """Run one attempt and return it resampled to the dataset period.

    Parameters
    ----------
    config : CollectionConfig
    attempt : int
        Attempt index; the seed is ``config.first_seed + attempt``.
    env : gymnasium.Env, optional
        The env to use (built by :func:`make_env`); default: one cached per process.

    Returns
    -------
    EpisodeRecord
        With ``dataset_steps == 0`` if the episode was shorter than one dataset period.
    """
    if env is None:
        env = _cached_env(config)
    base = env.unwrapped
    seed = config.first_seed + attempt
    start = time.perf_counter()
    policy = build_policy(config.policy, env, seed)
    with _OneTorchThread():
        obs, info = env.reset(seed=seed)
        _reset_policy(policy, seed)
        act = _actor(policy, config.preview)
        keys = _scalar_keys(info)
        observations = [obs]
        infos = [{k: info[k] for k in keys}]
        setpoints = [_setpoint(base)]
        rewards: list[float] = []
        waypoints: list[np.ndarray] = []
        ticks: list[Mapping[str, np.ndarray]] = []
        tick_counts = [0]
        limit = config.max_steps or _time_limit(env)
        terminated = truncated = False
        while not (terminated or truncated) and len(rewards) < limit:
            action = act(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs)
            infos.append({k: info[k] for k in keys})
            setpoints.append(_setpoint(base))
            rewards.append(float(reward))
            waypoints.append(action)
            log = info.get("ticks")
            if log is not None:
                ticks.append(log)
                tick_counts.append(len(log["time"]))
    wall = time.perf_counter() - start
    record = _resample(
        config,
        base,
        attempt,
        seed,
        observations,
        infos,
        setpoints,
        rewards,
        waypoints,
        ticks,
        tick_counts,
        terminated,
        truncated,
        info,
    )
    record.metadata.update(_smoother_metadata(config, env, info))
    record.wall_time_s = wall
    return record


def _time_limit(env: gym.Env) -> int:
    limit = getattr(env, "max_episode_steps", None)
    if limit is None and env.spec is not None:
        limit = env.spec.max_episode_steps
    return int(limit) if limit else 400


def _setpoint(base: Any) -> np.ndarray:
    position, _ = base.setpoint
    return np.append(position, base.gripper_target).astype(np.float32)


def _resample(
    config: CollectionConfig,
    base: Any,
    attempt: int,
    seed: int,
    observations: list[dict[str, np.ndarray]],
    infos: list[dict[str, Any]],
    setpoints: list[np.ndarray],
    rewards: list[float],
    waypoints: list[np.ndarray],
    ticks: list[Mapping[str, np.ndarray]],
    tick_counts: list[int],
    terminated: bool,
    truncated: bool,
    last_info: Mapping[str, Any],
) -> EpisodeRecord:
    times = np.array([i["task_time"] for i in infos], dtype=np.float64)
    tolerance = 0.5 * base.config.control_period
    index = grid_indices(times, config.dataset_period, tolerance)
    steps = len(index) - 1
    success = bool(last_info.get("is_success", False))
    cumulative = np.concatenate([[0.0], np.cumsum(rewards)])
    obs_out = {k: np.stack([observations[i][k] for i in index]) for k in observations[0]}
    info_out: dict[str, Any] = {k: np.asarray([infos[i][k] for i in index]) for k in infos[0]}
    info_out["policy_step"] = index
    if waypoints:
        info_out["waypoints"] = np.stack(waypoints)
    if ticks:
        info_out["ticks"] = {k: np.concatenate([log[k] for log in ticks]) for k in ticks[0]}
        info_out["tick_index"] = np.cumsum(tick_counts)[index]
    terminations = np.zeros(steps, dtype=bool)
    truncations = np.zeros(steps, dtype=bool)
    if steps:
        terminations[-1] = terminated
        truncations[-1] = not terminated
    metadata = {
        "attempt": attempt,
        "seed": seed,
        "policy": config.policy_id,
        "speed": config.speed,
        "smoother": config.smoother or ENV_SMOOTHER,
        "preview": config.preview,
        "success": success,
        "terminated": bool(terminated),
        "truncated": bool(not terminated),
        "task_time_s": float(times[-1]),
        "policy_steps": len(rewards),
        "dataset_steps": steps,
        "dataset_period": config.dataset_period,
        "dropped_tail_s": float(times[-1] - times[index[-1]]),
    }
    joints = obs_out.get("agent_pos")
    task_time = float(times[-1]) if success else None
    if joints is not None:
        figures = _motion_metrics(joints[:, :N_ARM_JOINTS], config.dataset_period, task_time)
        if figures is not None:
            metadata["motion_metrics"] = figures
    if ticks:
        period = base.config.control_period
        figures = _motion_metrics(info_out["ticks"]["position"], period, task_time)
        if figures is not None:
            metadata["motion_metrics_dense"] = figures
    return EpisodeRecord(
        attempt=attempt,
        seed=seed,
        success=success,
        observations=obs_out,
        actions=np.stack([setpoints[i] for i in index[1:]]) if steps else np.zeros((0, 9)),
        rewards=cumulative[index[1:]] - cumulative[index[:-1]],
        terminations=terminations,
        truncations=truncations,
        infos=info_out,
        metadata=metadata,
    )


def _motion_metrics(
    position: np.ndarray, period: float, task_time: float | None
) -> dict[str, Any] | None:
    """:func:`dpl_aug_env.metrics.motion_metrics` as JSON, or None for too short a motion."""
    from dpl_aug_env.metrics import motion_metrics

    try:
        return motion_metrics(position, period, task_time_s=task_time).to_json()
    except ValueError:
        return None


def _smoother_metadata(
    config: CollectionConfig, env: gym.Env, last_info: Mapping[str, Any]
) -> dict[str, Any]:
    if not config.wrapped:
        return {}
    out: dict[str, Any] = {"smoother_options": dict(config.smoother_options)}
    smoother = getattr(env, "smoother", None)
    solver = getattr(smoother, "solver", None) or config.smoother_options.get("solver")
    if solver is not None:
        out["solver"] = str(solver)
    name = getattr(env, "smoother_name", None)
    if name is not None:
        out["smoother"] = str(name)
    stats = last_info.get("smoother_stats")
    if stats is None and hasattr(smoother, "stats_summary"):  # stopped by max_steps
        stats = smoother.stats_summary()
    if isinstance(stats, Mapping):
        out["smoother_stats"] = dict(stats)
    return out


# ---------------------------------------------------------------------------------- workers
_ENVS: dict[str, gym.Env] = {}


def _cached_env(config: CollectionConfig) -> gym.Env:
    key = config.env_key()
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = make_env(config)
    return env


@atexit.register
def _close_cached_envs() -> None:
    while _ENVS:
        _, env = _ENVS.popitem()
        env.close()


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def _task(config: CollectionConfig, attempt: int) -> EpisodeRecord:
    return run_attempt(config, attempt)


class _SerialBackend:
    """Runs attempts in this process, one at a time, when their result is asked for."""

    def __init__(self, config: CollectionConfig, env: gym.Env) -> None:
        self.config, self.env = config, env
        self.queue: deque[int] = deque()

    def __len__(self) -> int:
        return len(self.queue)

    def submit(self, attempt: int) -> None:
        self.queue.append(attempt)

    def next_result(self) -> EpisodeRecord:
        return run_attempt(self.config, self.queue.popleft(), self.env)

    def drain(self) -> list[EpisodeRecord]:
        self.queue.clear()
        return []

    def close(self) -> None:
        self.queue.clear()


class _ProcessBackend:
    """A pool of spawned worker processes, each with its own env."""

    def __init__(self, config: CollectionConfig, workers: int) -> None:
        self.config = config
        self.pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
        )
        self.futures: dict[concurrent.futures.Future, int] = {}

    def __len__(self) -> int:
        return len(self.futures)

    def submit(self, attempt: int) -> None:
        self.futures[self.pool.submit(_task, self.config, attempt)] = attempt

    def next_result(self) -> EpisodeRecord:
        done, _ = concurrent.futures.wait(
            self.futures, return_when=concurrent.futures.FIRST_COMPLETED
        )
        future = min(done, key=self.futures.__getitem__)
        del self.futures[future]
        return future.result()

    def drain(self) -> list[EpisodeRecord]:
        results = []
        for future in concurrent.futures.as_completed(list(self.futures)):
            if not future.cancelled() and future.exception() is None:
                results.append(future.result())
        self.futures.clear()
        return results

    def close(self) -> None:
        for future in self.futures:
            future.cancel()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.futures.clear()


class _RayBackend:
    """One Ray task per attempt; starts a local Ray instance if none is connected."""

    def __init__(self, config: CollectionConfig, workers: int) -> None:
        try:
            import ray
        except ImportError as error:
            raise ValueError("backend='ray' needs Ray: pip install 'dpl-aug-env[ray]'") from error
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            ray.init(num_cpus=workers, include_dashboard=False, logging_level="warning")
            self.started = True
        self.config = config
        self.remote = ray.remote(num_cpus=1)(_task)
        self.refs: dict[Any, int] = {}

    def __len__(self) -> int:
        return len(self.refs)

    def submit(self, attempt: int) -> None:
        self.refs[self.remote.remote(self.config, attempt)] = attempt

    def next_result(self) -> EpisodeRecord:
        ready, _ = self.ray.wait(list(self.refs), num_returns=1)
        ref = ready[0]
        del self.refs[ref]
        return self.ray.get(ref)

    def drain(self) -> list[EpisodeRecord]:
        results = []
        for ref in list(self.refs):
            try:
                results.append(self.ray.get(ref))
            except Exception:  # a failed task has nothing to keep
                pass
        self.refs.clear()
        return results

    def close(self) -> None:
        for ref in self.refs:
            self.ray.cancel(ref, force=True)
        self.refs.clear()
        if self.started:
            self.ray.shutdown()


# ---------------------------------------------------------------------------------- collect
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


def collect(
    policy: PolicySpec,
    dataset_id: str,
    *,
    root: str | os.PathLike | None = None,
    episodes: int = 20,
    first_seed: int = 0,
    env_id: str = ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    speed: float = 1.0,
    smoother: str | None = None,
    smoother_options: Mapping[str, Any] | None = None,
    preview: int = 1,
    dataset_period: float = 0.1,
    keep: str = "success",
    max_attempts: int | None = None,
    max_steps: int | None = None,
    workers: int = 1,
    backend: str = "process",
    overwrite: bool = False,
    progress: bool = True,
    command: str | None = None,
    description: str | None = None,
) -> CollectionResult:
    """Collect ``episodes`` episodes of ``policy`` into the Minari dataset ``dataset_id``.

    A dataset already at ``root/dataset_id`` that this function wrote with the same settings is
    resumed (or extended, if ``episodes`` grew); anything else there is an error unless
    ``overwrite``. See the module notes for what an episode holds.

    Parameters
    ----------
    policy : str, path or callable
        ``"expert"``/``"expert-clean"``, a SARNN checkpoint, or ``factory(env, seed)``.
    dataset_id : str
        ``(namespace/)name-vN``.
    root : path, optional
        Datasets directory (default ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).
    episodes : int
        Episodes wanted in the dataset (>= 1).
    first_seed : int
        Seed of the first attempt; attempt k uses ``first_seed + k``.
    env_id, env_kwargs
        The env (``env_kwargs`` over ``{"obs_mode": "pixels"}``; JSON-ready).
    speed, smoother, smoother_options, preview
        The wrapper's settings; ``smoother=None`` (speed 1) runs the bare env.
    dataset_period : float
        Period of the dataset [s] (default 0.1 s: 10 Hz).
    keep : {"success", "all"}
        Keep only successful episodes (the default: failed ones hurt training), or all.
    max_attempts : int, optional
        Cap on attempts over all runs; default ``episodes`` with ``keep="all"`` and
        ``3 * episodes`` with ``keep="success"``.
    max_steps : int, optional
        Cap on policy steps per episode.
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
    import dpl_aug_env

    started = time.perf_counter()
    config = CollectionConfig(
        policy=policy,
        env_id=env_id,
        env_kwargs=dict(env_kwargs or {}),
        speed=speed,
        smoother=smoother,
        smoother_options=dict(smoother_options or {}),
        preview=preview,
        dataset_period=dataset_period,
        keep=keep,
        first_seed=first_seed,
        max_steps=max_steps,
    )
    for name, value in (("episodes", episodes), ("workers", workers)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if max_attempts is None:
        max_attempts = episodes if keep == "all" else 3 * episodes
    if isinstance(max_attempts, bool) or not isinstance(max_attempts, int) or max_attempts < 1:
        raise ValueError(f"max_attempts must be an int >= 1, got {max_attempts!r}")
    check_dataset_id(dataset_id)
    root_path = resolve_root(root)

    env = make_env(config)
    try:
        base = env.unwrapped
        frames = frames_per_dataset_period(
            config.dataset_period,
            base.config.policy_period,
            config.speed,
            base.config.control_period,
        )
        metadata = {
            "package_version": dpl_aug_env.__version__,
            "env_id": config.env_id,
            "env_kwargs": config.env_kwargs,
            "dataset_period": config.dataset_period,
            "frames_per_dataset_period": frames,
            "policy_period": base.config.policy_period,
            "control_period": base.config.control_period,
            "requirements": _requirements(),
        }
        # Build the policy once before anything is written: a bad checkpoint or factory fails
        # here, not after the dataset was created.
        build_policy(config.policy, env, config.first_seed)
        writer = DatasetWriter(
            root_path,
            dataset_id,
            fingerprint=config.fingerprint(),
            metadata=metadata,
            env=env,
            observation_space=env.observation_space,
            action_space=base.action_space,
            overwrite=overwrite,
            description=description or _description(config),
            algorithm_name=_algorithm_name(config),
        )
        run = {
            "command": command if command is not None else shlex.join(sys.argv),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "episodes_requested": episodes,
            "workers": workers,
            "backend": backend if (workers > 1 or backend == "ray") else "serial",
        }
        writer.open(run)
        if workers == 1 and backend == "process":
            runner: Any = _SerialBackend(config, env)
        elif backend == "process":
            runner = _ProcessBackend(config, workers)
        else:
            runner = _RayBackend(config, workers)
        walls: list[float] = []
        try:
            _schedule(writer, runner, config, episodes, max_attempts, workers, progress, walls)
        finally:
            runner.close()
        successes = sum(1 for a in writer.attempts if a.get("success"))
        result = CollectionResult(
            dataset_id=dataset_id,
            root=str(root_path),
            episodes=writer.kept,
            requested=episodes,
            added=writer.kept - writer.resumed_episodes,
            resumed_from=writer.resumed_episodes,
            attempts=writer.resolved,
            successes=successes,
            complete=writer.kept >= episodes,
            elapsed_s=time.perf_counter() - started,
            dataset_steps=int(writer.dataset.total_steps),
            workers=workers,
            backend=run["backend"],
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
        if not result.complete:
            warnings.warn(
                f"{dataset_id}: {result.episodes} of {episodes} episodes after "
                f"{result.attempts} attempts (max_attempts={max_attempts})",
                stacklevel=2,
            )
        return result
    finally:
        env.close()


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
    "ENV_ID",
    "KEEP_MODES",
    "CollectionConfig",
    "CollectionResult",
    "DatasetError",
    "collect",
    "make_env",
    "run_attempt",
]
