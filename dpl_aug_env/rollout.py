"""The episode runner: every rollout of the package goes through :func:`run_episode`.

One episode is: ``env.reset(seed=seed)``, the policy's reset (seeded when it takes a seed), then
steps until the episode ends, each step asking the policy for an action and calling
``env.step``. What differs between the package's uses (evaluation, Table I, videos, datasets,
benchmarks, continual learning) is what is recorded and when the episode ends; both are given
to the runner:

* **observers** (:class:`EpisodeObserver`) see the reset and every :class:`Transition` (video
  frames, tick logs, dataset recording, metric windows);
* **stop** decides whether a step ends the episode (default: ``terminated``); truncation and
  the step limit always end it.

The policy can be anything the package runs (:func:`policy_actor`): an object with ``act(obs)``
(the scripted demonstrator, :class:`~dpl_aug_env.policies.SARNNPolicy`), one with
``reference(obs, P, advance=True)`` for a preview of P waypoints (what the MPC tracks), an
SB3-style ``predict(obs, deterministic=True)`` (a stable-baselines3 model), or a plain callable
``obs -> action``. Named policies are built by :mod:`dpl_aug_env.policies.factory`.

How the policy sees the world is a runner option too (``pixels``): ``"live"`` (the camera),
``"frozen"`` (the reset frame for the whole episode) or ``"shuffled"`` (the reset frame of
another seed, :func:`shuffled_seed`): the baselines that show whether a pixel policy uses its
camera.

:func:`run_episodes` runs an :class:`EpisodeTask` on many seeds, in this process, in
``workers`` processes started with the ``spawn`` context, or as Ray tasks (``backend="ray"``, on
a local Ray instance or a running cluster); results come back in seed order and are the same for
every backend and worker count (each episode depends only on its seed).
"""

from __future__ import annotations

import concurrent.futures
import inspect
import math
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.validation import check_positive_int

PIXEL_MODES = ("live", "frozen", "shuffled")
"""What a pixel policy is shown: the live camera, the reset frame throughout, or the reset frame
of another seed throughout."""
SHUFFLE_OFFSET = 1_000_003
"""``pixels="shuffled"`` shows seed ``s`` the reset frame of seed ``s + SHUFFLE_OFFSET``."""
BACKENDS = ("process", "ray")
"""Where :func:`run_episodes` runs episodes: this process or a process pool, or Ray tasks."""
RAY_INSTALL_HINT = "pip install 'dpl-aug-env[ray]'"
"""How to install the Ray backend."""


def reset_policy(policy: Any, seed: int) -> None:
    """Call ``policy.reset(seed=seed)``, or ``policy.reset()`` when it takes no seed (if any)."""
    reset = getattr(policy, "reset", None)
    if reset is None:
        return
    if _accepts(reset, "seed"):
        reset(seed=seed)
    else:
        reset()


def _accepts(method: Any, name: str) -> bool:
    try:
        return name in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


def policy_actor(policy: Any, preview: int = 1) -> Callable[[Any], np.ndarray]:
    """Return ``obs -> action`` for one episode: (9,) or, with ``preview = P > 1``, (P, 9) float32.

    Parameters
    ----------
    policy
        With ``preview > 1``: has ``reference(obs, P, advance=True)`` (the next P waypoints,
        moving the policy on by one step), or ``reference(obs, P)`` and ``act(obs)`` (which
        advances and gives row 0). Otherwise: ``act(obs)``, an SB3-style
        ``predict(obs, deterministic=True)``, or a plain callable ``obs -> action``.
    preview : int
        Waypoints per action (>= 1).

    Raises
    ------
    ValueError
        When the policy has none of the methods the preview needs.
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
    if hasattr(policy, "predict"):
        return lambda obs: np.asarray(policy.predict(obs, deterministic=True)[0], np.float32)
    if callable(policy):
        return lambda obs: np.asarray(policy(obs), dtype=np.float32)
    raise ValueError(
        f"a policy needs act(obs), predict(obs) or to be callable; {type(policy).__name__} "
        "is none of these"
    )


class _OneTorchThread:
    """Run torch (if loaded) on one thread inside the block, then restore the thread count.

    Results then do not depend on how many workers share the machine.
    """

    def __enter__(self) -> None:
        self._before = None
        torch = sys.modules.get("torch")
        if torch is not None:
            self._before = torch.get_num_threads()
            if self._before != 1:
                torch.set_num_threads(1)

    def __exit__(self, *exc: Any) -> None:
        torch = sys.modules.get("torch")
        if torch is not None and self._before not in (None, 1):
            torch.set_num_threads(self._before)


# ---------------------------------------------------------------------------------- episodes
@dataclass
class Transition:
    """One step of an episode, as observers see it.

    Attributes
    ----------
    step : int
        1 for the first step.
    obs : Any
        The env's observation the policy acted on (the live one, whatever ``pixels`` showed).
    action : numpy.ndarray
        What the policy returned, float32 (9,) or (P, 9).
    next_obs : Any
        The observation after the step.
    reward : float
    terminated, truncated : bool
    info : dict
        The step's info.
    """

    step: int
    obs: Any
    action: np.ndarray
    next_obs: Any
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]


@dataclass
class EpisodeOutcome:
    """How an episode went.

    Attributes
    ----------
    seed : int
    steps : int
        Policy steps taken.
    success : bool
        ``info["is_success"]`` at some step.
    task_time_s : float
        Simulated time of the first success [s]; NaN without one.
    final_time_s : float
        ``info["task_time"]`` after the last step (or the reset) [s].
    episode_return : float
        Sum of the rewards.
    terminated, truncated : bool
        Of the last step (both False when the step limit or ``stop`` ended the episode).
    final_info : dict
        The last step's info (the reset's for an episode of no step).
    """

    seed: int
    steps: int
    success: bool
    task_time_s: float
    final_time_s: float
    episode_return: float
    terminated: bool
    truncated: bool
    final_info: dict[str, Any] = field(repr=False)


class EpisodeObserver:
    """Sees an episode: subclass and override what you need (both do nothing here)."""

    def on_reset(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        """See the episode start (after ``env.reset`` and the policy's reset)."""

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """See one step (after every ``env.step``)."""


def episode_step_limit(env: gym.Env, max_steps: int | None = None) -> int:
    """Return the step limit of an episode in ``env``.

    ``max_steps`` if given; else the limit of a :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`
    (its own steps), of a ``TimeLimit`` wrapper, or the env's registered ``max_episode_steps``.

    Raises
    ------
    ValueError
        When neither is known (an env made without ``gym.make`` and no ``max_steps``).
    """
    if max_steps is not None:
        return check_positive_int(max_steps, "max_steps")
    limit = getattr(env, "max_episode_steps", None)
    inner = env
    while limit is None and isinstance(inner, gym.Wrapper):
        if isinstance(inner, gym.wrappers.TimeLimit):
            limit = inner._max_episode_steps
        inner = inner.env
    if limit is None and env.spec is not None:
        limit = env.spec.max_episode_steps
    if not limit:
        raise ValueError(
            "the env has no step limit (not made by gym.make with max_episode_steps): pass "
            "max_steps"
        )
    return int(limit)


def shuffled_seed(seed: int) -> int:
    """Return the seed whose reset frame ``pixels="shuffled"`` shows the episode of ``seed``."""
    return seed + SHUFFLE_OFFSET


def check_pixel_mode(pixels: str) -> str:
    """Return ``pixels`` if one of :data:`PIXEL_MODES`, else raise ``ValueError`` naming them."""
    if pixels not in PIXEL_MODES:
        raise ValueError(f"pixels must be one of {', '.join(PIXEL_MODES)}, got {pixels!r}")
    return pixels


def _reset_frame(env: gym.Env, seed: int) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    if not isinstance(obs, Mapping) or "pixels" not in obs:
        raise ValueError("pixels='frozen' or 'shuffled' needs an env with pixel observations")
    return np.array(obs["pixels"], copy=True)


def run_episode(
    env: gym.Env,
    policy: Any,
    seed: int,
    *,
    preview: int | None = None,
    max_steps: int | None = None,
    observers: Iterable[EpisodeObserver] = (),
    stop: Callable[[Transition], bool] | None = None,
    pixels: str = "live",
) -> EpisodeOutcome:
    """Run one seeded episode of ``policy`` in ``env``.

    Parameters
    ----------
    env : gymnasium.Env
        Any env of the package, bare, from ``gym.make`` or wrapped (e.g. by
        :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`).
    policy
        See :func:`policy_actor`; reset by :func:`reset_policy` after the env.
    seed : int
        Seed of the env's reset and of the policy's.
    preview : int, optional
        Waypoints per action; default the env's ``preview`` (the wrapper's) or 1.
    max_steps : int, optional
        Step limit (default :func:`episode_step_limit`).
    observers : iterable of EpisodeObserver
        Called after the reset and after every step, in order.
    stop : callable, optional
        ``stop(transition) -> bool`` ends the episode after that step; default
        ``transition.terminated``. Truncation and the step limit end it in any case.
    pixels : str
        One of :data:`PIXEL_MODES`: what the policy sees as ``obs["pixels"]``.

    Returns
    -------
    EpisodeOutcome
    """
    check_pixel_mode(pixels)
    observers = list(observers)
    limit = episode_step_limit(env, max_steps)
    if preview is None:
        preview = int(getattr(env, "preview", 1))
    shown = None
    if pixels == "shuffled":
        shown = _reset_frame(env, shuffled_seed(seed))
    obs, info = env.reset(seed=seed)
    if pixels == "frozen":
        if not isinstance(obs, Mapping) or "pixels" not in obs:
            raise ValueError("pixels='frozen' needs an env with pixel observations")
        shown = np.array(obs["pixels"], copy=True)
    with _OneTorchThread():
        reset_policy(policy, seed)
        act = policy_actor(policy, preview)
        for observer in observers:
            observer.on_reset(env, obs, info)
        success, task_time, total = False, math.nan, 0.0
        terminated = truncated = False
        steps = 0
        while steps < limit:
            seen = obs if shown is None else {**obs, "pixels": shown}
            action = act(seen)
            next_obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            total += float(reward)
            if not success and info.get("is_success", False):
                success, task_time = True, float(info["task_time"])
            transition = Transition(
                steps, obs, action, next_obs, float(reward), terminated, truncated, info
            )
            for observer in observers:
                observer.on_step(env, transition)
            obs = next_obs
            if truncated or (stop(transition) if stop is not None else terminated):
                break
    return EpisodeOutcome(
        seed=seed,
        steps=steps,
        success=success,
        task_time_s=task_time,
        final_time_s=float(info.get("task_time", math.nan)),
        episode_return=total,
        terminated=bool(terminated),
        truncated=bool(truncated),
        final_info=info,
    )


# ---------------------------------------------------------------------------------- workers
class EpisodeTask(Protocol):
    """Work on one seed: what :func:`run_episodes` runs (picklable for ``workers > 1``)."""

    def make_env(self) -> gym.Env:
        """Build the env the episodes run in (one per process, reused across seeds)."""
        ...

    def env_key(self) -> str:
        """Return what identifies the env (tasks with equal keys share a process's env)."""
        ...

    def run(self, env: gym.Env, seed: int) -> Any:
        """Run the episode of ``seed`` in ``env``; return its (picklable) result."""
        ...


@dataclass(frozen=True)
class EnvSpec:
    """A picklable recipe of an env: ``gym.make(env_id, **kwargs)``.

    Attributes
    ----------
    env_id : str
        A registered id (default :data:`dpl_aug_env._registration.DEFAULT_ENV_ID`).
    kwargs : dict
        Keyword arguments of ``gym.make``.
    """

    env_id: str = DEFAULT_ENV_ID
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def make(self) -> gym.Env:
        """Return ``gym.make(env_id, **kwargs)``."""
        return gym.make(self.env_id, **dict(self.kwargs))

    def key(self) -> str:
        """Return a string that identifies the recipe."""
        return f"{self.env_id} {sorted((k, repr(v)) for k, v in self.kwargs.items())}"


_WORKER_ENVS: dict[str, gym.Env] = {}


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def _run_in_worker(task: EpisodeTask, seed: int) -> Any:
    key = task.env_key()
    env = _WORKER_ENVS.get(key)
    if env is None:
        env = _WORKER_ENVS[key] = task.make_env()
    return task.run(env, seed)


def check_workers(workers: Any) -> int:
    """Return ``workers`` as an int >= 1, or raise ``ValueError``."""
    return check_positive_int(workers, "workers")


def check_backend(backend: Any) -> str:
    """Return ``backend`` if one of :data:`BACKENDS`, else raise ``ValueError`` naming them."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


def import_ray() -> Any:
    """Return the ``ray`` module, or raise ``ValueError`` with the install hint."""
    try:
        import ray
    except ImportError as error:
        raise ValueError(f"backend='ray' needs Ray: {RAY_INSTALL_HINT}") from error
    return ray


def start_ray(workers: int) -> tuple[Any, bool]:
    """Connect to Ray: the running instance, the cluster of ``RAY_ADDRESS``, or a local one.

    Parameters
    ----------
    workers : int
        CPUs of the local instance started when Ray is not initialised and ``RAY_ADDRESS`` is
        unset (a running instance or cluster keeps its own CPUs).

    Returns
    -------
    ray : module
    started : bool
        Whether this call initialised Ray (the caller may shut it down).
    """
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    if os.environ.get("RAY_ADDRESS", "local") != "local":
        ray.init(logging_level="warning")
    else:
        ray.init(num_cpus=workers, include_dashboard=False, logging_level="warning")
    return ray, True


def _seed_error(seed: int, cause: BaseException) -> BaseException:
    """Return ``cause`` again, as its type if it allows, with the failed episode's seed named."""
    message = f"the episode of seed {seed} failed: {cause}"
    if not isinstance(cause, Exception):
        return cause
    try:
        return type(cause)(message)
    except Exception:  # a type that does not take one message
        return RuntimeError(f"the episode of seed {seed} failed: {type(cause).__name__}: {cause}")


def _run_serial(
    task: EpisodeTask, seeds: list[int], on_result: Callable[[Any], None] | None
) -> list[Any]:
    env = task.make_env()
    results = []
    try:
        for seed in seeds:
            results.append(task.run(env, seed))
            if on_result is not None:
                on_result(results[-1])
    finally:
        env.close()
    return results


def _run_process_pool(
    task: EpisodeTask,
    seeds: list[int],
    workers: int,
    on_result: Callable[[Any], None] | None,
) -> list[Any]:
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(seeds)), mp_context=context, initializer=_worker_init
    ) as pool:
        futures = {pool.submit(_run_in_worker, task, seed): i for i, seed in enumerate(seeds)}
        ordered: list[Any] = [None] * len(seeds)
        try:
            for future in concurrent.futures.as_completed(futures):
                i = futures[future]
                try:
                    ordered[i] = future.result()
                except Exception as error:
                    raise _seed_error(seeds[i], error) from error
                if on_result is not None:
                    on_result(ordered[i])
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return ordered


def _run_ray_task(task: EpisodeTask, seed: int) -> Any:
    _worker_init()
    with _OneTorchThread():
        return _run_in_worker(task, seed)


def _run_on_ray(
    task: EpisodeTask,
    seeds: list[int],
    workers: int,
    on_result: Callable[[Any], None] | None,
) -> list[Any]:
    ray, _ = start_ray(workers)  # a local instance stays up for the next call, ends at exit
    remote = ray.remote(num_cpus=1, max_retries=0)(_run_ray_task)
    shared = ray.put(task)
    refs = {remote.remote(shared, seed): i for i, seed in enumerate(seeds)}
    ordered: list[Any] = [None] * len(seeds)
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            i = refs[ready[0]]
            try:
                ordered[i] = ray.get(ready[0])
            except ray.exceptions.RayTaskError as error:
                cause = getattr(error, "cause", None) or error
                raise _seed_error(seeds[i], cause) from error
            if on_result is not None:
                on_result(ordered[i])
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    return ordered


def run_episodes(
    task: EpisodeTask,
    seeds: Sequence[int],
    workers: int = 1,
    on_result: Callable[[Any], None] | None = None,
    backend: str = "process",
) -> list[Any]:
    """Run ``task`` on every seed; return the results in the order of ``seeds``.

    Parameters
    ----------
    task : EpisodeTask
        Picklable when ``workers > 1`` or ``backend="ray"``.
    seeds : sequence of int
        Episode seeds.
    workers : int
        With ``backend="process"``: 1 runs in this process, in one env; more starts that many
        processes (``spawn`` context, one env each, one torch thread each), the seeds handed
        out in order. With ``backend="ray"``: the CPUs of the local Ray instance started when
        none is running (:func:`start_ray`).
    on_result : callable, optional
        Called with each result as it arrives (progress bars); with workers or Ray, in the
        order they finish.
    backend : {"process", "ray"}
        Where the episodes run: this process or a process pool, or one Ray task per seed (one
        CPU and one torch thread each, one env per Ray worker process). The results are the
        same for every backend and worker count.

    Raises
    ------
    ValueError
        Bad ``workers``, an unknown backend, or ``backend="ray"`` without Ray installed.
    Exception
        An episode's error, of its type when it can be rebuilt, naming the seed (from a pool
        or Ray).
    """
    check_workers(workers)
    check_backend(backend)
    seeds = [int(seed) for seed in seeds]
    if backend == "ray":
        import_ray()
        return _run_on_ray(task, seeds, workers, on_result) if seeds else []
    if workers == 1 or len(seeds) <= 1:
        return _run_serial(task, seeds, on_result)
    return _run_process_pool(task, seeds, workers, on_result)


def task_fingerprint(
    env_id: str = DEFAULT_ENV_ID, seed: int = 0, env_kwargs: Mapping[str, Any] | None = None
) -> str:
    """Return a short hash of the state an env settles in after ``reset(seed=seed)``.

    Two runs whose envs give the same fingerprint drew the same task and ran the same physics
    to the end of the reset; a change of the task's code, its assets or MuJoCo shows as another
    fingerprint. Results that are resumed check it before they reuse earlier episodes.

    Returns
    -------
    str
        16 hex digits.
    """
    env = gym.make(env_id, **{**dict(env_kwargs or {}), "obs_mode": "state"})
    try:
        return env_task_fingerprint(env, seed)
    finally:
        env.close()


def env_task_fingerprint(env: gym.Env, seed: int = 0) -> str:
    """Return :func:`task_fingerprint` of an env that exists already (it is reset with ``seed``).

    Returns
    -------
    str
        16 hex digits.
    """
    import hashlib
    import json

    _, info = env.reset(seed=seed)
    digest = hashlib.sha256(np.ascontiguousarray(env.unwrapped.data.qpos).tobytes())
    digest.update(json.dumps(info.get("task", {}), sort_keys=True).encode())
    return digest.hexdigest()[:16]


__all__ = [
    "BACKENDS",
    "PIXEL_MODES",
    "RAY_INSTALL_HINT",
    "SHUFFLE_OFFSET",
    "EnvSpec",
    "EpisodeObserver",
    "EpisodeOutcome",
    "EpisodeTask",
    "Transition",
    "check_backend",
    "check_pixel_mode",
    "check_workers",
    "env_task_fingerprint",
    "episode_step_limit",
    "import_ray",
    "policy_actor",
    "reset_policy",
    "run_episode",
    "run_episodes",
    "shuffled_seed",
    "start_ray",
    "task_fingerprint",
]
