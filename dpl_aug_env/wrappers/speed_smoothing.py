"""Play waypoints faster and smooth them: the speed multiplier and the smoother of the paper.

One :meth:`SpeedSmoothingWrapper.step` takes the next waypoint (or a chunk: the next waypoint and
a preview of the following ones, ``Δt / s`` apart) and executes it in ``Δt / s`` seconds of
simulated time: tick by tick at the control period Δk, a smoother turns the waypoint stream into
setpoints (θ*, θ̇*) that the env's joint servo tracks. The wrapper talks to the env only through its
tick API (:meth:`~dpl_aug_env.envs.GarmentPickPlaceEnv.tick`,
:meth:`~dpl_aug_env.envs.GarmentPickPlaceEnv.finish_step`).

Time is exact over an episode: after ``m`` steps the env has run
``floor(m (Δt / s) / Δk)`` ticks, so at a speed whose waypoint period is not a whole number of
ticks (``s = 3``: 6.67 ticks) the steps run 6 or 7 ticks and the remainder is carried. The
speed may change between steps (:meth:`SpeedSmoothingWrapper.set_speed`): each constant-speed
segment is accounted the same way from the exact end time of the one before.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceEnv
from dpl_aug_env.robot import N_ARM_JOINTS
from dpl_aug_env.smoothing import JointBounds, Smoother, list_smoothers, make_smoother
from dpl_aug_env.validation import check_speed
from dpl_aug_env.wrappers.governor import SpeedGovernor

"""Speeds s accepted by :class:`SpeedSmoothingWrapper` (inclusive) [-]."""

TICK_LOG_KEYS = (
    "time",
    "position",
    "velocity",
    "setpoint_position",
    "setpoint_velocity",
    "setpoint_acceleration",
    "gripper_opening",
    "gripper_target",
    "qp_sent",
    "fallback",
)
"""Keys of ``info["ticks"]``, the dense per-tick log of one step."""

_PASS_THROUGH_WRAPPERS = (
    gym.wrappers.TimeLimit,
    gym.wrappers.OrderEnforcing,
    gym.wrappers.PassiveEnvChecker,
)
_TICK_EPS = 1e-9


def _inner_env(env: gym.Env) -> tuple[GarmentPickPlaceEnv, int | None]:
    """Return the base env and the ``max_episode_steps`` of a ``TimeLimit`` between them.

    Raises
    ------
    ValueError
        If the base env is not a :class:`GarmentPickPlaceEnv`, or a wrapper other than those
        ``gym.make`` adds sits in between (the tick API would silently bypass it).
    """
    limit = None
    inner = env
    while isinstance(inner, gym.Wrapper):
        if not isinstance(inner, _PASS_THROUGH_WRAPPERS):
            raise ValueError(
                f"SpeedSmoothingWrapper must wrap the env directly (gym.make's TimeLimit, "
                f"OrderEnforcing and PassiveEnvChecker are fine), found {type(inner).__name__}; "
                "put other wrappers outside SpeedSmoothingWrapper"
            )
        if isinstance(inner, gym.wrappers.TimeLimit):
            limit = inner._max_episode_steps
        inner = inner.env
    if not isinstance(inner, GarmentPickPlaceEnv):
        raise ValueError(
            f"SpeedSmoothingWrapper needs a GarmentPickPlaceEnv, got {type(inner).__name__}"
        )
    return inner, limit


class SpeedSmoothingWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Execute each waypoint in Δt/s of simulated time, smoothed tick by tick.

    Parameters
    ----------
    env : gymnasium.Env
        A :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv`, bare or as returned by ``gym.make``
        (its ``TimeLimit`` is honoured: the wrapper truncates after that many of its own steps).
    speed : float, default 2.0
        Speed multiplier s in :data:`SPEED_RANGE`; one waypoint lasts ``policy_period / s``.
    smoother : str or Smoother, default "mpc"
        A name of :func:`dpl_aug_env.smoothing.list_smoothers` (built for the 8 arm joints, the
        env's control period and the arm's limits) or a ready :class:`Smoother` for 8 joints at
        the env's control period.
    preview : int, default 1
        Waypoints per action. ``1``: the action is one waypoint, shape (9,), like the env's.
        ``P > 1``: the action is (P, 9): the next waypoint, then the P - 1 after it, which the
        smoother sees as a preview (the MPC uses it over its horizon).
    record_ticks : bool, default True
        Put the dense per-tick log in ``info["ticks"]``.
    capture_period : float, optional
        Also observe the env every ``capture_period`` seconds of simulated time (a whole number
        of control periods), whatever the step boundaries: ``info["captures"]`` lists the
        captures made during the step, each a dict with ``time`` [s], ``tick`` (since the
        reset), ``step_end`` (the capture is the step's last tick), ``obs`` and ``info``
        (:meth:`~dpl_aug_env.envs.GarmentPickPlaceEnv.observe`) and ``setpoint`` (9,)
        float32, the arm setpoint [rad] and the gripper target [m] sent for that tick. The
        reset's observation is the capture at t = 0 and is not repeated. A dataset at 10 Hz is
        recorded this way at any speed (1.5x: a step every 66.7 ms, a capture every 100 ms).
    governor : SpeedGovernor or mapping, optional
        Choose each step's speed from its waypoint
        (:class:`~dpl_aug_env.wrappers.governor.SpeedGovernor`: fast in free motion, slower
        where a joint would move fast or the gripper moves); it overrides ``speed`` from the
        first step on, and ``info["speed"]`` reports the speed each step ran at.
    **smoother_options
        Passed to :func:`~dpl_aug_env.smoothing.make_smoother` (e.g. ``solver="osqp"``,
        ``R1=0.5``, ``mpc_joints=range(5)``); not allowed with a ready smoother.

    Notes
    -----
    Action: float32 (9,) or (P, 9): absolute arm joint waypoints [rad] and gripper opening [m],
    clipped to their ranges; NaN/inf raise ``ValueError``. The gripper is not smoothed: the first
    waypoint's opening is the gripper target for the whole step.

    ``info`` is the env's, plus ``speed``, ``waypoint_period`` [s], ``n_ticks`` and, with
    ``record_ticks``, ``ticks``: a dict of arrays over this step's ticks (keys
    :data:`TICK_LOG_KEYS`): ``time`` (n,) [s] simulated time after the tick; measured
    ``position`` (n, 8) [rad] and ``velocity`` (n, 8) [rad/s]; the ``setpoint_position``,
    ``setpoint_velocity``, ``setpoint_acceleration`` (n, 8) sent; ``gripper_opening`` (n,) [m]
    measured and ``gripper_target`` (n,) [m]; whether the smoother sent a QP (``qp_sent``) and
    fell back (``fallback``), (n,) bool. The log is deterministic (no wall-clock times), so
    seeded runs give identical logs; the smoother's per-tick solve times are in
    ``wrapper.smoother.stats``. On the last step of an episode (terminated, or truncated by the
    time limit the wrapper sees) ``info["smoother_stats"]`` holds
    :meth:`Smoother.stats_summary`, wall-clock figures included.

    A failed QP solve is replaced by the smoother's fallback (counted in the statistics) and the
    episode goes on. :meth:`reset` clears every state: the smoother (warm start included) restarts
    from the env's setpoint after the env's reset, and the tick and step counts restart at zero.
    """

    def __init__(
        self,
        env: gym.Env,
        speed: float = 2.0,
        smoother: str | Smoother = "mpc",
        preview: int = 1,
        record_ticks: bool = True,
        capture_period: float | None = None,
        governor: SpeedGovernor | Mapping[str, Any] | None = None,
        **smoother_options: Any,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            speed=speed,
            smoother=smoother,
            preview=preview,
            record_ticks=record_ticks,
            capture_period=capture_period,
            governor=None if governor is None else SpeedGovernor.coerce(governor).to_dict(),
            **smoother_options,
        )
        gym.Wrapper.__init__(self, env)
        base, limit = _inner_env(env)
        speed = check_speed(speed)
        if isinstance(preview, bool) or not isinstance(preview, numbers.Integral) or preview < 1:
            raise ValueError(f"preview must be an int >= 1 (waypoints per action), got {preview!r}")
        self.base_env = base
        self.speed = float(speed)
        self.preview = int(preview)
        self.record_ticks = bool(record_ticks)
        self.max_episode_steps = limit
        config = base.config
        self.control_period = config.control_period
        self.waypoint_period = config.policy_period / self.speed
        self._initial_speed = self.speed
        self._segment_start_s = 0.0
        self._segment_steps = 0
        self.capture_period, self._capture_ticks = self._check_capture_period(capture_period)
        self.governor = None if governor is None else SpeedGovernor.coerce(governor)
        self._previous_waypoint = np.zeros(N_ARM_JOINTS + 1)
        self.smoother = self._build_smoother(smoother, smoother_options)
        self.smoother_name = self.smoother.name
        self.smoother_options: Mapping[str, Any] = dict(smoother_options)

        low, high = base.action_space.low, base.action_space.high
        if self.preview > 1:
            low = np.tile(low, (self.preview, 1))
            high = np.tile(high, (self.preview, 1))
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        self._waypoints = np.empty((self.preview, N_ARM_JOINTS + 1))
        self._steps = 0
        self._ticks = 0
        self._needs_reset = True

    def _check_capture_period(self, period: float | None) -> tuple[float | None, int]:
        if period is None:
            return None, 0
        if (
            isinstance(period, bool)
            or not isinstance(period, numbers.Real)
            or not (math.isfinite(period) and period > 0)
        ):
            raise ValueError(
                f"capture_period must be a positive number [s] or None, got {period!r}"
            )
        ticks = round(period / self.control_period)
        if ticks < 1 or abs(ticks * self.control_period - period) > 1e-6 * period:
            raise ValueError(
                f"capture_period ({period} s) must be a whole number of control periods "
                f"({self.control_period} s)"
            )
        return float(period), ticks

    def _build_smoother(self, smoother: str | Smoother, options: dict[str, Any]) -> Smoother:
        if isinstance(smoother, Smoother):
            if options:
                raise ValueError(
                    "smoother options cannot be given with a ready Smoother instance: "
                    f"{sorted(options)}"
                )
            if smoother.n_joints != N_ARM_JOINTS:
                raise ValueError(
                    f"the smoother must be for {N_ARM_JOINTS} joints, got {smoother.n_joints}"
                )
            if not math.isclose(smoother.control_period, self.control_period):
                raise ValueError(
                    f"the smoother's control period ({smoother.control_period} s) must be the "
                    f"env's ({self.control_period} s)"
                )
            return smoother
        if not isinstance(smoother, str):
            raise ValueError(
                f"smoother must be a name in {list_smoothers()} or a Smoother, got {smoother!r}"
            )
        if "bounds" in options:
            raise ValueError("bounds come from the arm's limits; do not pass 'bounds'")
        bounds = JointBounds.from_limits(self.base_env.arm_limits)
        return make_smoother(smoother, N_ARM_JOINTS, self.control_period, bounds, **options)

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env, the smoother (from the env's setpoint), the tick counters and speed."""
        obs, info = self.env.reset(seed=seed, options=options)
        position, velocity = self.base_env.setpoint
        self.smoother.reset(position, velocity)
        self._steps = 0
        self._ticks = 0
        self._needs_reset = False
        self._segment_start_s, self._segment_steps = 0.0, 0
        self._set_speed(self._initial_speed)
        self._previous_waypoint[:N_ARM_JOINTS] = position
        self._previous_waypoint[N_ARM_JOINTS] = self.base_env.gripper_target
        info = dict(info)
        info["speed"] = self.speed
        info["waypoint_period"] = self.waypoint_period
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Execute one waypoint (with its preview) in ``waypoint_period`` seconds.

        Raises
        ------
        ValueError
            A wrong shape or NaN/inf in the action.
        RuntimeError
            Stepping before :meth:`reset`.
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        waypoints = self._validate(action)
        base = self.base_env
        if self.governor is not None:
            speed = self.governor.speed(
                self._previous_waypoint,
                waypoints[0],
                base.arm_limits.velocity_max,
                base.config.policy_period,
            )
            if speed != self.speed:
                self._set_speed(speed)
            self._previous_waypoint[:] = waypoints[0]
        smoother = self.smoother
        smoother.set_reference(waypoints[:, :N_ARM_JOINTS], self.waypoint_period)
        gripper = float(waypoints[0, N_ARM_JOINTS])
        self._steps += 1
        self._segment_steps += 1
        end = self._segment_start_s + self._segment_steps * self.waypoint_period
        due = math.floor(end / self.control_period + _TICK_EPS)
        first_tick = self._ticks
        n_ticks = due - first_tick
        self._ticks = due
        log = self._new_log(n_ticks) if self.record_ticks else None
        every = self._capture_ticks
        captures: list[dict[str, Any]] | None = [] if every else None
        next_capture = (first_tick // every + 1) * every if every else -1
        for k in range(n_ticks):
            setpoint = smoother.tick()
            base.tick(setpoint.position, setpoint.velocity, gripper)
            if first_tick + k + 1 == next_capture:
                captures.append(self._capture(next_capture, next_capture == due))
                next_capture += every
            if log is not None:
                position, velocity = base.measured_state()
                stats = smoother.last_tick_stats
                log["time"][k] = base.sim_time
                log["position"][k] = position
                log["velocity"][k] = velocity
                log["setpoint_position"][k], log["setpoint_velocity"][k] = base.setpoint
                log["setpoint_acceleration"][k] = setpoint.acceleration
                log["gripper_opening"][k] = base.gripper_opening
                log["gripper_target"][k] = base.gripper_target
                log["qp_sent"][k] = stats.qp_sent
                log["fallback"][k] = stats.fallback
        obs, reward, terminated, truncated, info = base.finish_step()
        if self.max_episode_steps is not None and self._steps >= self.max_episode_steps:
            truncated = True
        info["speed"] = self.speed
        info["waypoint_period"] = self.waypoint_period
        info["n_ticks"] = n_ticks
        if log is not None:
            info["ticks"] = log
        if captures is not None:
            info["captures"] = captures
        if terminated or truncated:
            info["smoother_stats"] = smoother.stats_summary()
        return obs, reward, terminated, truncated, info

    def set_speed(self, speed: float) -> None:
        """Play the following waypoints at ``speed`` (per-segment time scaling).

        Takes effect from the next :meth:`step`; the time already executed is kept exactly
        (the tick accounting restarts its count from the end of the last step). :meth:`reset`
        returns to the speed the wrapper was built with.

        Raises
        ------
        ValueError
            A speed outside :data:`SPEED_RANGE`.
        """
        self._set_speed(check_speed(speed))

    def _set_speed(self, speed: float) -> None:
        self._segment_start_s += self._segment_steps * self.waypoint_period
        self._segment_steps = 0
        self.speed = float(speed)
        self.waypoint_period = self.base_env.config.policy_period / self.speed

    # ------------------------------------------------------------------ helpers
    @property
    def elapsed_steps(self) -> int:
        """Steps since the last reset."""
        return self._steps

    @property
    def elapsed_ticks(self) -> int:
        """Control ticks since the last reset."""
        return self._ticks

    def _capture(self, tick: int, step_end: bool) -> dict[str, Any]:
        base = self.base_env
        obs, info = base.observe()
        setpoint = np.empty(N_ARM_JOINTS + 1, dtype=np.float32)
        setpoint[:N_ARM_JOINTS] = base.setpoint[0]
        setpoint[N_ARM_JOINTS] = base.gripper_target
        return {
            "time": base.sim_time,
            "tick": tick,
            "step_end": step_end,
            "obs": obs,
            "info": info,
            "setpoint": setpoint,
        }

    def _validate(self, action: np.ndarray) -> np.ndarray:
        array = np.asarray(action, dtype=np.float64)
        expected = (N_ARM_JOINTS + 1,) if self.preview == 1 else (self.preview, N_ARM_JOINTS + 1)
        if array.shape != expected:
            raise ValueError(
                f"action must have shape {expected} (preview={self.preview}: "
                f"{'one waypoint' if self.preview == 1 else 'the next waypoints'} of 8 arm "
                f"joints [rad] and the gripper opening [m]); got shape {array.shape}"
            )
        rows = array.reshape(-1, N_ARM_JOINTS + 1)
        for i, row in enumerate(rows):
            try:
                self._waypoints[i] = self.base_env.validate_action(row)
            except ValueError as error:
                where = "" if self.preview == 1 else f"waypoint {i}: "
                raise ValueError(f"{where}{error}") from None
        return self._waypoints

    def _new_log(self, n: int) -> dict[str, np.ndarray]:
        joints = (n, N_ARM_JOINTS)
        return {
            "time": np.empty(n),
            "position": np.empty(joints),
            "velocity": np.empty(joints),
            "setpoint_position": np.empty(joints),
            "setpoint_velocity": np.empty(joints),
            "setpoint_acceleration": np.empty(joints),
            "gripper_opening": np.empty(n),
            "gripper_target": np.empty(n),
            "qp_sent": np.zeros(n, dtype=bool),
            "fallback": np.zeros(n, dtype=bool),
        }


def make_smoothed_env(
    speed: float = 2.0,
    smoother: str = "mpc",
    preview: int = 1,
    smoother_options: Mapping[str, Any] | None = None,
    governor: SpeedGovernor | Mapping[str, Any] | None = None,
    **env_kwargs: Any,
) -> SpeedSmoothingWrapper:
    """Build a ``GarmentPickPlaceEnv`` wrapped in a :class:`SpeedSmoothingWrapper`.

    The entry point of ``dpl_aug_env/GarmentPickPlaceSmooth-v0``, so that
    ``gym.make("dpl_aug_env/GarmentPickPlaceSmooth-v0", speed=2.0, smoother="mpc")`` gives the
    sped-up, smoothed task (``gym.make`` adds the time limit around it, in wrapper steps).

    Parameters
    ----------
    speed, smoother, preview, governor
        See :class:`SpeedSmoothingWrapper`.
    smoother_options : mapping, optional
        Smoother options (e.g. ``{"solver": "osqp", "R1": 1.0}``).
    **env_kwargs
        Passed to :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv` (``obs_mode``, ``image_size``,
        ``render_mode``, ...).
    """
    env = GarmentPickPlaceEnv(**env_kwargs)
    return SpeedSmoothingWrapper(
        env,
        speed=speed,
        smoother=smoother,
        preview=preview,
        governor=governor,
        **dict(smoother_options or {}),
    )
