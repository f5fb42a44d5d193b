"""Benchmark of the collector: overhead over a bare rollout, and the speedup of parallel workers.

Measured in one process, on the same episodes (the scripted demonstrator, seeds ``first_seed``
onwards, camera on): a bare rollout (the policy and ``env.step``, nothing recorded), a
collection with one worker (recording, resampling and Minari writes), the bare rollout again
(the two bare runs bracket the collection, so a change of machine load shows as their
difference), and a collection with ``workers`` processes.

* ``overhead``: the one-worker collection's wall time over the mean bare time, minus one;
  ``overhead_cpu``: the same with CPU time (this process's), which other processes on a shared
  machine barely disturb.
* ``speedup``: the one-worker collection's wall time over the parallel one's (equal work, so the
  throughput ratio). It needs ``workers`` idle cores; ``load_average`` says how busy they were.
* ``parallel_cpu_overhead``: CPU time of the parallel run (this process plus its worker
  processes) over the serial run's, minus one: what spawning workers and building their envs
  costs. ``balance``: the serial episodes' wall times scheduled in order on ``workers`` workers
  (as the pool hands them out), total over ``workers`` times the makespan. Their product
  ``workers * balance / (1 + parallel_cpu_overhead)`` (``speedup_idle_estimate``) is an
  estimate of the speedup on idle cores, not a measurement.
"""

from __future__ import annotations

import heapq
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.data.collect import collect
from dpl_aug_env.data.config import CollectionConfig, build_policy, make_env
from dpl_aug_env.data.store import open_dataset
from dpl_aug_env.rollout import run_episode


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _in_order_makespan(durations: list[float], workers: int) -> float:
    """Finish time of ``durations`` handed in order to the first free of ``workers`` workers."""
    free = [0.0] * workers
    for duration in durations:
        heapq.heappush(free, heapq.heappop(free) + duration)
    return max(free)


def _bare_rollouts(config: CollectionConfig, episodes: int) -> tuple[float, float]:
    """Wall and CPU time [s] of the episodes, nothing recorded."""
    env = make_env(config)
    try:
        cpu = time.process_time()
        start = time.perf_counter()
        for attempt in range(episodes):
            seed = config.first_seed + attempt
            policy = build_policy(config.policy, env, seed)
            run_episode(env, policy, seed, preview=config.preview, max_steps=config.max_steps)
        return time.perf_counter() - start, time.process_time() - cpu
    finally:
        env.close()


def _same_datasets(root_a: Path, root_b: Path, dataset_id: str) -> bool:
    a, b = open_dataset(dataset_id, root_a), open_dataset(dataset_id, root_b)
    if a.total_episodes != b.total_episodes:
        return False
    for x, y in zip(a.iterate_episodes(), b.iterate_episodes(), strict=True):
        for key in x.observations:
            if not np.array_equal(x.observations[key], y.observations[key]):
                return False
        if not np.array_equal(x.actions, y.actions):
            return False
    return True


def _timed_runs(config: CollectionConfig, episodes: int, workers: int) -> dict[str, Any]:
    """Run bare, collect serially, run bare again, collect with ``workers``; time each.

    Returns
    -------
    dict
        ``bare`` (two (wall, CPU) pairs [s]), ``serial`` and ``parallel`` ((result, CPU [s])
        pairs; the parallel CPU counts the workers') and ``identical``.
    """
    tmp = Path(tempfile.mkdtemp(prefix="dpl_aug_bench_collect-"))
    dataset_id = "bench/collect-v0"
    common = {
        "episodes": episodes,
        "first_seed": config.first_seed,
        "env_id": config.env_id,
        "env_kwargs": dict(config.env_kwargs),
        "keep": "all",
        "max_steps": config.max_steps,
        "progress": False,
        "command": "dpl_aug_env.data.benchmark",
    }
    try:
        bare_1 = _bare_rollouts(config, episodes)
        cpu = time.process_time()
        serial = collect("expert", dataset_id, root=tmp / "serial", workers=1, **common)
        serial_cpu = time.process_time() - cpu
        bare_2 = _bare_rollouts(config, episodes)
        cpu, children = time.process_time(), _children_cpu()
        parallel = collect("expert", dataset_id, root=tmp / "parallel", workers=workers, **common)
        parallel_cpu = time.process_time() - cpu + _children_cpu() - children
        identical = _same_datasets(tmp / "serial", tmp / "parallel", dataset_id)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "bare": (bare_1, bare_2),
        "serial": (serial, serial_cpu),
        "parallel": (parallel, parallel_cpu),
        "identical": identical,
    }


def run_collect_benchmark(
    episodes: int = 8,
    workers: int = 2,
    first_seed: int = 5,
    image_size: int = 64,
    garment_resolution: int = 9,
    max_steps: int | None = None,
    env_id: str = DEFAULT_ENV_ID,
) -> dict[str, Any]:
    """Measure the collection overhead and the parallel speedup (see the module notes).

    Parameters
    ----------
    episodes : int
        Episodes per run (all kept: ``keep="all"``).
    workers : int
        Workers of the parallel run.
    first_seed : int
        Seed of the first episode (5 onwards: seeds the demonstrator solves, so the episodes
        have similar lengths and the workers stay busy).
    image_size, garment_resolution : int
        Env settings.
    max_steps : int, optional
        Cap on steps per episode.
    env_id : str
        Registered env id.

    Returns
    -------
    dict
        ``overhead``, ``overhead_cpu`` (fractions), ``speedup`` (x), ``parallel_cpu_overhead``,
        ``balance``, ``speedup_idle_estimate`` (see the module notes), ``identical`` (the
        parallel dataset equals the serial one), ``bare_s`` and ``bare_cpu_s`` (the two bare
        runs), ``collect_s``, ``collect_cpu_s``, ``parallel_s``, ``parallel_cpu_s``,
        ``rollout_s`` (time inside the rollouts of the serial collection), ``write_s`` (the
        rest: resampling, Minari writes, set-up), ``episode_s`` (per episode), ``episodes``,
        ``steps``, ``workers``, ``cpu_count``, ``load_average`` (1-minute, before and after)
        [times in s].
    """
    env_kwargs = {
        "obs_mode": "pixels",
        "image_size": image_size,
        "garment_resolution": garment_resolution,
    }
    config = CollectionConfig(
        policy="expert",
        env_id=env_id,
        env_kwargs=env_kwargs,
        keep="all",
        first_seed=first_seed,
        max_steps=max_steps,
    )
    load_before = os.getloadavg()[0]
    runs = _timed_runs(config, episodes, workers)
    (bare_1, bare_cpu_1), (bare_2, bare_cpu_2) = runs["bare"]
    serial, serial_cpu = runs["serial"]
    parallel, parallel_cpu = runs["parallel"]
    identical = runs["identical"]
    bare = 0.5 * (bare_1 + bare_2)
    bare_cpu = 0.5 * (bare_cpu_1 + bare_cpu_2)
    rollout = float(sum(serial.episode_wall_s))
    walls = list(serial.episode_wall_s)
    balance = sum(walls) / (workers * _in_order_makespan(walls, workers))
    cpu_overhead = parallel_cpu / serial_cpu - 1.0
    return {
        "overhead": serial.elapsed_s / bare - 1.0,
        "overhead_cpu": serial_cpu / bare_cpu - 1.0,
        "speedup": serial.elapsed_s / parallel.elapsed_s,
        "parallel_cpu_overhead": cpu_overhead,
        "balance": balance,
        "speedup_idle_estimate": workers * balance / (1.0 + cpu_overhead),
        "identical": identical,
        "bare_s": [bare_1, bare_2],
        "bare_cpu_s": [bare_cpu_1, bare_cpu_2],
        "collect_s": serial.elapsed_s,
        "collect_cpu_s": serial_cpu,
        "parallel_s": parallel.elapsed_s,
        "parallel_cpu_s": parallel_cpu,
        "rollout_s": rollout,
        "write_s": serial.elapsed_s - rollout,
        "episode_s": walls,
        "episodes": episodes,
        "steps": serial.dataset_steps,
        "workers": workers,
        "env_id": env_id,
        "first_seed": first_seed,
        "image_size": image_size,
        "garment_resolution": garment_resolution,
        "cpu_count": os.cpu_count(),
        "load_average": [load_before, os.getloadavg()[0]],
    }


def format_collect_benchmark(result: dict[str, Any]) -> str:
    """Return a one-paragraph summary of :func:`run_collect_benchmark`'s result."""
    bare = result["bare_s"]
    return (
        f"{result['episodes']} episodes ({result['steps']} steps): bare rollout "
        f"{bare[0]:.1f} s / {bare[1]:.1f} s, collection {result['collect_s']:.1f} s "
        f"(overhead {100 * result['overhead']:.1f} % wall, "
        f"{100 * result['overhead_cpu']:.1f} % CPU; writing {result['write_s']:.2f} s); "
        f"{result['workers']} workers {result['parallel_s']:.1f} s (speedup "
        f"{result['speedup']:.2f}x; extra CPU {100 * result['parallel_cpu_overhead']:.1f} %, "
        f"balance {result['balance']:.2f}, idle-core estimate "
        f"{result['speedup_idle_estimate']:.2f}x; datasets identical: {result['identical']}); "
        f"load average {result['load_average'][0]:.2f} -> {result['load_average'][1]:.2f} on "
        f"{result['cpu_count']} CPUs"
    )
