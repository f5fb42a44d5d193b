"""The MPC on every QP backend with the policy in the loop, and whether the backend matters.

``dpl-aug bench mpc`` times the backends on recorded streams. Here each backend runs the MPC
closed loop, the policy reacting to what the arm did, on the same seeds; per seed, the episode
of every backend is compared with the reference backend's (daqp's): the largest difference of
their setpoints over the first :data:`DEPARTURE_WINDOW_S` seconds, and whether the outcome
differs. Per backend and speed: success, fallbacks, solver errors and warnings, and the tick
time's median, p99 and share over the control period (can it run in real time).

One :class:`BackendTask` runs every backend on one seed in one process, one after the other,
so that the departures are computed where the setpoints are (the episodes keep only figures).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.evaluation import CONTROL_PERIOD_S
from dpl_aug_env.playback import MPC_PREVIEW
from dpl_aug_env.policies.factory import PIXEL_POLICIES, NamedPolicy
from dpl_aug_env.policies.identity import checkpoint_identity, resolve_checkpoint
from dpl_aug_env.rollout import (
    EnvSpec,
    check_backend,
    check_workers,
    run_episodes,
    task_fingerprint,
)
from dpl_aug_env.table1 import Condition, _condition_row, _episode_row, run_episode_motion
from dpl_aug_env.validation import check_positive_int, check_speed

REFERENCE_SOLVER = "daqp"
"""The backend every other one is compared with (dense, active-set, the MPC's default)."""
DEPARTURE_WINDOW_S = 2.0
"""Simulated time from the start over which setpoints are compared [s]."""


def default_solvers() -> list[str]:
    """Return the installed qpsolvers backends, the reference first."""
    from dpl_aug_env.smoothing.mpc import installed_backends

    installed = installed_backends()
    return sorted(installed, key=lambda name: (name != REFERENCE_SOLVER, name))


def backend_condition(
    speed: float, solver: str, options: Mapping[str, Any] | None = None
) -> Condition:
    """Return the MPC condition of one backend, with that backend's own ``solver_options``."""
    extra = {"solver_options": dict(options)} if options else {}
    return Condition("mpc", speed, options={"solver": solver, **extra})


@dataclass(frozen=True)
class BackendTask:
    """Every backend's episode on one seed (picklable: what a worker runs per seed).

    Attributes
    ----------
    speed : float
        Speed multiplier.
    solvers : tuple of str
        Backends, the first the reference.
    policy : callable
        ``policy(env, seed)`` returns the policy of one episode.
    env : EnvSpec
        The env under the wrapper.
    preview : int
        Waypoints per wrapper step (the MPC's reference).
    max_steps : int, optional
        Policy steps per episode at most.
    solver_options : dict
        Options of single backends, ``{solver: {option: value}}`` (e.g. a time limit).
    """

    speed: float
    solvers: tuple[str, ...]
    policy: Callable[[gym.Env, int], Any]
    env: EnvSpec
    preview: int = MPC_PREVIEW
    max_steps: int | None = None
    solver_options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def make_env(self) -> gym.Env:
        """Build the bare env; each backend's episode wraps it anew."""
        return self.env.make()

    def env_key(self) -> str:
        """Identify the env (the wrappers are made per episode)."""
        return self.env.key()

    def run(self, env: gym.Env, seed: int) -> dict[str, Any]:
        """Run the seed on every backend; return ``{"seed", "episodes": {solver: row}}``."""
        rows, heads = {}, {}
        for solver in self.solvers:
            condition = backend_condition(self.speed, solver, self.solver_options.get(solver))
            wrapper = condition.playback(self.preview).wrap(env, record_ticks=True)
            outcome = run_episode_motion(
                wrapper, self.policy(env, seed), seed, max_steps=self.max_steps
            )
            row = _episode_row(condition, wrapper, outcome, seed, keep=False)
            times = wrapper.smoother.stats["solve_time"]
            stats = wrapper.smoother.stats_summary()
            row["ticks_over_period"] = float(np.mean(times > wrapper.control_period))
            row["solver_errors"] = int(stats.get("solver_errors", 0))
            row["solver_warnings"] = int(stats.get("solver_warnings", 0))
            heads[solver] = _head(outcome["log"], wrapper.control_period)
            rows[solver] = row
        reference = self.solvers[0]
        for solver, row in rows.items():
            n = min(len(heads[solver]), len(heads[reference]))
            gap = np.abs(heads[solver][:n] - heads[reference][:n])
            row["departure_rad"] = float(gap.max()) if n else 0.0
            row["outcome_differs"] = bool(row["success"] != rows[reference]["success"])
        return {"seed": int(seed), "episodes": rows}


def _head(log: dict[str, np.ndarray], control_period: float) -> np.ndarray:
    """Return the setpoints of the first :data:`DEPARTURE_WINDOW_S` seconds, (T, 8) [rad]."""
    ticks = round(DEPARTURE_WINDOW_S / control_period)
    return np.asarray(log["setpoint_position"])[:ticks]


def _settings(
    env_id: str,
    policy: str,
    checkpoint: str | None,
    seeds: list[int],
    speeds: list[float],
    solvers: list[str],
    preview: int,
    env_kwargs: dict[str, Any],
    solver_options: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    """Return the settings a result is resumed on."""
    return {
        "env_id": env_id,
        "policy": policy,
        "checkpoint": checkpoint,
        "seeds": seeds,
        "speeds": speeds,
        "solvers": solvers,
        **({"solver_options": solver_options} if solver_options else {}),
        "preview": preview,
        "env_kwargs": dict(env_kwargs),
        "departure_window_s": DEPARTURE_WINDOW_S,
        "task_fingerprint": task_fingerprint(env_id, seeds[0], env_kwargs),
    }


def _reused(previous: dict[str, Any] | None, settings: dict[str, Any]) -> dict[str, Any]:
    """Return the finished seeds of an earlier result made with the same settings.

    Raises
    ------
    ValueError
        The earlier result was made with other settings.
    """
    if previous is None:
        return {}
    if previous.get("settings") != settings:
        raise ValueError(
            f"the earlier result was made with other settings ({previous.get('settings')}); "
            f"these are {settings}: pass --overwrite, or choose another output"
        )
    return copy.deepcopy(previous.get("seeds_done") or {})


def run_backend_comparison(
    policy: str = "sarnn",
    speeds: Sequence[float] = (2.0, 4.0),
    solvers: Sequence[str] | None = None,
    episodes: int = 20,
    first_seed: int = 0,
    *,
    preview: int = MPC_PREVIEW,
    checkpoint: str | None = None,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
    workers: int = 1,
    backend: str = "process",
    previous: dict[str, Any] | None = None,
    on_seed: Callable[[dict[str, Any]], None] | None = None,
    progress: bool = True,
    solver_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Run the MPC on every backend at every speed on the same seeds.

    Parameters
    ----------
    policy : str
        A name of :data:`dpl_aug_env.policies.factory.POLICIES`.
    speeds : sequence of float
        Speed multipliers.
    solvers : sequence of str, optional
        qpsolvers backends, the first the reference (default: :func:`default_solvers`).
    episodes, first_seed : int
        Seeds ``first_seed .. first_seed + episodes - 1``.
    preview : int
        Waypoints per wrapper step.
    checkpoint : str, optional
        SARNN weights (default: the env's packaged checkpoint).
    env_id : str
        Registered env id.
    env_kwargs : dict, optional
        Passed to ``gym.make``.
    max_steps : int, optional
        Policy steps per episode at most.
    workers : int
        Processes (or Ray CPUs) running seeds; the result does not depend on it.
    backend : {"process", "ray"}
        Where the seeds run (:func:`~dpl_aug_env.rollout.run_episodes`).
    previous : dict, optional
        An earlier (partial) result: its finished seeds are reused when its settings match.
    on_seed : callable, optional
        Called with the result so far after each seed (to save it).
    progress : bool
        Show a progress bar.
    solver_options : mapping, optional
        Options of single backends, ``{solver: {option: value}}``, passed to that backend only
        (as the MPC's ``solver_options``).

    Returns
    -------
    dict
        JSON-ready: ``settings``, ``seeds_done`` (the episodes, by speed and seed),
        ``backends`` (one row per speed and backend: :func:`backend_rows`).

    Raises
    ------
    ValueError
        Bad counts, an unknown backend (with the install hint), a reused result made with
        other settings.
    """
    from tqdm import tqdm

    check_positive_int(episodes, "episodes")
    check_workers(workers)
    check_backend(backend)
    solvers = list(solvers) if solvers else default_solvers()
    _check_solvers(solvers)
    options = {name: dict(value) for name, value in (solver_options or {}).items()}
    unknown = set(options) - set(solvers)
    if unknown:
        raise ValueError(f"solver options for backends not run: {sorted(unknown)}; run {solvers}")
    factory = NamedPolicy(policy, resolve_checkpoint(checkpoint)).validate(env_id)
    kwargs = {"obs_mode": "pixels" if policy in PIXEL_POLICIES else "state", **(env_kwargs or {})}
    seeds = list(range(first_seed, first_seed + episodes))
    speeds = [check_speed(s) for s in speeds]
    settings = _settings(
        env_id, policy, checkpoint, seeds, speeds, solvers, preview, kwargs, options
    )
    done = _reused(previous, settings)
    bar = tqdm(total=len(speeds) * episodes, desc="backends", unit="seed", disable=not progress)

    def result() -> dict[str, Any]:
        return {
            "policy": policy,
            **checkpoint_identity(factory.checkpoint),
            "settings": settings,
            "control_period_s": CONTROL_PERIOD_S,
            "backends": backend_rows(done, speeds, solvers, options),
            "seeds_done": done,
        }

    try:
        for speed in speeds:
            key = f"{speed:g}x"
            finished = done.setdefault(key, {})
            todo = [s for s in seeds if str(s) not in finished]
            bar.update(episodes - len(todo))
            task = BackendTask(speed, tuple(solvers), factory, EnvSpec(env_id, kwargs),
                               preview, max_steps, options)  # fmt: skip

            def store(out: dict[str, Any], finished: dict[str, Any] = finished) -> None:
                finished[str(out["seed"])] = out["episodes"]
                bar.update(1)
                if on_seed is not None:
                    on_seed(result())

            run_episodes(task, todo, workers=workers, on_result=store, backend=backend)
    finally:
        bar.close()
    return result()


def _check_solvers(solvers: list[str]) -> None:
    from dpl_aug_env.smoothing.mpc import installed_backends

    missing = [s for s in solvers if s not in installed_backends()]
    if missing:
        raise ValueError(
            f"QP backends not installed: {missing}; installed: {installed_backends()} "
            "(pip install 'dpl-aug-env[solvers]' installs the package's set)"
        )
    if len(set(solvers)) != len(solvers):
        raise ValueError(f"each backend once, got {solvers}")


def backend_rows(
    done: dict[str, dict[str, dict[str, Any]]],
    speeds: Sequence[float],
    solvers: Sequence[str],
    solver_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Aggregate the finished seeds into one row per speed and backend.

    Each row: :func:`dpl_aug_env.table1` condition figures (success with its Wilson interval,
    tick times, fallbacks, motion metrics) over the seeds done, and ``departure_max_rad`` /
    ``departure_median_rad`` (the largest setpoint difference from the reference backend over
    the first :data:`DEPARTURE_WINDOW_S` s, over seeds), ``outcome_differs`` (seeds whose
    success differs from the reference's), ``solver_errors``, ``solver_warnings`` and
    ``ticks_over_period`` (share of ticks slower than the control period, over all ticks).
    """
    rows = []
    for speed in speeds:
        by_seed = done.get(f"{speed:g}x", {})
        seeds = sorted(by_seed, key=int)
        for solver in solvers:
            episodes = [copy.deepcopy(by_seed[s][solver]) for s in seeds]
            if not episodes:
                continue
            extra = {
                "departure_max_rad": max(e["departure_rad"] for e in episodes),
                "departure_median_rad": float(np.median([e["departure_rad"] for e in episodes])),
                "outcome_differs": int(sum(e["outcome_differs"] for e in episodes)),
                "solver_errors": int(sum(e["solver_errors"] for e in episodes)),
                "solver_warnings": int(sum(e["solver_warnings"] for e in episodes)),
                "ticks_over_period": float(np.mean([e["ticks_over_period"] for e in episodes])),
            }
            condition = backend_condition(speed, solver, (solver_options or {}).get(solver))
            row = _condition_row(condition, episodes)
            row.pop("per_episode")
            rows.append({**row, **extra})
    return rows


def format_backends(result: dict[str, Any]) -> str:
    """Return the rows as a Markdown table."""
    reference = result["settings"]["solvers"][0]
    lines = [
        f"| speed | backend | success [95 % CI] | outcome ≠ {reference} | setpoint departure "
        f"over the first {DEPARTURE_WINDOW_S:g} s, max / median [rad] | fallbacks | solver "
        "errors | tick median / p99 [µs] | ticks > 5 ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in result["backends"]:
        low, high = row["success_ci95"]
        lines.append(
            f"| {row['speed']:g}x | {row['solver']} | {row['success_rate']:.0%} "
            f"[{low:.0%}, {high:.0%}] | {row['outcome_differs']}/{row['episodes']} | "
            f"{row['departure_max_rad']:.2e} / {row['departure_median_rad']:.2e} | "
            f"{row['fallbacks']} | {row['solver_errors']} | "
            f"{1e6 * row['tick_time_median_s']:.0f} / {1e6 * row['tick_time_p99_s']:.0f} | "
            f"{row['ticks_over_period']:.2%} |"
        )
    return "\n".join(lines)


__all__ = [
    "DEPARTURE_WINDOW_S",
    "REFERENCE_SOLVER",
    "BackendTask",
    "backend_condition",
    "backend_rows",
    "default_solvers",
    "format_backends",
    "run_backend_comparison",
]
