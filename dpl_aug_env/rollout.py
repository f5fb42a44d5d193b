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
``obs -> action``. Named policies (:data:`POLICIES`) are built by :func:`make_policy`.

How the policy sees the world is a runner option too (``pixels``): ``"live"`` (the camera),
``"frozen"`` (the reset frame for the whole episode) or ``"shuffled"`` (the reset frame of
another seed, :func:`shuffled_seed`): the baselines that show whether a pixel policy uses its
camera.

:func:`run_episodes` runs an :class:`EpisodeTask` on many seeds, in this process or in
``workers`` processes started with the ``spawn`` context; results come back in seed order and are
the same for every worker count (each episode depends only on its seed).
"""

from __future__ import annotations

import concurrent.futures
import inspect
import math
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID, V1_ENV_ID
from dpl_aug_env.validation import check_positive_int

POLICIES = ("expert", "expert-clean", "sarnn", "replay")
"""Policies :func:`make_policy` builds by name: the scripted demonstrator in its two styles
(``human``: a varied pace; ``clean``: constant), SARNN (the packaged checkpoint, or
``checkpoint=``), and ``replay``: the demonstrator's actions on one source seed
(:data:`REPLAY_SEED`), replayed open loop on every seed (:class:`ReplayPolicy`), the baseline
that a task which needs perception must defeat."""
DEMONSTRATOR_POLICIES = ("expert", "expert-clean")
"""The named policies that are the scripted demonstrator (the only ones with a hold check)."""
REPLAY_SEED = 1000
"""Default source seed of the ``replay`` policy (the first demonstration seed)."""
PIXEL_POLICIES = frozenset({"sarnn"})
"""Named policies that see the head camera (their env needs ``obs_mode="pixels"``)."""
PIXEL_MODES = ("live", "frozen", "shuffled")
"""What a pixel policy is shown: the live camera, the reset frame throughout, or the reset frame
of another seed throughout."""
SHUFFLE_OFFSET = 1_000_003
"""``pixels="shuffled"`` shows seed ``s`` the reset frame of seed ``s + SHUFFLE_OFFSET``."""


# ---------------------------------------------------------------------------------- policies
def make_policy(
    name: str,
    env: gym.Env,
    seed: int | None = None,
    checkpoint: str | os.PathLike | None = None,
    replay_seed: int = REPLAY_SEED,
) -> Any:
    """Return the named policy for one episode in ``env``.

    Parameters
    ----------
    name : str
        One of :data:`POLICIES`.
    env : gymnasium.Env or None
        The env the policy acts in (the scripted demonstrator reads its privileged state; the
        ``replay`` policy records its source episode in it, before the episode's own reset).
        None is accepted for ``"sarnn"`` only: no env id is checked and the default env's
        packaged checkpoint is the default.
    seed : int, optional
        Seed of the demonstrator's randomness (its pace and pauses).
    checkpoint : path, optional
        SARNN weights for ``name="sarnn"`` (default: the packaged checkpoint of ``env``'s id,
        :func:`default_checkpoint_for`); a checkpoint trained on another env id than ``env``'s
        warns (``UserWarning``).
    replay_seed : int
        Source seed of the ``replay`` policy.

    Raises
    ------
    ValueError
        Unknown name (the message lists :data:`POLICIES`), or a checkpoint given to a policy
        that has none.
    """
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known policies: {', '.join(POLICIES)}")
    if name == "sarnn":
        from dpl_aug_env.policies import SARNNPolicy

        env_id = env_id_of(env) if env is not None else None
        if checkpoint is None:
            checkpoint = default_checkpoint_for(env_id)
        policy = SARNNPolicy(checkpoint)
        policy.checkpoint.check_env_id(env_id)
        return policy
    if checkpoint is not None:
        raise ValueError(f"policy {name!r} takes no checkpoint (only 'sarnn' does)")
    if name == "replay":
        return ReplayPolicy(recorded_actions(env, replay_seed))
    style = "human" if name == "expert" else "clean"
    return make_demonstrator(env, style, seed)


def env_id_of(env: gym.Env) -> str | None:
    """Return the registered id of ``env`` (through its wrappers), or None for a bare instance.

    A bare :class:`~dpl_aug_env.envs.GarmentPickPlaceV1Env` or
    :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv` counts as its own version's id.
    """
    spec = getattr(env, "spec", None)
    if spec is not None:
        return spec.id
    from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceEnv
    from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

    base = env.unwrapped
    if isinstance(base, GarmentPickPlaceV1Env):
        return V1_ENV_ID
    if type(base) is GarmentPickPlaceEnv:
        return V0_ENV_ID
    return None


def default_checkpoint_for(env_id: str | None) -> str:
    """Return the packaged SARNN checkpoint trained on ``env_id`` (the default env's for None).

    Raises
    ------
    ValueError
        For an env id no packaged checkpoint was trained on, listing those that have one.
    """
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path

    return os.fspath(default_checkpoint_path(env_id))


def make_demonstrator(
    env: gym.Env,
    style: str = "human",
    seed: int | None = None,
) -> Any:
    """Return the scripted demonstrator of the env's task version.

    v1 (:class:`~dpl_aug_env.envs.GarmentPickPlaceV1Env`) gets the collision-free, closed-loop
    :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1`; v0 and the other garment envs
    keep :class:`~dpl_aug_env.envs.expert.ScriptedDemonstrator`, so their figures stay
    reproducible.
    """
    from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

    if isinstance(env.unwrapped, GarmentPickPlaceV1Env):
        from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1

        return ScriptedDemonstratorV1(env, style=style, seed=seed)
    from dpl_aug_env.envs.expert import ScriptedDemonstrator

    return ScriptedDemonstrator(env, style=style, seed=seed)


class ReplayPolicy:
    """Plays recorded actions open loop, one per step, whatever it observes.

    Parameters
    ----------
    actions : numpy.ndarray
        (T, 9) actions [rad, gripper m]; after the last one it is held.
    """

    def __init__(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[0] < 1:
            raise ValueError(f"actions must be (T, dim) with T >= 1, got {actions.shape}")
        self.actions = actions
        self._step = 0

    def reset(self) -> None:
        """Start from the first action."""
        self._step = 0

    @property
    def done(self) -> bool:
        """Whether every recorded action was played (the end of its plan)."""
        return self._step >= self.actions.shape[0]

    def act(self, obs: Any = None) -> np.ndarray:
        """Return the next recorded action (the observation is not used)."""
        row = self.actions[min(self._step, self.actions.shape[0] - 1)]
        self._step += 1
        return row.copy()

    def reference(self, obs: Any = None, horizon: int = 1, *, advance: bool = False) -> np.ndarray:
        """Return the next ``horizon`` recorded actions (the last one repeated past the end)."""
        rows = np.minimum(np.arange(self._step, self._step + horizon), self.actions.shape[0] - 1)
        if advance:
            self._step += 1
        return self.actions[rows].copy()


_RECORDINGS: dict[tuple[str, int], np.ndarray] = {}


def recorded_actions(env: gym.Env, seed: int = REPLAY_SEED) -> np.ndarray:
    """Return the scripted demonstrator's actions in an episode of ``seed`` in ``env``.

    Recorded once per process and env recipe (cached), by :func:`run_episode` in ``env`` itself:
    call it before the episode the replay is for resets ``env``.

    Returns
    -------
    numpy.ndarray
        (T, 9) float32, T the episode's steps.
    """
    spec = env.spec
    key = (repr((spec.id, sorted((k, repr(v)) for k, v in spec.kwargs.items()))) if spec else
           repr(type(env.unwrapped)), int(seed))  # fmt: skip
    if key not in _RECORDINGS:
        rows: list[np.ndarray] = []

        class Keep(EpisodeObserver):
            def on_step(self, env: gym.Env, transition: Transition) -> None:
                rows.append(transition.action)

        run_episode(env, make_demonstrator(env, "human", seed), seed,
                    observers=[Keep()])  # fmt: skip
        _RECORDINGS[key] = np.stack(rows)
    return _RECORDINGS[key].copy()


@dataclass(frozen=True)
class NamedPolicy:
    """A picklable recipe for a named policy: ``NamedPolicy("sarnn", checkpoint)(env, seed)``.

    Attributes
    ----------
    name : str
        One of :data:`POLICIES`.
    checkpoint : str, optional
        SARNN weights (default: the packaged checkpoint).
    replay_seed : int
        Source seed of the ``replay`` policy.
    """

    name: str
    checkpoint: str | None = None
    replay_seed: int = REPLAY_SEED

    def __post_init__(self) -> None:
        if self.name not in POLICIES:
            raise ValueError(f"unknown policy {self.name!r}; known policies: {', '.join(POLICIES)}")
        if self.checkpoint is not None and self.name != "sarnn":
            raise ValueError(f"policy {self.name!r} takes no checkpoint (only 'sarnn' does)")

    @property
    def fingerprint(self) -> dict[str, Any]:
        """What identifies the recipe in a dataset's fingerprint (a collection resumes on it)."""
        return {
            "name": self.name,
            "checkpoint": self.checkpoint,
            "replay_seed": self.replay_seed,
            # Recipes made while the demonstrator had a hold check recorded it as None; kept, so
            # that their datasets still resume.
            "min_hold_height": None,
        }

    def validate(self, env_id: str | None = None) -> NamedPolicy:
        """Load the checkpoint once, so that a bad file fails before any episode.

        Parameters
        ----------
        env_id : str, optional
            The env the policy will act in: without a checkpoint, ``"sarnn"`` is given the
            packaged one of this env (:func:`default_checkpoint_for`).

        Returns
        -------
        NamedPolicy
            ``self``, or a copy naming the packaged checkpoint it resolved to.

        Raises
        ------
        FileNotFoundError, dpl_aug_env.policies.checkpoint.CheckpointError
            For a missing or unreadable checkpoint.
        ValueError
            No packaged checkpoint for ``env_id``.
        """
        if self.name != "sarnn":
            return self
        from dpl_aug_env.policies import load_checkpoint

        resolved = self
        if self.checkpoint is None:
            resolved = replace(self, checkpoint=default_checkpoint_for(env_id))
        load_checkpoint(resolved.checkpoint)
        return resolved

    @property
    def sees_pixels(self) -> bool:
        """Whether the policy reads the head camera."""
        return self.name in PIXEL_POLICIES

    def __call__(self, env: gym.Env, seed: int) -> Any:
        """Build the policy for the episode of ``seed`` in ``env``."""
        return make_policy(
            self.name,
            env,
            seed=seed,
            checkpoint=self.checkpoint,
            replay_seed=self.replay_seed,
        )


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


def run_episodes(
    task: EpisodeTask,
    seeds: Sequence[int],
    workers: int = 1,
    on_result: Callable[[Any], None] | None = None,
) -> list[Any]:
    """Run ``task`` on every seed; return the results in the order of ``seeds``.

    Parameters
    ----------
    task : EpisodeTask
        Picklable when ``workers > 1``.
    seeds : sequence of int
        Episode seeds.
    workers : int
        1: in this process, in one env. More: that many processes (``spawn`` context, one
        env each, one torch thread each), the seeds handed out in order.
    on_result : callable, optional
        Called with each result as it arrives (progress bars); with workers, in the order
        they finish.
    """
    check_workers(workers)
    seeds = [int(seed) for seed in seeds]
    if workers == 1 or len(seeds) <= 1:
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
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(seeds)), mp_context=context, initializer=_worker_init
    ) as pool:
        futures = {pool.submit(_run_in_worker, task, seed): i for i, seed in enumerate(seeds)}
        ordered: list[Any] = [None] * len(seeds)
        try:
            for future in concurrent.futures.as_completed(futures):
                ordered[futures[future]] = future.result()
                if on_result is not None:
                    on_result(ordered[futures[future]])
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return ordered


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


PACKAGED_CHECKPOINT_PREFIX = "dpl_aug_env/policies/checkpoints/"
"""How results name a packaged checkpoint: this prefix and its file name, on every machine."""


def resolve_checkpoint(path: str | os.PathLike | None) -> str | None:
    """Return ``path`` as a string after checking that the file exists (None stays None).

    A path that does not exist but names a packaged checkpoint the way results do
    (:data:`PACKAGED_CHECKPOINT_PREFIX` and a file name, :func:`checkpoint_identity`) resolves
    to that file of the installed package, so a recorded checkpoint can be passed back from
    any directory.

    Raises
    ------
    ValueError
        For a missing file, naming it.
    """
    if path is None:
        return None
    target = Path(path).expanduser()
    text = os.fspath(path)
    if not target.is_file() and text.startswith(PACKAGED_CHECKPOINT_PREFIX):
        from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

        packaged = CHECKPOINT_DIR / text[len(PACKAGED_CHECKPOINT_PREFIX) :]
        if packaged.parent == CHECKPOINT_DIR and packaged.is_file():
            return os.fspath(packaged)
    if not target.is_file():
        raise ValueError(f"checkpoint {text!r} does not exist (or is not a file)")
    return os.fspath(target)


def checkpoint_identity(path: str | os.PathLike | None) -> dict[str, str | None]:
    """Name a checkpoint in a result: where it is, portably, and the SHA-256 of its bytes.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The checkpoint file the episodes ran with; None for a policy without one.

    Returns
    -------
    dict
        ``{"checkpoint": name, "checkpoint_sha256": hex}``: a packaged checkpoint is named
        :data:`PACKAGED_CHECKPOINT_PREFIX` and its file name (the same on every machine, and
        accepted back by :func:`resolve_checkpoint`), any other file by ``path`` as given.
        ``{"checkpoint": None}`` for no checkpoint.
    """
    if path is None:
        return {"checkpoint": None}
    import hashlib

    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    target = Path(path).expanduser()
    name = os.fspath(path)
    if target.resolve().parent == CHECKPOINT_DIR:
        name = PACKAGED_CHECKPOINT_PREFIX + target.name
    digest = hashlib.sha256(target.read_bytes()).hexdigest()
    return {"checkpoint": name, "checkpoint_sha256": digest}


__all__ = [
    "DEMONSTRATOR_POLICIES",
    "PACKAGED_CHECKPOINT_PREFIX",
    "PIXEL_MODES",
    "PIXEL_POLICIES",
    "POLICIES",
    "REPLAY_SEED",
    "EnvSpec",
    "EpisodeObserver",
    "EpisodeOutcome",
    "EpisodeTask",
    "NamedPolicy",
    "ReplayPolicy",
    "Transition",
    "check_pixel_mode",
    "check_workers",
    "checkpoint_identity",
    "default_checkpoint_for",
    "env_id_of",
    "episode_step_limit",
    "make_demonstrator",
    "make_policy",
    "policy_actor",
    "recorded_actions",
    "reset_policy",
    "resolve_checkpoint",
    "run_episode",
    "run_episodes",
    "shuffled_seed",
    "task_fingerprint",
]
