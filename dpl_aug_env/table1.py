"""The paper's Table I: how smooth a sped-up motion is under each smoother.

A policy's 10 Hz waypoints are executed through :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`
under several conditions (smoother, speed, MPC joint set) on the same seeds, and the measured
joint motion of each episode goes through :func:`dpl_aug_env.metrics.motion_metrics`.

Protocol of one episode (:func:`run_episode_motion`):

1. ``env.reset(seed)``; the policy is reset (the scripted demonstrator plans from the settled
   garment, seeded with the same seed, so every condition sees the same waypoints).
2. Each wrapper step takes the policy's next waypoint, or with ``preview = P > 1`` the next P
   waypoints (:meth:`~dpl_aug_env.envs.expert.ScriptedDemonstrator.reference`), the reference the
   MPC tracks over its horizon.
3. The *motion window* is the policy's plan: the steps until ``policy.done``. After it the last
   waypoint is held until the task succeeds or the time limit ends the episode, so that success
   has time to settle. A policy without a plan (a learned one) has no end of its own: its window
   is the task, from the start to the step that succeeds (the env terminates there), or the
   whole episode when it fails; a sped-up and a natively fast run are compared over the same
   phase of the task, not over the idle time left until the time limit.
4. Metrics are over the motion window, on the measured joint angles at the control period (5 ms),
   for the MPC joints of the condition and for all 8 joints. Tracking RMSE is against the linear
   interpolation of the waypoints at the executed speed (the reference track the smoothers see).
   Success is ``info["is_success"]`` at any step; task time is the simulated time of the first
   success [s].

Aggregates are means over episodes (each episode weighs the same); success rate is over all
episodes, task time over the successful ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env._jsonio import json_ready
from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID
from dpl_aug_env.evaluation import CONTROL_PERIOD_S, round_time
from dpl_aug_env.metrics import motion_metrics
from dpl_aug_env.playback import MPC_PREVIEW, Playback
from dpl_aug_env.policies.factory import PIXEL_POLICIES, NamedPolicy
from dpl_aug_env.policies.identity import checkpoint_identity, resolve_checkpoint
from dpl_aug_env.robot import N_ARM_JOINTS, PAPER_MPC_JOINTS
from dpl_aug_env.rollout import (
    EnvSpec,
    EpisodeObserver,
    Transition,
    check_backend,
    check_pixel_mode,
    check_workers,
    run_episode,
    run_episodes,
    task_fingerprint,
)
from dpl_aug_env.smoothing.base import ReferenceTrack
from dpl_aug_env.stats import (
    bootstrap_ratio_interval,
    format_rate,
    paired_success_test,
    success_summary,
)
from dpl_aug_env.validation import check_positive_int
from dpl_aug_env.wrappers import SpeedSmoothingWrapper, stack_tick_logs

METRIC_KEYS = (
    "mean_abs_vel",
    "mean_abs_acc",
    "mean_abs_jerk",
    "peak_abs_acc",
    "peak_abs_jerk",
    "sparc",
    "ldlj",
    "tracking_rmse",
)
"""Motion metrics averaged over episodes in each condition (see :mod:`dpl_aug_env.metrics`)."""

SPARC_WAYPOINT_CUTOFF = 2.0
"""``sparc_waypoint`` is SPARC with its cut-off at this multiple of the waypoint rate at the
speed (20 Hz at 1x, 40 Hz at 2x for a 10 Hz policy): the standard 10 Hz cut-off
(:data:`~dpl_aug_env.metrics.SPARC_CUTOFF_HZ`) cannot see the steps between waypoints that
arrive at 20 Hz."""


@dataclass(frozen=True)
class Condition:
    """One row of the table.

    Attributes
    ----------
    smoother : str
        Smoother name (:func:`dpl_aug_env.smoothing.list_smoothers`).
    speed : float
        Speed multiplier s [-].
    mpc_joints : tuple of int or None
        For ``mpc``: the joints it smooths (the others follow linear interpolation); None: all.
    options : dict
        Further smoother options (e.g. weights).
    """

    smoother: str
    speed: float
    mpc_joints: tuple[int, ...] | None = None
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """A short name, e.g. ``mpc[0-4] 2x``."""
        name = self.smoother
        if self.smoother == "mpc" and self.mpc_joints is not None:
            joints = self.mpc_joints
            if joints == tuple(range(joints[0], joints[-1] + 1)):
                name += f"[{joints[0]}-{joints[-1]}]"
            else:
                name += "[" + ",".join(map(str, joints)) + "]"
        return f"{name} {self.speed:g}x"

    @property
    def metric_joints(self) -> tuple[int, ...]:
        """The joints whose motion the condition's headline metrics cover."""
        if self.smoother == "mpc" and self.mpc_joints is not None:
            return self.mpc_joints
        return tuple(range(N_ARM_JOINTS))

    def smoother_options(self) -> dict[str, Any]:
        """Keyword arguments for the wrapper's smoother."""
        options = dict(self.options)
        if self.smoother == "mpc" and self.mpc_joints is not None:
            options["mpc_joints"] = list(self.mpc_joints)
        return options

    def playback(self, preview: int) -> Playback:
        """Return the condition's speed, smoother and options with ``preview`` waypoints."""
        return Playback(self.speed, self.smoother, preview, self.smoother_options())


def default_conditions(speeds: Sequence[float] = (1.0, 2.0)) -> list[Condition]:
    """Return the paper's four conditions, its 5-joint MPC and the other smoothers per speed."""
    rows: list[Condition] = []
    for speed in speeds:
        rows += [
            Condition("linear", speed),
            Condition("mpc", speed),
            Condition("mpc", speed, mpc_joints=PAPER_MPC_JOINTS),
        ]
    for speed in speeds:
        rows += [Condition(name, speed) for name in ("zoh", "minjerk", "ruckig")]
    return rows


CONDITION_NAMES = ("linear", "mpc", "mpc5", "zoh", "minjerk", "ruckig")
"""Names :func:`select_conditions` accepts; ``mpc5`` is the MPC on joints 0-4 (the paper's)."""


def select_conditions(
    speeds: Sequence[float], names: Sequence[str] | None = None
) -> list[Condition]:
    """Return :func:`default_conditions` restricted to ``names``, linear always included.

    Parameters
    ----------
    speeds : sequence of float
        Speed multipliers.
    names : sequence of str, optional
        Subset of :data:`CONDITION_NAMES`; all of them by default.

    Raises
    ------
    ValueError
        For a name outside :data:`CONDITION_NAMES` (the message lists them).
    """
    conditions = default_conditions(speeds)
    if not names:
        return conditions
    unknown = set(names) - set(CONDITION_NAMES)
    if unknown:
        raise ValueError(
            f"unknown smoothers {sorted(unknown)}; choose from {', '.join(CONDITION_NAMES)}"
        )
    wanted = set(names) | {"linear"}

    def name(c: Condition) -> str:
        return "mpc5" if c.smoother == "mpc" and c.mpc_joints is not None else c.smoother

    return [c for c in conditions if name(c) in wanted]


def with_mpc_options(conditions: Sequence[Condition], options: dict[str, Any]) -> list[Condition]:
    """Return ``conditions`` with ``options`` added to every ``mpc`` condition's smoother options.

    Raises
    ------
    ValueError
        If the MPC smoother does not take one of the options or a value (from
        :func:`dpl_aug_env.smoothing.make_smoother`, which names it).
    """
    from dpl_aug_env.smoothing import make_smoother

    make_smoother("mpc", n_joints=N_ARM_JOINTS, **options)  # checked before any episode runs
    return [
        replace(c, options={**c.options, **options}) if c.smoother == "mpc" else c
        for c in conditions
    ]


def _reference_at(
    times: np.ndarray, start: np.ndarray, waypoints: np.ndarray, period: float, dt: float
):
    """Sample the smoothers' linear reference track through ``start`` (t=0) and the waypoints.

    ``period`` is the waypoint period, ``dt`` the control period [s]; ``times`` [s] after t=0.
    """
    track = ReferenceTrack(start.shape[0], dt)
    track.reset(np.asarray(start, dtype=np.float64))
    track.set(np.asarray(waypoints, dtype=np.float64), period)
    return track.sample(np.asarray(times, dtype=np.float64), "linear")[0]


class MotionWindow(EpisodeObserver):
    """Records an episode's motion window by the module's protocol (its step 3).

    Parameters
    ----------
    policy
        The episode's policy; with a ``done`` attribute, the window is its plan.
    """

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.has_plan = hasattr(policy, "done")
        self.logs: list[dict[str, np.ndarray]] = []
        self.waypoints: list[np.ndarray] = []
        self.window_steps: int | None = None
        self.success = False
        self.start: np.ndarray | None = None

    def on_reset(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        """Note the setpoint the reference starts from."""
        self.start = np.array(env.base_env.setpoint[0], dtype=np.float64)

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Keep the step's waypoint and, inside the window, its tick log."""
        action = np.asarray(transition.action, dtype=np.float64)
        self.waypoints.append(
            action[0, :N_ARM_JOINTS] if action.ndim == 2 else action[:N_ARM_JOINTS]
        )
        info = transition.info
        if self.window_steps is None:
            self.logs.append(info["ticks"])
        if info["is_success"]:
            self.success = True
        if self.window_steps is None:
            ended = self.policy.done if self.has_plan else transition.terminated
            if ended:
                self.window_steps = transition.step

    def stop(self, transition: Transition) -> bool:
        """End the episode once the window is over and the task succeeded (or terminated)."""
        if self.window_steps is None:
            return False
        return self.success or transition.terminated


def run_episode_motion(
    wrapper: SpeedSmoothingWrapper,
    policy: Any,
    seed: int,
    max_steps: int | None = None,
    pixels: str = "live",
) -> dict[str, Any]:
    """Run one episode by the module's protocol; return the dense log and the outcome.

    Parameters
    ----------
    wrapper : SpeedSmoothingWrapper
        Over a ``GarmentPickPlace`` env; its ``preview`` sets how many waypoints each step takes.
    policy
        Has ``reset(seed=...)`` or ``reset()``, ``act(obs)``; for ``preview = P > 1``,
        ``reference(obs, P, advance=True)`` (the next P waypoints, moving on by one step);
        optionally ``done`` (the end of its plan; without it the window ends at success).
    seed : int
        Seed of the env's reset and the policy's reset.
    max_steps : int, optional
        Step limit; default the wrapper's ``max_episode_steps``.
    pixels : str
        What a pixel policy sees (:data:`~dpl_aug_env.rollout.PIXEL_MODES`, as in
        :func:`~dpl_aug_env.rollout.run_episode`): the live camera, or a frozen or another
        seed's reset frame, the baselines that show whether the policy uses its camera.

    Returns
    -------
    dict
        ``log`` (stacked tick log of the motion window), ``reference`` (T, 8) [rad],
        ``window_steps``, ``steps``, ``success``, ``task_time_s`` (NaN without success),
        ``smoother_stats``.
    """
    window = MotionWindow(policy)
    outcome = run_episode(
        wrapper,
        policy,
        seed,
        max_steps=max_steps,
        observers=[window],
        stop=window.stop,
        pixels=pixels,
    )
    window_steps = window.window_steps if window.window_steps is not None else outcome.steps
    log = stack_tick_logs(window.logs[:window_steps])
    elapsed = log["time"] - (log["time"][0] - wrapper.control_period)
    reference = _reference_at(
        elapsed,
        window.start,
        np.asarray(window.waypoints[:window_steps]),
        wrapper.waypoint_period,
        wrapper.control_period,
    )
    return {
        "log": log,
        "reference": reference,
        "window_steps": window_steps,
        "steps": outcome.steps,
        "success": outcome.success,
        "task_time_s": outcome.task_time_s,
        "smoother_stats": wrapper.smoother.stats_summary(),
    }


def limit_exceedance(
    setpoint_position: np.ndarray, dt: float, limits: Any, tolerance: float = 1e-6
) -> dict[str, float]:
    """Fraction of ticks whose commanded motion exceeds the arm's velocity or acceleration limit.

    Parameters
    ----------
    setpoint_position : numpy.ndarray
        Setpoint angles sent to the servo, (T, 8) [rad], every ``dt`` seconds.
    dt : float
        Control period [s].
    limits
        Has ``velocity_max`` and ``acceleration_max`` (8,) (``dpl_aug_env.robot.arm_limits()``).
    tolerance : float
        Slack on the limits, in their units.

    Returns
    -------
    dict
        ``velocity``: share of the T - 1 tick-to-tick rates with any joint above
        ``velocity_max``; ``acceleration``: the same for the T - 2 second differences.
    """
    velocity = np.diff(setpoint_position, axis=0) / dt
    acceleration = np.diff(velocity, axis=0) / dt
    over_v = (np.abs(velocity) > np.asarray(limits.velocity_max) + tolerance).any(axis=1)
    over_a = (np.abs(acceleration) > np.asarray(limits.acceleration_max) + tolerance).any(axis=1)
    return {
        "velocity": float(over_v.mean()) if over_v.size else 0.0,
        "acceleration": float(over_a.mean()) if over_a.size else 0.0,
    }


def _mean(values: list[float | None]) -> float:
    kept = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(kept)) if kept else math.nan


@dataclass(frozen=True)
class ConditionTask:
    """The episodes of one condition (picklable: what a worker process runs per seed).

    Attributes
    ----------
    condition : Condition
    policy : callable
        ``policy(env, seed)`` returns the policy of one episode (a
        :class:`~dpl_aug_env.policies.factory.NamedPolicy`, or any picklable factory for workers).
    env : EnvSpec
        The env under the wrapper.
    preview : int
        Waypoints per wrapper step.
    max_steps : int, optional
        Step limit per episode.
    keep_log_for : int, optional
        The seed whose dense log and reference the result keeps (for the figures).
    pixels : str
        What a pixel policy sees (:data:`~dpl_aug_env.rollout.PIXEL_MODES`).
    """

    condition: Condition
    policy: Callable[[gym.Env, int], Any]
    env: EnvSpec
    preview: int = MPC_PREVIEW
    max_steps: int | None = None
    keep_log_for: int | None = None
    pixels: str = "live"

    def make_env(self) -> gym.Env:
        """Build the env inside :class:`SpeedSmoothingWrapper` with the condition's smoother."""
        return self.condition.playback(self.preview).wrap(self.env.make(), record_ticks=True)

    def env_key(self) -> str:
        """Identify the env and its wrapper."""
        return f"{self.env.key()} {self.condition!r} {self.preview}"

    def run(self, wrapper: gym.Env, seed: int) -> dict[str, Any]:
        """Run the episode of ``seed``; return its figures (and ``trace`` for ``keep_log_for``)."""
        policy = self.policy(wrapper.env, seed)
        outcome = run_episode_motion(
            wrapper, policy, seed, max_steps=self.max_steps, pixels=self.pixels
        )
        return _episode_row(self.condition, wrapper, outcome, seed, seed == self.keep_log_for)


def _episode_row(
    condition: Condition, wrapper: Any, outcome: dict[str, Any], seed: int, keep: bool
) -> dict[str, Any]:
    dt = wrapper.control_period
    log = outcome["log"]
    main = motion_metrics(
        log["position"],
        dt,
        reference=outcome["reference"],
        joints=condition.metric_joints,
        task_time_s=outcome["task_time_s"],
    )
    every = motion_metrics(log["position"], dt, reference=outcome["reference"])
    waypoint_cutoff = (
        SPARC_WAYPOINT_CUTOFF * condition.speed / wrapper.base_env.config.policy_period
    )
    waypoint_sparc = motion_metrics(
        log["position"], dt, joints=condition.metric_joints, sparc_cutoff_hz=waypoint_cutoff
    ).sparc
    exceed = limit_exceedance(log["setpoint_position"], dt, wrapper.base_env.arm_limits)
    setpoints = motion_metrics(log["setpoint_position"], dt)
    velocity_limit = wrapper.base_env.arm_limits.velocity_max
    stats = outcome["smoother_stats"]
    row = {
        "seed": int(seed),
        "success": outcome["success"],
        "task_time_s": round_time(outcome["task_time_s"], dt),
        "window_steps": outcome["window_steps"],
        "metrics": {key: getattr(main, key) for key in METRIC_KEYS},
        "metrics_all_joints": {key: getattr(every, key) for key in METRIC_KEYS},
        "sparc_waypoint": waypoint_sparc,
        "sparc_waypoint_cutoff_hz": waypoint_cutoff,
        "per_joint": {
            key: every.per_joint[key].tolist()
            for key in ("mean_abs_vel", "mean_abs_acc", "mean_abs_jerk")
        },
        "tick_time_median_s": stats["solve_time_median_s"],
        "tick_time_p99_s": stats["solve_time_p99_s"],
        "qp_fraction": stats["qp_fraction"],
        "fallbacks": stats["fallbacks"],
        "setpoints_over_velocity_limit": exceed["velocity"],
        "setpoints_over_acceleration_limit": exceed["acceleration"],
        # Measured against commanded motion (all joints): contact shocks and servo overshoot
        # show as a ratio above 1.
        "setpoint_mean_abs_acc": setpoints.mean_abs_acc,
        "setpoint_per_joint": {
            key: setpoints.per_joint[key].tolist()
            for key in ("mean_abs_vel", "mean_abs_acc", "mean_abs_jerk")
        },
        "measured_over_setpoint_acc": every.mean_abs_acc / setpoints.mean_abs_acc
        if setpoints.mean_abs_acc > 0
        else None,
        "peak_speed_over_limit": float(np.max(every.per_joint["peak_abs_vel"] / velocity_limit)),
        "solver": getattr(wrapper.smoother, "solver", None),
    }
    if keep:
        row["trace"] = {"log": log, "reference": outcome["reference"]}
    return row


def run_condition(
    condition: Condition,
    seeds: Sequence[int],
    make_policy: Callable[[gym.Env, int], Any],
    preview: int = MPC_PREVIEW,
    keep_log_for: int | None = None,
    on_episode: Callable[[], None] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
    *,
    workers: int = 1,
    backend: str = "process",
    env_id: str = DEFAULT_ENV_ID,
    pixels: str = "live",
) -> dict[str, Any]:
    """Run one condition on ``seeds``; return its row (JSON-ready) and, optionally, one log.

    Parameters
    ----------
    condition : Condition
        The smoother, speed and joint set.
    seeds : sequence of int
        Episode seeds.
    make_policy : callable
        ``make_policy(env, seed)`` returns the policy for one episode (picklable, e.g. a
        :class:`~dpl_aug_env.policies.factory.NamedPolicy`, when ``workers > 1``).
    preview : int
        Waypoints per wrapper step.
    keep_log_for : int, optional
        A seed whose dense log and reference are returned under ``"trace"`` (for the figures).
    on_episode : callable, optional
        Called after each episode (progress).
    env_kwargs : dict, optional
        Passed to ``gym.make`` (``obs_mode`` defaults to ``"state"``).
    max_steps : int, optional
        Step limit per episode (default: the env's time limit).
    workers : int
        Processes running the episodes (the row does not depend on it).
    backend : {"process", "ray"}
        Where they run (:func:`~dpl_aug_env.rollout.run_episodes`; nor does it depend on this).
    env_id : str
        Registered env id.
    pixels : str
        What a pixel policy sees (:data:`~dpl_aug_env.rollout.PIXEL_MODES`).
    """
    task = ConditionTask(
        condition,
        make_policy,
        EnvSpec(env_id, {"obs_mode": "state", **(env_kwargs or {})}),
        preview=preview,
        max_steps=max_steps,
        keep_log_for=keep_log_for,
        pixels=pixels,
    )
    episodes = run_episodes(
        task,
        seeds,
        workers=workers,
        on_result=(lambda _: on_episode()) if on_episode is not None else None,
        backend=backend,
    )
    trace = None
    for episode in episodes:
        if "trace" in episode:
            trace = episode.pop("trace")
    return {"row": _condition_row(condition, episodes), "trace": trace}


def _condition_row(condition: Condition, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate a condition's episodes (each without its trace) into its row of the table."""
    solvers = [episode.pop("solver") for episode in episodes]
    row: dict[str, Any] = {
        "label": condition.label,
        "smoother": condition.smoother,
        "speed": condition.speed,
        "mpc_joints": list(condition.mpc_joints) if condition.mpc_joints is not None else None,
        "metric_joints": list(condition.metric_joints),
        "options": dict(condition.options),
        "solver": solvers[0],
        "episodes": len(episodes),
        **_success_fields(episodes),
        "mean_task_time_s": round_time(
            _mean([e["task_time_s"] for e in episodes if e["success"]]), CONTROL_PERIOD_S
        ),
        "tick_time_median_s": _mean([e["tick_time_median_s"] for e in episodes]),
        "tick_time_p99_s": _mean([e["tick_time_p99_s"] for e in episodes]),
        "fallbacks": int(sum(e["fallbacks"] for e in episodes)),
        "setpoints_over_velocity_limit": _mean(
            [e["setpoints_over_velocity_limit"] for e in episodes]
        ),
        "setpoints_over_acceleration_limit": _mean(
            [e["setpoints_over_acceleration_limit"] for e in episodes]
        ),
        "measured_over_setpoint_acc": _mean([e["measured_over_setpoint_acc"] for e in episodes]),
        "peak_speed_over_limit": max(e["peak_speed_over_limit"] for e in episodes),
        "sparc_waypoint": _mean([e["sparc_waypoint"] for e in episodes]),
        "sparc_waypoint_cutoff_hz": episodes[0]["sparc_waypoint_cutoff_hz"],
    }
    for key in METRIC_KEYS:
        row[key] = _mean([e["metrics"][key] for e in episodes])
    row["all_joints"] = {
        key: _mean([e["metrics_all_joints"][key] for e in episodes]) for key in METRIC_KEYS
    }
    row["setpoints"] = {
        key: _mean(
            _per_episode(
                {"per_episode": episodes}, key, condition.metric_joints, "setpoint_per_joint"
            )
        )
        for key in ("mean_abs_vel", "mean_abs_acc", "mean_abs_jerk")
    }
    row["per_episode"] = episodes
    return row


def _success_fields(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    summary = success_summary([e["success"] for e in episodes])
    return {key: summary[key] for key in ("success_rate", "success_ci95")}


def _with_interval(row: dict[str, Any]) -> dict[str, Any]:
    """Return a reused row with its success interval (computed from its episodes if absent)."""
    if "success_ci95" in row:
        return row
    return {**row, "success_ci95": _success_fields(row["per_episode"])["success_ci95"]}


def reductions(rows: Sequence[dict[str, Any]], speed: float) -> dict[str, Any]:
    """Relative change of each smoother's mean |v|, |a|, |j| against linear at ``speed``.

    Returns ``{label: {"vel": ..., "acc": ..., "jerk": ..., "success_delta": ..., "vel_ci95":
    [low, high], "setpoints": {...}, "success_test": {...}}}`` with ``(x - x_linear) /
    x_linear`` (negative: lower than linear), comparing on the joints of the row (a 5-joint MPC
    row is compared with linear on the same 5 joints, from the per-episode all-joint figures
    where needed). The ``*_ci95`` entries are paired bootstrap 95 % intervals over the episodes
    (both rows ran the same seeds): :func:`dpl_aug_env.stats.bootstrap_ratio_interval`.
    ``setpoints`` holds the same changes of the smoothers' setpoints (the commanded motion)
    where both rows recorded them. On the same seeds ``success_test`` is the exact McNemar test
    of the row's successes against linear's (:func:`dpl_aug_env.stats.paired_success_test`:
    ``first_only`` counts the seeds only the row succeeds on).
    """
    linear = next(
        (r for r in rows if r["smoother"] == "linear" and math.isclose(r["speed"], speed)), None
    )
    if linear is None:
        return {}
    out = {}
    for row in rows:
        if row is linear or not math.isclose(row["speed"], speed):
            continue
        joints = row["metric_joints"]
        paired = [e["seed"] for e in row["per_episode"]] == [
            e["seed"] for e in linear["per_episode"]
        ]
        change: dict[str, Any] = _metric_changes(row, linear, joints, "per_joint", paired)
        if paired and all(
            "setpoint_per_joint" in e for e in [*row["per_episode"], *linear["per_episode"]]
        ):
            change["setpoints"] = _metric_changes(row, linear, joints, "setpoint_per_joint", True)
        change["success_delta"] = row["success_rate"] - linear["success_rate"]
        if paired:
            change["success_test"] = paired_success_test(
                [e["success"] for e in row["per_episode"]],
                [e["success"] for e in linear["per_episode"]],
            )
        out[row["label"]] = change
    return out


def _metric_changes(
    row: dict[str, Any],
    linear: dict[str, Any],
    joints: Sequence[int],
    source: str,
    paired: bool,
) -> dict[str, Any]:
    """Relative change of mean |v|, |a|, |j| of ``row`` against ``linear`` on ``joints``.

    With ``*_ci95`` paired bootstrap intervals when both rows ran the same seeds (else None);
    ``source`` as in :func:`_per_episode`.
    """
    change: dict[str, Any] = {}
    for name, key in (("vel", "mean_abs_vel"), ("acc", "mean_abs_acc"), ("jerk", "mean_abs_jerk")):
        ours = _per_episode(row, key, joints, source)
        theirs = _per_episode(linear, key, joints, source)
        change[name] = _mean(ours) / _mean(theirs) - 1
        change[f"{name}_ci95"] = bootstrap_ratio_interval(ours, theirs) if paired else None
    return change


def _per_episode(
    row: dict[str, Any], key: str, joints: Sequence[int], source: str = "per_joint"
) -> list[float]:
    """Per-episode mean |v|, |a| or |j| of ``row`` over ``joints``.

    ``source`` is ``"per_joint"`` (the measured motion) or ``"setpoint_per_joint"`` (the
    smoother's setpoints).
    """
    if source == "per_joint" and list(row["metric_joints"]) == list(joints):
        return [e["metrics"][key] for e in row["per_episode"]]
    return [float(np.mean(np.asarray(e[source][key])[list(joints)])) for e in row["per_episode"]]


TABLE_COLUMNS = (
    ("condition", "label", "{}"),
    ("joints", "metric_joints", "{}"),
    ("mean \\|v\\| [rad/s]", "mean_abs_vel", "{:.3f}"),
    ("mean \\|a\\| [rad/s²]", "mean_abs_acc", "{:.3f}"),
    ("mean \\|j\\| [rad/s³]", "mean_abs_jerk", "{:.2f}"),
    ("SPARC", "sparc", "{:.2f}"),
    ("success", "success_rate", "{:.0%}"),
    ("task time [s]", "mean_task_time_s", "{:.2f}"),
    ("commanded \\|v\\| \\|a\\| \\|j\\|", "setpoints", "{}"),
    ("tracking RMSE [rad]", "tracking_rmse", "{:.4f}"),
    ("setpoints over v / a limit", "limits", "{}"),
    ("tick median / p99 [µs]", "tick_time_median_s", "{}"),
)
"""Columns of :func:`format_table1`: (title, row key, format)."""


def run_table1(
    policy: str = "expert",
    episodes: int = 20,
    first_seed: int = 0,
    conditions: Sequence[Condition] | None = None,
    preview: int = MPC_PREVIEW,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    checkpoint: str | None = None,
    previous: dict[str, Any] | None = None,
    previous_traces: dict[str, dict[str, Any]] | None = None,
    on_condition: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
    max_steps: int | None = None,
    *,
    workers: int = 1,
    backend: str = "process",
    env_id: str = DEFAULT_ENV_ID,
    pixels: str = "live",
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """Run every condition on seeds ``first_seed .. first_seed + episodes - 1``.

    Parameters
    ----------
    policy : str
        A name of :data:`dpl_aug_env.evaluation.POLICIES`.
    episodes : int
        Seeds per condition (≥ 1).
    first_seed : int
        First seed.
    conditions : sequence of Condition, optional
        Default :func:`default_conditions`.
    preview : int
        Waypoints per wrapper step (the reference preview).
    progress : bool
        Show a progress bar.
    env_kwargs : dict, optional
        Passed to ``gym.make``.
    checkpoint : str, optional
        SARNN weights for ``policy="sarnn"`` (default: the packaged checkpoint).
    previous, previous_traces : dict, optional
        An earlier (partial) result and its traces: its finished conditions are reused when
        they were made with the same settings (policy, checkpoint, seeds, preview, env, and the
        env's :func:`~dpl_aug_env.rollout.task_fingerprint` on the first seed: a task whose code
        changed since is not resumed); other settings raise ``ValueError``.
    on_condition : callable, optional
        Called as ``on_condition(result_so_far, traces)`` after each condition that ran (to
        save partial results).
    max_steps : int, optional
        Policy steps per episode at most (default: the env's time limit).
    workers : int
        Processes running the episodes of a condition (the result does not depend on it).
    backend : {"process", "ray"}
        Where they run (:func:`~dpl_aug_env.rollout.run_episodes`; nor does it depend on this).
    env_id : str
        Registered env id.
    pixels : str
        What a pixel policy sees in every condition (:data:`~dpl_aug_env.rollout.PIXEL_MODES`):
        ``"frozen"`` or ``"shuffled"`` give the blind baselines of a table (recorded in the
        settings; ``"live"``, the default, is not).

    Returns
    -------
    result : dict
        JSON-ready: ``conditions`` (one row per condition: ``smoother``, ``speed``,
        ``mpc_joints``, ``mean_abs_vel``, ``mean_abs_acc``, ``mean_abs_jerk`` [rad/s, rad/s²,
        rad/s³], ``success_rate``, ``mean_task_time_s``, ``tracking_rmse`` [rad], SPARC, LDLJ,
        tick times, ``all_joints`` figures, ``per_episode``), ``reductions`` per speed against
        linear, and the protocol's parameters.
    traces : dict
        ``{label: {"log": ..., "reference": ...}}`` of the first seed, for the figures.
    """
    from tqdm import tqdm

    check_positive_int(episodes, "episodes")
    check_workers(workers)
    check_backend(backend)
    check_pixel_mode(pixels)
    if pixels != "live" and policy not in PIXEL_POLICIES:
        raise ValueError(f"pixels={pixels!r} needs a pixel policy ({', '.join(PIXEL_POLICIES)})")
    factory = NamedPolicy(policy, resolve_checkpoint(checkpoint)).validate(env_id)
    if policy in PIXEL_POLICIES:
        env_kwargs = {**(env_kwargs or {}), "obs_mode": "pixels"}
    conditions = list(conditions) if conditions is not None else default_conditions()
    seeds = list(range(first_seed, first_seed + episodes))
    settings = _table1_settings(
        env_id, policy, checkpoint, seeds, preview, env_kwargs, max_steps, pixels
    )
    reuse = _reusable_rows(previous, settings, conditions)
    bar = tqdm(total=len(conditions) * episodes, desc="table1", unit="ep", disable=not progress)
    rows, traces = [], {}
    try:
        for condition in conditions:
            bar.set_postfix_str(condition.label)
            if condition.label in reuse and condition.label in (previous_traces or {}):
                rows.append(reuse[condition.label])
                traces[condition.label] = previous_traces[condition.label]
                bar.update(episodes)
                continue
            out = run_condition(
                condition,
                seeds,
                factory,
                preview=preview,
                keep_log_for=seeds[0],
                on_episode=lambda: bar.update(1),
                env_kwargs=env_kwargs,
                max_steps=max_steps,
                workers=workers,
                backend=backend,
                env_id=env_id,
                pixels=pixels,
            )
            rows.append(out["row"])
            traces[condition.label] = out["trace"]
            if on_condition is not None:
                on_condition(_result(settings, rows, factory.checkpoint), traces)
    finally:
        bar.close()
    return _result(settings, rows, factory.checkpoint), traces


def _table1_settings(
    env_id: str,
    policy: str,
    checkpoint: str | None,
    seeds: list[int],
    preview: int,
    env_kwargs: dict[str, Any] | None,
    max_steps: int | None,
    pixels: str,
) -> dict[str, Any]:
    """Return the settings a result is resumed on (:func:`run_table1`'s ``previous``)."""
    settings = {
        "env_id": env_id,
        "policy": policy,
        "checkpoint": checkpoint,
        "episodes": len(seeds),
        "seeds": seeds,
        "preview": preview,
        "env_kwargs": dict(env_kwargs or {}),
        "task_fingerprint": task_fingerprint(env_id, seeds[0], env_kwargs),
    }
    if max_steps is not None:
        settings["max_steps"] = max_steps
    if pixels != "live":
        settings["pixels"] = pixels
    return settings


def _reusable_rows(
    previous: dict[str, Any] | None, settings: dict[str, Any], conditions: Sequence[Condition]
) -> dict[str, dict[str, Any]]:
    """Return the rows of an earlier result that this run can reuse, by label.

    Raises
    ------
    ValueError
        The earlier result was made with other settings, or a reused row with other smoother
        options (the message says to pass ``--overwrite`` or choose another output).
    """
    if previous is None:
        return {}
    earlier = dict(previous.get("settings") or {})
    earlier.setdefault("env_id", V0_ENV_ID)  # results written before the settings held it
    if earlier != settings:
        raise ValueError(
            "the earlier result was made with other settings "
            f"({previous.get('settings')}); these are {settings}: pass --overwrite "
            "to dpl-aug table1, or choose another output"
        )
    reuse = {row["label"]: _with_interval(row) for row in previous.get("conditions", [])}
    for condition in conditions:  # a row is reused by label: its options must match too
        row = reuse.get(condition.label)
        if row is not None and row.get("options", {}) != json_ready(condition.options):
            raise ValueError(
                f"the earlier result's {condition.label!r} was made with smoother options "
                f"{row.get('options', {})}, these are {condition.options}: pass "
                "--overwrite to dpl-aug table1, or choose another output"
            )
    return reuse


def write_figures(
    traces: dict[str, dict[str, Any]],
    speeds: Sequence[float],
    out_dir: str | Path,
    policy: str | None = None,
    seed: int | None = None,
) -> dict[str, Path]:
    """Write Figures 4 and 5 of the conditions that were run; return ``{"figure4": path, ...}``.

    Figure 4 (joint angles) compares ``linear`` at the slowest speed with ``mpc`` at the
    fastest; Figure 5 (acceleration and jerk) ``linear`` and ``mpc`` at the fastest. A figure
    whose conditions are missing from ``traces`` is skipped.

    Parameters
    ----------
    traces : dict
        ``{label: {"log": ..., "reference": ...}}`` as :func:`run_table1` returns them.
    speeds : sequence of float
        The speeds that were run.
    out_dir : path
        Folder of ``figure4_joint_angles.png`` and ``figure5_acc_jerk.png``.
    policy : str, optional
        The policy that made the traces (for the titles).
    seed : int, optional
        The traces' seed (for the titles).
    """
    from dpl_aug_env.plots import plot_acc_jerk, plot_joint_angles

    what = ", ".join(
        part
        for part in (
            f"policy {policy}" if policy is not None else None,
            f"seed {seed}" if seed is not None else None,
        )
        if part
    )

    slow, fast = min(speeds), max(speeds)
    original, sped_mpc, sped_lin = f"linear {slow:g}x", f"mpc {fast:g}x", f"linear {fast:g}x"
    written: dict[str, Path] = {}
    if {original, sped_mpc} <= set(traces):
        written["figure4"] = Path(
            plot_joint_angles(
                traces[original],
                traces[sped_mpc],
                Path(out_dir) / "figure4_joint_angles.png",
                labels=(original, sped_mpc),
                title=f"{what}: {original} vs {sped_mpc}".lstrip(": "),
            )
        )
    if {sped_lin, sped_mpc} <= set(traces):
        written["figure5"] = Path(
            plot_acc_jerk(
                traces[sped_lin],
                traces[sped_mpc],
                Path(out_dir) / "figure5_acc_jerk.png",
                labels=(sped_lin, sped_mpc),
                title=f"{what}: {sped_lin} vs {sped_mpc}".lstrip(": "),
            )
        )
    return written


def write_speed_figure(result: dict[str, Any], out_dir: str | Path) -> Path | None:
    """Write ``speeds.png`` (success and mean |j| against speed per smoother), if ≥ 3 speeds.

    Returns the path, or None when the result has fewer than three speeds.
    """
    from dpl_aug_env.plots import plot_speed_sweep

    if len({row["speed"] for row in result["conditions"]}) < 3:
        return None
    title = f"{result['policy']}, seeds {result['seeds'][0]}-{result['seeds'][-1]}"
    return plot_speed_sweep(result["conditions"], Path(out_dir) / "speeds.png", title=title)


def _result(
    settings: dict[str, Any], rows: list[dict[str, Any]], checkpoint: str | None
) -> dict[str, Any]:
    """Assemble the table; ``checkpoint`` is the weights the episodes ran with (resolved)."""
    speeds = sorted({row["speed"] for row in rows})
    return {
        **{key: settings[key] for key in ("env_id", "policy", "episodes", "seeds", "preview")},
        **checkpoint_identity(checkpoint),
        "settings": settings,
        "control_period_s": CONTROL_PERIOD_S,
        "metrics_scheme": "measured joint angles every control period; central differences "
        "(numpy.gradient, edge_order=2) three times; motion window = the policy's plan",
        "conditions": list(rows),
        "reductions": {f"{speed:g}x": reductions(rows, speed) for speed in speeds},
    }


TRACE_FIELDS = ("time", "position", "setpoint_position", "setpoint_acceleration", "reference")


def save_traces(path: str | Path, traces: dict[str, dict[str, np.ndarray]]) -> Path:
    """Write the figure traces (``time``, ``position``, ``setpoint_position``, ``reference``)."""
    arrays: dict[str, np.ndarray] = {"labels": np.array(list(traces))}
    for i, trace in enumerate(traces.values()):
        for name in TRACE_FIELDS:
            if name != "reference" and name not in trace["log"]:
                continue  # a trace read from an older file
            source = trace["reference"] if name == "reference" else trace["log"][name]
            arrays[f"c{i}_{name}"] = source
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(target)
    return target


def load_traces(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read traces written by :func:`save_traces` (an empty dict if the file is missing)."""
    source = Path(path)
    if not source.exists():
        return {}
    with np.load(source) as data:
        labels = [str(label) for label in data["labels"]]
        out = {}
        for i, label in enumerate(labels):
            log = {
                name: data[f"c{i}_{name}"]
                for name in TRACE_FIELDS
                if name != "reference" and f"c{i}_{name}" in data  # older files lack some
            }
            out[label] = {"log": log, "reference": data[f"c{i}_reference"]}
    return out


def format_table1(result: dict[str, Any]) -> str:
    """Format a :func:`run_table1` result as a Markdown table and the reductions per speed."""
    lines = [
        "| " + " | ".join(title for title, _, _ in TABLE_COLUMNS) + " |",
        "|" + "---|" * len(TABLE_COLUMNS),
    ]
    for row in result["conditions"]:
        cells = [_cell(row, key, fmt) for _, key, fmt in TABLE_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for speed, table in result["reductions"].items():
        for label, change in table.items():
            parts = [
                f"{symbol} {_format_change(change[name], change.get(name + '_ci95'))}"
                for symbol, name in (("|v|", "vel"), ("|a|", "acc"), ("|j|", "jerk"))
            ]
            lines.append(
                f"- {label} vs linear {speed}: "
                + ", ".join(parts)
                + f", success {100 * change['success_delta']:+.0f} points"
                + _format_success_test(change.get("success_test"))
                + _format_setpoints(change.get("setpoints"))
            )
    return "\n".join(lines)


def _cell(row: dict[str, Any], key: str, fmt: str) -> str:
    """One cell of :func:`format_table1` ("n/a" for a figure the row lacks)."""

    def known(value: Any) -> bool:
        return value is not None and not (isinstance(value, float) and not math.isfinite(value))

    if key == "success_rate":
        return format_rate(row[key], row.get("success_ci95"))
    if key == "metric_joints":
        joints = row[key]
        return "all" if len(joints) == N_ARM_JOINTS else f"{joints[0]}-{joints[-1]}"
    if key == "setpoints":
        values = [(row.get("setpoints") or {}).get(f"mean_abs_{k}") for k in ("vel", "acc", "jerk")]
        if not all(known(v) for v in values):
            return "n/a"
        return f"{values[0]:.3f} / {values[1]:.3f} / {values[2]:.2f}"
    if key == "limits":
        shares = [row.get(f"setpoints_over_{k}_limit") for k in ("velocity", "acceleration")]
        return " / ".join(f"{100 * v:.1f} %" if known(v) else "n/a" for v in shares)
    if key == "tick_time_median_s":
        ticks = [row.get("tick_time_median_s"), row.get("tick_time_p99_s")]
        return " / ".join(f"{1e6 * v:.0f}" if known(v) else "n/a" for v in ticks)
    value = row.get(key)
    return fmt.format(value) if known(value) else "n/a"


def _format_setpoints(change: dict[str, Any] | None) -> str:
    if change is None:
        return ""
    parts = [
        f"{symbol} {_format_change(change[name], change.get(name + '_ci95'))}"
        for symbol, name in (("|a|", "acc"), ("|j|", "jerk"))
    ]
    return "; setpoints " + ", ".join(parts)


def _format_success_test(test: dict[str, Any] | None) -> str:
    if test is None:
        return ""
    return (
        f" ({test['first_only']} seeds won, {test['second_only']} lost, "
        f"McNemar p = {test['p_value']:.2g})"
    )


def _format_change(value: float, interval: Sequence[float] | None) -> str:
    text = f"{100 * value:+.1f} %"
    if interval is not None:
        text += f" [{100 * interval[0]:+.1f}, {100 * interval[1]:+.1f}]"
    return text
