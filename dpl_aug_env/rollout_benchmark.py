"""Speedup of parallel evaluation: the same episodes with 1 worker and with N, in one run.

:func:`run_workers_benchmark` evaluates a policy (:func:`dpl_aug_env.evaluation.evaluate`) on the
same seeds with ``workers=1``, then with ``workers=N`` (spawned processes, each building its own
env), then with 1 worker again: the two serial runs bracket the parallel one, so a change of
machine load shows as their difference. ``speedup`` is the mean serial wall time over the
parallel one (equal work: the throughput ratio, process start-up included); ``identical`` says
whether the parallel results equal the serial ones, episode by episode. The ratio needs N idle
cores; ``load_average`` says how busy they were.
"""

from __future__ import annotations

import os
import time
from typing import Any

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.validation import check_positive_int


def run_workers_benchmark(
    policy: str = "expert",
    episodes: int = 8,
    workers: int = 2,
    first_seed: int = 0,
    env_id: str = DEFAULT_ENV_ID,
) -> dict[str, Any]:
    """Measure the speedup of ``workers`` processes over one on the same evaluation.

    Parameters
    ----------
    policy : str
        A name of :data:`dpl_aug_env.policies.factory.POLICIES`.
    episodes : int
        Episodes per run (seeds ``first_seed ..``).
    workers : int
        Workers of the parallel run (>= 2).
    first_seed : int
        First seed.
    env_id : str
        Registered env id.

    Returns
    -------
    dict
        ``speedup``, ``serial_s`` (the two serial wall times [s]), ``parallel_s``,
        ``identical``, ``success_rate``, ``episodes``, ``workers``, ``policy``, ``env_id``,
        ``cpu_count``, ``load_average`` (before and after).
    """
    from dpl_aug_env.evaluation import evaluate

    check_positive_int(episodes, "episodes")
    if check_positive_int(workers, "workers") < 2:
        raise ValueError(f"workers must be >= 2 to compare with one worker, got {workers}")
    load_before = os.getloadavg()

    def timed(n: int) -> tuple[float, Any]:
        start = time.perf_counter()
        result = evaluate(policy, episodes, first_seed, progress=False, workers=n, env_id=env_id)
        return time.perf_counter() - start, result

    serial_a, reference = timed(1)
    parallel, result = timed(workers)
    serial_b, _ = timed(1)
    serial = 0.5 * (serial_a + serial_b)
    return {
        "speedup": serial / parallel,
        "serial_s": [serial_a, serial_b],
        "parallel_s": parallel,
        "identical": result.to_json() == reference.to_json(),
        "success_rate": reference.success_rate,
        "episodes": episodes,
        "workers": workers,
        "policy": policy,
        "env_id": env_id,
        "cpu_count": os.cpu_count(),
        "load_average": [list(load_before), list(os.getloadavg())],
    }


def format_workers_benchmark(result: dict[str, Any]) -> str:
    """One line: the speedup, the wall times and whether the results agree."""
    a, b = result["serial_s"]
    return (
        f"{result['workers']} workers: {result['speedup']:.2f}x the throughput of 1 "
        f"({result['episodes']} episodes of {result['policy']}: serial {a:.1f} s and {b:.1f} s, "
        f"parallel {result['parallel_s']:.1f} s); results identical: {result['identical']}"
    )


__all__ = ["format_workers_benchmark", "run_workers_benchmark"]
