"""Where a collection's attempts run: in this process, in a process pool, or as Ray tasks.

Each backend takes attempts in order (:meth:`submit`) and gives back their records in attempt
order (:meth:`next_result`), so the dataset does not depend on the backend or the worker count.
Worker processes are started with the ``spawn`` context and keep one env per configuration
(:func:`cached_env`).
"""

from __future__ import annotations

import atexit
import concurrent.futures
import multiprocessing
import os
from collections import deque
from typing import Any

import gymnasium as gym

from dpl_aug_env.data.config import CollectionConfig, make_env
from dpl_aug_env.data.episode import run_attempt
from dpl_aug_env.data.store import EpisodeRecord
from dpl_aug_env.rollout import BACKENDS, check_backend, start_ray

_ENVS: dict[str, gym.Env] = {}


def cached_env(config: CollectionConfig) -> gym.Env:
    """Return this process's env for ``config`` (built once, closed at exit)."""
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
    return run_attempt(config, attempt, cached_env(config))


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
    """One Ray task per attempt; connects as :func:`~dpl_aug_env.rollout.start_ray` does."""

    def __init__(self, config: CollectionConfig, workers: int) -> None:
        self.ray, self.started = start_ray(workers)
        self.config = config
        self.remote = self.ray.remote(num_cpus=1)(_task)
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


def make_backend(
    config: CollectionConfig, workers: int, backend: str, env: gym.Env | None = None
) -> Any:
    """Return the backend of attempts: serial (1 process worker, in ``env``), a pool, or Ray.

    Parameters
    ----------
    config : CollectionConfig
    workers : int
        Parallel attempts.
    backend : {"process", "ray"}
        Pool kind for ``workers > 1``.
    env : gymnasium.Env, optional
        The env of the serial backend (default: :func:`cached_env`).

    Raises
    ------
    ValueError
        Unknown backend, or Ray missing.
    """
    check_backend(backend)
    if workers == 1 and backend == "process":
        return _SerialBackend(config, env if env is not None else cached_env(config))
    if backend == "process":
        return _ProcessBackend(config, workers)
    return _RayBackend(config, workers)


__all__ = ["BACKENDS", "cached_env", "make_backend"]
