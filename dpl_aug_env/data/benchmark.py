"""Benchmark of the collector: overhead over a bare rollout, and the speedup of parallel workers.

Measured in one process, on the same episodes (the scripted demonstrator, seeds ``first_seed``
onwards, camera on): a bare rollout (the policy and ``env.step``, nothing recorded), a
collection with one worker (recording, resampling and Minari writes), the bare rollout again
(the two bare runs bracket the collection, so a change of machine load shows as their
difference), and a collection with ``workers`` processes. Overhead is the one-worker
collection's wall time over the mean bare time, minus one; the speedup is the one-worker
collection's wall time over the parallel one's (equal work, so it is the throughput ratio).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env.data.collect import (
    CollectionConfig,
    _act,
    _reset_policy,
    build_policy,
    collect,
    make_env,
)
from dpl_aug_env.data.store import open_dataset


def _bare_rollouts(config: CollectionConfig, episodes: int) -> float:
    env = make_env(config)
    try:
        limit = config.max_steps or env.spec.max_episode_steps or 400
        start = time.perf_counter()
        for attempt in range(episodes):
            seed = config.first_seed + attempt
            policy = build_policy(config.policy, env, seed)
            obs, _ = env.reset(seed=seed)
            _reset_policy(policy, seed)
            for _ in range(limit):
                obs, _, terminated, truncated, _ = env.step(_act(policy, obs, 1))
                if terminated or truncated:
                    break
        return time.perf_counter() - start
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


def run_collect_benchmark(
    episodes: int = 8,
    workers: int = 2,
    first_seed: int = 5,
    image_size: int = 64,
    garment_resolution: int = 9,
    max_steps: int | None = None,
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

    Returns
    -------
    dict
        ``overhead`` (fraction), ``speedup`` (x), ``identical`` (the parallel dataset equals the
        serial one), ``bare_s`` (the two bare runs), ``collect_s``, ``parallel_s``,
        ``rollout_s`` (time inside the rollouts of the serial collection), ``write_s`` (the
        rest: resampling, Minari writes, set-up), ``episodes``, ``steps``, ``workers``,
        ``cpu_count``, ``load_average`` (1-minute, before and after).
    """
    env_kwargs = {
        "obs_mode": "pixels",
        "image_size": image_size,
        "garment_resolution": garment_resolution,
    }
    config = CollectionConfig(
        policy="expert",
        env_kwargs=env_kwargs,
        keep="all",
        first_seed=first_seed,
        max_steps=max_steps,
    )
    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="dpl_aug_bench_collect-"))
    dataset_id = "bench/collect-v0"
    common = {
        "episodes": episodes,
        "first_seed": first_seed,
        "env_kwargs": env_kwargs,
        "keep": "all",
        "max_steps": max_steps,
        "progress": False,
        "command": "dpl_aug_env.data.benchmark",
    }
    try:
        bare_1 = _bare_rollouts(config, episodes)
        serial = collect("expert", dataset_id, root=tmp / "serial", workers=1, **common)
        bare_2 = _bare_rollouts(config, episodes)
        parallel = collect("expert", dataset_id, root=tmp / "parallel", workers=workers, **common)
        identical = _same_datasets(tmp / "serial", tmp / "parallel", dataset_id)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    bare = 0.5 * (bare_1 + bare_2)
    rollout = float(sum(serial.episode_wall_s))
    return {
        "overhead": serial.elapsed_s / bare - 1.0,
        "speedup": serial.elapsed_s / parallel.elapsed_s,
        "identical": identical,
        "bare_s": [bare_1, bare_2],
        "collect_s": serial.elapsed_s,
        "parallel_s": parallel.elapsed_s,
        "rollout_s": rollout,
        "write_s": serial.elapsed_s - rollout,
        "episodes": episodes,
        "steps": serial.dataset_steps,
        "workers": workers,
        "first_seed": first_seed,
        "image_size": image_size,
        "garment_resolution": garment_resolution,
        "cpu_count": os.cpu_count(),
        "load_average": [load_before, os.getloadavg()[0]],
    }


def format_collect_benchmark(result: dict[str, Any]) -> str:
    """One-paragraph summary of :func:`run_collect_benchmark`'s result."""
    bare = result["bare_s"]
    return (
        f"{result['episodes']} episodes ({result['steps']} steps): bare rollout "
        f"{bare[0]:.1f} s / {bare[1]:.1f} s, collection {result['collect_s']:.1f} s "
        f"(overhead {100 * result['overhead']:.1f} %; writing {result['write_s']:.2f} s); "
        f"{result['workers']} workers {result['parallel_s']:.1f} s (speedup "
        f"{result['speedup']:.2f}x, datasets identical: {result['identical']}); load average "
        f"{result['load_average'][0]:.2f} -> {result['load_average'][1]:.2f} on "
        f"{result['cpu_count']} CPUs"
    )
