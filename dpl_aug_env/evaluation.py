"""Roll out a policy in ``GarmentPickPlace`` and report success (with its interval) and task time.

Episodes run through :func:`dpl_aug_env.rollout.run_episode`, in this process or in
``workers`` processes, or as Ray tasks (:func:`dpl_aug_env.rollout.run_episodes`: the same
results either way),
on the bare env or through :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`
(:class:`~dpl_aug_env.playback.Playback`: a speed, a smoother and its preview).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.machine import cpu_kernels
from dpl_aug_env.playback import Playback
from dpl_aug_env.policies.factory import (
    PIXEL_POLICIES,
    POLICIES,
    REPLAY_SEED,
    NamedPolicy,
    make_policy,
)
from dpl_aug_env.policies.identity import checkpoint_identity, resolve_checkpoint
from dpl_aug_env.rollout import (
    EnvSpec,
    EpisodeObserver,
    Transition,
    check_backend,
    check_pixel_mode,
    check_workers,
    run_episode,
    run_episodes,
)
from dpl_aug_env.stats import format_rate, success_summary
from dpl_aug_env.validation import check_positive_int

STAGES: tuple[str, ...] = (
    "not_grasped",
    "grasped",
    "out_of_drum",
    "in_basket",
    "success",
)
"""How far an episode got, in order: the garment never held in both pads; held but never half
out of the drum; at least half out of the drum but never enough of it in the basket to succeed;
in the basket but never at rest and released (or released too late); the success."""

OUT_OF_DRUM_FRACTION = 0.5
"""Fraction of the cloth's vertices beyond the drum's mouth for the ``out_of_drum`` stage."""


@dataclass
class EpisodeResult:
    """One episode: seed, success, task time [s], step count, arm-washer contacts and stage.

    The task time is simulated: the time of success, or the episode's length without one.
    ``arm_washer_contact_ticks`` counts the control ticks (5 ms) that ended with the arm or the
    hand touching the washing machine (``info["arm_washer_contacts"]``; None for an env
    without that count). ``stage`` is the furthest of :data:`STAGES` the episode reached
    (None for an env whose info does not report the garment).
    """

    seed: int
    success: bool
    task_time_s: float
    steps: int
    arm_washer_contact_ticks: int | None = None
    stage: str | None = None


CONTROL_PERIOD_S = 0.005
"""The garment envs' control period [s] (``GarmentPickPlaceConfig.control_period``): the
resolution of every simulated time a result reports."""


def round_time(seconds: float | None, period: float = CONTROL_PERIOD_S) -> float | None:
    """Round a simulated time [s] to the control period, without float noise (NaN, None stay).

    >>> round_time(31.100000000006684)
    31.1
    >>> round_time(0.0126)
    0.015
    """
    if seconds is None or not math.isfinite(seconds):
        return seconds
    digits = max(0, -math.floor(math.log10(period))) + 1
    return round(round(seconds / period) * period, digits)


class StageObserver(EpisodeObserver):
    """Track the furthest of :data:`STAGES` short of success an episode reaches, from its infos.

    Reads ``is_grasped``, ``garment_out_of_drum`` and ``garment_in_basket`` (fractions of the
    cloth's vertices); ``in_basket_fraction`` is the env's success fraction.
    """

    def __init__(self, in_basket_fraction: float) -> None:
        self.in_basket_fraction = float(in_basket_fraction)
        self.level: int | None = None

    def on_reset(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        """Start at ``not_grasped`` (None when the info lacks the garment's terms)."""
        self.level = 0 if "is_grasped" in info else None

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Raise the stage to what this step's info shows."""
        if self.level is None:
            return
        info = transition.info
        if info.get("garment_in_basket", 0.0) >= self.in_basket_fraction:
            level = 3
        elif info.get("garment_out_of_drum", 0.0) >= OUT_OF_DRUM_FRACTION:
            level = 2
        elif info.get("is_grasped", False):
            level = 1
        else:
            level = 0
        self.level = max(self.level, level)

    def stage(self, success: bool) -> str | None:
        """Return the furthest stage reached (``success`` if the episode succeeded), or None."""
        if self.level is None:
            return None
        return "success" if success else STAGES[self.level]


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
    success_ci95 : list of float
        95 % Wilson interval of the success rate, ``[low, high]``.
    mean_task_time_s : float
        Mean simulated time to success over the successful episodes [s] (NaN if none).
    episode_results : list of EpisodeResult
        Per-episode outcomes.
    settings : dict
        ``env_id``, ``pixels``, ``checkpoint``, ``first_seed``.
    """

    policy: str
    episodes: int
    success_rate: float
    mean_task_time_s: float
    success_ci95: list[float] = field(default_factory=list)
    episode_results: list[EpisodeResult] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Return the JSON object: ``success_rate``, ``success_ci95``, ``mean_task_time_s``, ..."""
        mean = None if np.isnan(self.mean_task_time_s) else round_time(self.mean_task_time_s)
        contacts = [r.arm_washer_contact_ticks for r in self.episode_results]
        clean = None if None in contacts else sum(c == 0 for c in contacts)
        return {
            "policy": self.policy,
            "success_rate": self.success_rate,
            "success_ci95": list(self.success_ci95),
            "mean_task_time_s": mean,
            "episodes": self.episodes,
            "episodes_without_arm_washer_contact": clean,
            "stages": self.stage_counts(),
            **self.settings,
            "per_episode": [
                {**asdict(r), "task_time_s": round_time(r.task_time_s)}
                for r in self.episode_results
            ],
        }

    def stage_counts(self) -> dict[str, int] | None:
        """Episodes per furthest stage reached, in the order of :data:`STAGES` (None if unknown)."""
        stages = [r.stage for r in self.episode_results]
        if not stages or None in stages:
            return None
        return {name: stages.count(name) for name in STAGES}

    def summary(self) -> str:
        """Return the policy, its success rate and mean task time; where the failures stopped."""
        mean = self.mean_task_time_s
        line = (
            f"policy {self.policy}: success {format_rate(self.success_rate, self.success_ci95)} "
            f"over {self.episodes} episodes, mean task time "
            + ("n/a" if math.isnan(mean) else f"{mean:.2f} s")
        )
        counts = self.stage_counts()
        if counts is None or counts["success"] == self.episodes:
            return line
        failed = ", ".join(f"{name} {n}" for name, n in counts.items() if name != "success" and n)
        return f"{line}\nfailures by furthest stage: {failed}"


@dataclass(frozen=True)
class EvaluationTask:
    """One evaluation episode per seed (picklable: what a worker process runs).

    Attributes
    ----------
    env : EnvSpec
        The env.
    policy : NamedPolicy
        The policy.
    pixels : str
        One of :data:`dpl_aug_env.rollout.PIXEL_MODES`.
    max_steps : int or None
        Policy steps per episode at most (None: the env's own limit).
    smoothing : Playback or None
        The wrapper the episodes run through (None: the bare env).
    """

    env: EnvSpec
    policy: NamedPolicy
    pixels: str = "live"
    max_steps: int | None = None
    smoothing: Playback | None = None

    def make_env(self) -> gym.Env:
        """Build the env (inside the smoothing wrapper if there is one)."""
        env = self.env.make()
        return env if self.smoothing is None else self.smoothing.wrap(env)

    def env_key(self) -> str:
        """Identify the env and its wrapper."""
        return f"{self.env.key()} {self.smoothing!r}"

    def run(self, env: gym.Env, seed: int) -> EpisodeResult:
        """Run the episode of ``seed``."""
        # As in Table I, the policy is built on the env inside the wrapper: a replay records its
        # source demonstration there, one 10 Hz action per step.
        agent = self.policy(env if self.smoothing is None else env.env, seed)
        config = getattr(env.unwrapped, "config", None)
        stages = StageObserver(getattr(config, "success_fraction", 1.0))
        outcome = run_episode(
            env, agent, seed, pixels=self.pixels, max_steps=self.max_steps, observers=[stages]
        )
        contacts = outcome.final_info.get("arm_washer_contacts")
        success = bool(outcome.final_info["is_success"])
        return EpisodeResult(
            seed=seed,
            success=success,
            task_time_s=outcome.final_time_s,
            steps=outcome.steps,
            arm_washer_contact_ticks=None if contacts is None else int(contacts),
            stage=stages.stage(success),
        )


def evaluate(
    policy: str = "expert",
    episodes: int = 50,
    first_seed: int = 0,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    checkpoint: str | None = None,
    *,
    workers: int = 1,
    backend: str = "process",
    env_id: str = DEFAULT_ENV_ID,
    pixels: str = "live",
    replay_seed: int = REPLAY_SEED,
    max_steps: int | None = None,
    smoothing: Playback | None = None,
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
    workers : int
        Processes running episodes, or the CPUs of a local Ray instance (the results do not
        depend on it).
    backend : {"process", "ray"}
        Where the episodes run (:func:`dpl_aug_env.rollout.run_episodes`; the results do not
        depend on it).
    env_id : str
        Registered env id.
    pixels : str
        What a pixel policy sees (:data:`dpl_aug_env.rollout.PIXEL_MODES`).
    replay_seed : int
        Source seed of ``policy="replay"`` (the demonstration replayed on every seed).
    max_steps : int, optional
        Policy steps per episode at most (default: the env's limit); an episode cut short
        counts as a failure unless it succeeded by then.
    smoothing : Playback, optional
        Run the episodes through the speed-and-smoothing wrapper (default: the bare env, whose
        servo interpolates each 10 Hz target linearly).

    Raises
    ------
    ValueError
        Bad counts, an unknown policy, pixel mode or backend, a missing checkpoint, a
        checkpoint for a policy that has none, or ``backend="ray"`` without Ray.
    """
    check_positive_int(episodes, "episodes")
    if max_steps is not None:
        check_positive_int(max_steps, "max_steps")
    check_workers(workers)
    check_backend(backend)
    check_pixel_mode(pixels)
    spec = NamedPolicy(policy, resolve_checkpoint(checkpoint), replay_seed).validate(env_id)
    from tqdm import tqdm

    kwargs = {"obs_mode": "state", **(env_kwargs or {})}
    if policy in PIXEL_POLICIES and kwargs["obs_mode"] == "state":
        kwargs["obs_mode"] = "pixels"  # the policy sees the head camera
    task = EvaluationTask(EnvSpec(env_id, kwargs), spec, pixels, max_steps, smoothing)
    seeds = list(range(first_seed, first_seed + episodes))
    successes: list[bool] = []
    bar = tqdm(total=episodes, desc=f"evaluate {policy}", unit="ep", disable=not progress)

    def tick(result: EpisodeResult) -> None:
        successes.append(result.success)
        bar.update(1)
        bar.set_postfix(success=f"{np.mean(successes):.0%}")

    try:
        results = run_episodes(task, seeds, workers=workers, on_result=tick, backend=backend)
    finally:
        bar.close()
    times = [r.task_time_s for r in results if r.success]
    summary = success_summary([r.success for r in results])
    return EvaluationResult(
        policy=policy,
        episodes=len(results),
        success_rate=summary["success_rate"],
        success_ci95=summary["success_ci95"],
        mean_task_time_s=float(np.mean(times)) if times else float("nan"),
        episode_results=results,
        settings={
            "env_id": env_id,
            "pixels": pixels,
            **checkpoint_identity(spec.checkpoint),
            "first_seed": first_seed,
            "kernels": cpu_kernels(),
            **({"replay_seed": replay_seed} if policy == "replay" else {}),
            **({"max_steps": max_steps} if max_steps is not None else {}),
            **(smoothing.settings() if smoothing is not None else {}),
            **_appearance_setting(kwargs),
        },
    )


def _appearance_setting(env_kwargs: dict[str, Any]) -> dict[str, str]:
    """``{"appearance": NAME}`` when the episodes ran in a drawn room, else nothing."""
    if env_kwargs.get("appearance") in (None, "default"):
        return {}
    return {"appearance": getattr(env_kwargs["appearance"], "name", env_kwargs["appearance"])}


def _label(result: dict[str, Any]) -> str:
    parts = [str(result.get("policy", "?"))]
    if result.get("checkpoint"):
        parts.append(str(result["checkpoint"]))
    if result.get("pixels") not in (None, "live"):
        parts.append(f"pixels {result['pixels']}")
    if result.get("appearance"):
        parts.append(f"{result['appearance']} room")
    if result.get("smoother"):
        parts.append(f"{result['speed']:g}x {result['smoother']}")
    return ", ".join(parts)


def compare_results(first: dict[str, Any], second: dict[str, Any]) -> dict[str, Any]:
    """Pair two ``evaluate`` results (their ``--json``) on the seeds both ran.

    Parameters
    ----------
    first, second : dict
        :meth:`EvaluationResult.to_json` payloads (``per_episode`` with ``seed`` and
        ``success``).

    Returns
    -------
    dict
        ``seeds`` (the common seeds), ``first`` and ``second`` (``label``, ``success_rate``,
        ``success_ci95`` on those seeds) and ``paired``
        (:func:`dpl_aug_env.stats.paired_success_test`, with ``difference``, the second's
        success rate minus the first's, and ``difference_ci95``, its paired bootstrap interval,
        :func:`dpl_aug_env.stats.bootstrap_difference_interval`).

    Raises
    ------
    ValueError
        A payload without per-episode outcomes, results from different env ids, or no seed in
        common.
    """
    from dpl_aug_env.stats import bootstrap_difference_interval, paired_success_test

    outcomes = []
    for name, result in (("first", first), ("second", second)):
        episodes = result.get("per_episode") if isinstance(result, dict) else None
        if not isinstance(episodes, list) or not all(
            isinstance(e, dict) and "seed" in e and "success" in e for e in episodes
        ):
            raise ValueError(
                f"the {name} result is not an `evaluate --json` result "
                "(it needs per_episode entries with seed and success)"
            )
        outcomes.append({int(e["seed"]): bool(e["success"]) for e in episodes})
    env_ids = {first.get("env_id"), second.get("env_id")} - {None}
    if len(env_ids) > 1:
        raise ValueError(f"the results come from different envs: {sorted(env_ids)}")
    seeds = sorted(set(outcomes[0]) & set(outcomes[1]))
    if not seeds:
        raise ValueError("the two results have no seed in common")
    sides = {}
    for name, result, outcome in (("first", first, outcomes[0]), ("second", second, outcomes[1])):
        sides[name] = {"label": _label(result), **success_summary([outcome[s] for s in seeds])}
    a, b = [outcomes[0][s] for s in seeds], [outcomes[1][s] for s in seeds]
    paired = {**paired_success_test(a, b),
              "difference": sides["second"]["success_rate"] - sides["first"]["success_rate"],
              "difference_ci95": bootstrap_difference_interval(a, b)}  # fmt: skip
    return {"seeds": seeds, **sides, "paired": paired}


def format_comparison(comparison: dict[str, Any]) -> str:
    """Three lines: each result's success on the common seeds, then the paired test."""
    seeds, paired = comparison["seeds"], comparison["paired"]
    lines = [
        f"{name}: {side['label']}: {format_rate(side['success_rate'], side['success_ci95'])}"
        for name, side in (("A", comparison["first"]), ("B", comparison["second"]))
    ]
    lines.append(
        f"on {len(seeds)} common seeds ({seeds[0]}-{seeds[-1]}): both {paired['both']}, "
        f"A only {paired['first_only']}, B only {paired['second_only']}, neither "
        f"{paired['neither']}; exact McNemar p = {paired['p_value']:.2g}"
    )
    interval = paired.get("difference_ci95")
    span = "" if interval is None else f" [{100 * interval[0]:+.0f}, {100 * interval[1]:+.0f}]"
    lines.append(f"B - A: {100 * paired['difference']:+.0f} points{span} (paired bootstrap 95 %)")
    return "\n".join(lines)


__all__ = [
    "CONTROL_PERIOD_S",
    "PIXEL_POLICIES",
    "POLICIES",
    "EpisodeResult",
    "EvaluationResult",
    "EvaluationTask",
    "Playback",
    "compare_results",
    "evaluate",
    "format_comparison",
    "make_policy",
    "round_time",
]
