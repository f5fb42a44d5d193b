"""The episode runner on Ray: the same episodes, seed by seed, as in this process and the pool.

The runs are on a local Ray instance of 2 CPUs, started once for the module. Ray is part of the
project's extras (``ray``, ``all``), so a missing Ray fails here rather than skipping.
"""

import json
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import pytest

from dpl_aug_env._jsonio import json_ready
from dpl_aug_env.evaluation import EvaluationTask, evaluate
from dpl_aug_env.policies.factory import NamedPolicy
from dpl_aug_env.rollout import RAY_INSTALL_HINT, EnvSpec, run_episodes
from dpl_aug_env.table1 import Condition, run_table1

TIMING_KEYS = {"tick_time_median_s", "tick_time_p99_s"}
"""Wall-clock figures of Table I: they differ from run to run."""
SEEDS = 3
"""Episodes per run: more than the 2 workers, so a worker's env serves a second seed."""


@pytest.fixture(scope="module")
def local_ray():
    """Start a local Ray instance of 2 CPUs for the module (without Ray: fail, naming the extra)."""
    try:
        import ray
    except ImportError:
        pytest.fail(f"Ray is not installed ({RAY_INSTALL_HINT})", pytrace=False)
    started = not ray.is_initialized()
    if started:
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning")
    yield ray
    if started:
        ray.shutdown()


def _episodes(**kwargs):
    result = evaluate("expert", episodes=SEEDS, progress=False, max_steps=60, **kwargs)
    return [json.dumps(asdict(episode)) for episode in result.episode_results], result.to_json()


@pytest.mark.slow
def test_evaluate_on_ray_gives_the_episodes_of_the_pool_and_of_one_process(local_ray):
    on_ray, ray_json = _episodes(workers=2, backend="ray")
    in_pool, pool_json = _episodes(workers=2, backend="process")
    serial, serial_json = _episodes(workers=1)
    assert [json.loads(e)["seed"] for e in on_ray] == list(range(SEEDS))
    for seed, (ours, pool, one) in enumerate(zip(on_ray, in_pool, serial, strict=True)):
        assert ours == pool == one, f"seed {seed}"
    assert ray_json == pool_json == serial_json


def _table(backend):
    result, traces = run_table1(
        "expert",
        episodes=SEEDS,
        conditions=[Condition("linear", 2.0), Condition("minjerk", 2.0)],
        progress=False,
        max_steps=12,
        workers=2,
        backend=backend,
    )
    for row in result["conditions"]:
        for key in TIMING_KEYS:
            row.pop(key)
            for episode in row["per_episode"]:
                episode.pop(key)
    return json_ready(result), traces


@pytest.mark.slow
def test_table1_on_ray_gives_the_rows_of_the_pool(local_ray):
    on_ray, ray_traces = _table("ray")
    in_pool, pool_traces = _table("process")
    for ours, theirs in zip(on_ray["conditions"], in_pool["conditions"], strict=True):
        for seed, (a, b) in enumerate(zip(ours["per_episode"], theirs["per_episode"], strict=True)):
            assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True), seed
    assert json.dumps(on_ray, sort_keys=True) == json.dumps(in_pool, sort_keys=True)
    for label in ("linear 2x", "minjerk 2x"):
        np.testing.assert_array_equal(
            ray_traces[label]["log"]["position"], pool_traces[label]["log"]["position"]
        )


def test_results_arrive_in_seed_order_and_through_on_result(local_ray):
    task = EvaluationTask(EnvSpec(kwargs={"obs_mode": "state"}), NamedPolicy("expert"), max_steps=2)
    seen = []
    results = run_episodes(task, [5, 2, 9], workers=2, on_result=seen.append, backend="ray")
    assert [r.seed for r in results] == [5, 2, 9]
    assert sorted(r.seed for r in seen) == [2, 5, 9]


@pytest.mark.parametrize("backend", ["ray", "process"])
def test_an_episode_error_names_its_seed(local_ray, backend):
    task = EvaluationTask(EnvSpec("dpl_aug_env/NoSuchEnv-v0"), NamedPolicy("expert"))
    with pytest.raises(gym.error.Error, match=r"the episode of seed [78] failed: .*NoSuchEnv"):
        run_episodes(task, [7, 8], workers=2, backend=backend)


def test_an_unknown_backend_is_refused_with_the_known_ones():
    task = EvaluationTask(EnvSpec(), NamedPolicy("expert"))
    with pytest.raises(ValueError, match="backend must be one of process, ray, got 'dask'"):
        run_episodes(task, [0], backend="dask")
    with pytest.raises(ValueError, match="backend must be one of process, ray"):
        evaluate("expert", episodes=1, progress=False, backend="dask")
    with pytest.raises(ValueError, match="backend must be one of process, ray"):
        run_table1("expert", episodes=1, progress=False, backend="dask")


def test_ray_missing_gives_the_install_hint(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "ray", None)  # import ray raises ImportError
    task = EvaluationTask(EnvSpec(), NamedPolicy("expert"))
    with pytest.raises(ValueError, match=r"needs Ray: pip install 'dpl-aug-env\[ray\]'"):
        run_episodes(task, [0], backend="ray")
