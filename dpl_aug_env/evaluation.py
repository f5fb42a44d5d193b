"""Roll out a policy in ``GarmentPickPlace`` and report success and task time."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

ENV_ID = "dpl_aug_env/GarmentPickPlace-v0"
POLICIES = ("expert", "expert-clean", "sarnn")
"""Policies :func:`make_policy` knows: the scripted demonstrator in its two styles, and the
SARNN policy (the packaged checkpoint, or ``checkpoint=``)."""
PIXEL_POLICIES = frozenset({"sarnn"})
"""Policies that see the head camera: :func:`evaluate` renders it for them."""


@dataclass
class EpisodeResult:
    """One episode: its seed, success, task time [s] (simulated) and step count."""

    seed: int
    success: bool
    task_time_s: float
    steps: int


@dataclass
class EvaluationResult:
    """Summary of an evaluation.

    Attributes
    ----------
    policy : str
        Policy name.
    episodes : int
        Number of episodes run.
    success_rate : float
        Fraction of episodes that ended with the garment at rest in the basket.
    mean_task_time_s : float
        Mean simulated time to success over the successful episodes [s] (NaN if none).
    episode_results : list of EpisodeResult
        Per-episode outcomes.
    """

    policy: str
    episodes: int
    success_rate: float
    mean_task_time_s: float
    episode_results: list[EpisodeResult] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object: ``success_rate``, ``mean_task_time_s``, ``episodes``, ..."""
        mean = None if np.isnan(self.mean_task_time_s) else self.mean_task_time_s
        return {
            "policy": self.policy,
            "success_rate": self.success_rate,
            "mean_task_time_s": mean,
            "episodes": self.episodes,
            "per_episode": [asdict(r) for r in self.episode_results],
        }


def make_policy(name: str, env: gym.Env, seed: int | None = None, checkpoint: str | None = None):
    """Return a policy object with ``reset()`` and ``act(obs)`` for ``env``.

    ``checkpoint`` (a path) selects the SARNN weights; default: the packaged checkpoint.

    Raises
    ------
    ValueError
        Unknown name; the message lists :data:`POLICIES`.
    """
    if name == "sarnn":
        from dpl_aug_env.policies import SARNNPolicy

        return SARNNPolicy(checkpoint)
    from dpl_aug_env.envs.expert import ScriptedDemonstrator

    if name == "expert":
        return ScriptedDemonstrator(env, style="human", seed=seed)
    if name == "expert-clean":
        return ScriptedDemonstrator(env, style="clean", seed=seed)
    raise ValueError(f"unknown policy {name!r}; known policies: {', '.join(POLICIES)}")


def run_episode(
    env: gym.Env,
    policy,
    seed: int,
    on_step: Callable[[gym.Env, dict, dict], None] | None = None,
    max_steps: int | None = None,
) -> EpisodeResult:
    """Run one episode to termination or truncation.

    Parameters
    ----------
    env : gymnasium.Env
        A ``GarmentPickPlace`` env (wrapped with its time limit).
    policy
        Has ``reset()`` (called after ``env.reset``) and ``act(obs)``.
    seed : int
        Seed of ``env.reset``.
    on_step : callable, optional
        Called as ``on_step(env, obs, info)`` after reset and after every step (e.g. to record
        a video).
    max_steps : int, optional
        Stop after this many steps; default: the env's registered limit (or 400).
    """
    obs, info = env.reset(seed=seed)
    policy.reset()
    if on_step is not None:
        on_step(env, obs, info)
    steps = 0
    limit = max_steps or (env.spec.max_episode_steps if env.spec else None) or 400
    while steps < limit:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
        if on_step is not None:
            on_step(env, obs, info)
        if terminated or truncated:
            break
    return EpisodeResult(
        seed=seed,
        success=bool(info["is_success"]),
        task_time_s=float(info["task_time"]),
        steps=steps,
    )


def evaluate(
    policy: str = "expert",
    episodes: int = 50,
    first_seed: int = 0,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    checkpoint: str | None = None,
) -> EvaluationResult:
    """Evaluate a policy over ``episodes`` seeds ``first_seed, first_seed + 1, ...``.

    Parameters
    ----------
    policy : str
        One of :data:`POLICIES`.
    episodes : int
        Number of episodes (>= 1).
    first_seed : int
        Seed of the first episode.
    progress : bool
        Show a progress bar.
    env_kwargs : dict, optional
        Passed to ``gym.make`` (``obs_mode`` becomes ``"pixels"`` for :data:`PIXEL_POLICIES`).
    checkpoint : str, optional
        SARNN checkpoint for ``policy="sarnn"`` (default: the packaged one).
    """
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; known policies: {', '.join(POLICIES)}")
    from tqdm import tqdm

    kwargs = {"obs_mode": "state", **(env_kwargs or {})}
    if policy in PIXEL_POLICIES and kwargs["obs_mode"] == "state":
        kwargs["obs_mode"] = "pixels"  # the policy sees the head camera
    env = gym.make(ENV_ID, **kwargs)
    results: list[EpisodeResult] = []
    bar = tqdm(total=episodes, desc=f"evaluate {policy}", unit="ep", disable=not progress)
    try:
        for seed in range(first_seed, first_seed + episodes):
            agent = make_policy(policy, env, seed=seed, checkpoint=checkpoint)
            results.append(run_episode(env, agent, seed))
            bar.update(1)
            bar.set_postfix(success=f"{np.mean([r.success for r in results]):.0%}")
    finally:
        bar.close()
        env.close()
    times = [r.task_time_s for r in results if r.success]
    return EvaluationResult(
        policy=policy,
        episodes=len(results),
        success_rate=float(np.mean([r.success for r in results])),
        mean_task_time_s=float(np.mean(times)) if times else float("nan"),
        episode_results=results,
    )
