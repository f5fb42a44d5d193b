"""One collection attempt: the episode through the runner, recorded and resampled to the dataset.

:func:`run_attempt` runs attempt ``k`` (seed ``first_seed + k``) through
:func:`dpl_aug_env.rollout.run_episode`; an :class:`EpisodeRecording` observer keeps every
observation, the servo's setpoints, rewards, the policy's waypoints and the wrapper's tick logs;
:func:`resample` turns them into an :class:`~dpl_aug_env.data.store.EpisodeRecord` on the
dataset's grid (:mod:`dpl_aug_env.data.resample`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env.data.config import ENV_SMOOTHER, CollectionConfig, build_policy, make_env
from dpl_aug_env.data.resample import grid_indices
from dpl_aug_env.data.store import EpisodeRecord
from dpl_aug_env.robot import N_ARM_JOINTS
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode


def _scalar_keys(info: Mapping[str, Any]) -> list[str]:
    return sorted(
        k for k, v in info.items() if isinstance(v, bool | int | float | np.bool_ | np.number)
    )


def _setpoint(base: Any) -> np.ndarray:
    position, _ = base.setpoint
    return np.append(position, base.gripper_target).astype(np.float32)


class EpisodeRecording(EpisodeObserver):
    """Everything a dataset episode is made from, per policy step (and per tick, if logged)."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self.observations: list[dict[str, np.ndarray]] = []
        self.infos: list[dict[str, Any]] = []
        self.setpoints: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.waypoints: list[np.ndarray] = []
        self.ticks: list[Mapping[str, np.ndarray]] = []
        self.tick_counts = [0]
        self.terminated = False
        self.last_info: Mapping[str, Any] = {}
        self.captured = False
        self.frames: list[dict[str, np.ndarray]] = []
        self.frame_infos: list[dict[str, Any]] = []
        self.frame_setpoints: list[np.ndarray] = []
        self.frame_steps: list[int] = []
        self.frame_ticks: list[int] = []

    def on_reset(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        """Keep the first observation, its scalar infos and the servo's setpoint."""
        self.keys = _scalar_keys(info)
        self.observations.append(obs)
        self.infos.append({k: info[k] for k in self.keys})
        self.setpoints.append(_setpoint(env.unwrapped))
        self.last_info = info
        self.frames.append(obs)
        self.frame_infos.append(self.infos[-1])
        self.frame_setpoints.append(self.setpoints[-1])
        self.frame_steps.append(0)
        self.frame_ticks.append(0)

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Keep the step's observation, infos, setpoint, reward, waypoint and tick log."""
        info = transition.info
        self.observations.append(transition.next_obs)
        self.infos.append({k: info[k] for k in self.keys})
        self.setpoints.append(_setpoint(env.unwrapped))
        self.rewards.append(transition.reward)
        self.waypoints.append(transition.action)
        log = info.get("ticks")
        if log is not None:
            self.ticks.append(log)
            self.tick_counts.append(len(log["time"]))
        captures = info.get("captures")
        if captures is not None:
            self.captured = True
            steps = len(self.rewards)
            for capture in captures:
                own = capture["info"]
                self.frames.append(capture["obs"])
                self.frame_infos.append({k: own.get(k, info[k]) for k in self.keys})
                self.frame_setpoints.append(capture["setpoint"])
                self.frame_steps.append(steps if capture["step_end"] else steps - 1)
                self.frame_ticks.append(int(capture["tick"]))
        self.terminated = transition.terminated
        self.last_info = info


def run_attempt(
    config: CollectionConfig, attempt: int, env: gym.Env | None = None
) -> EpisodeRecord:
    """Run one attempt and return it resampled to the dataset period.

    Parameters
    ----------
    config : CollectionConfig
    attempt : int
        Attempt index; the seed is ``config.first_seed + attempt``.
    env : gymnasium.Env, optional
        The env to use (built by :func:`~dpl_aug_env.data.config.make_env`); default: a new
        one, closed afterwards.

    Returns
    -------
    EpisodeRecord
        With ``dataset_steps == 0`` if the episode was shorter than one dataset period.
    """
    if env is None:
        env = make_env(config)
        try:
            return run_attempt(config, attempt, env)
        finally:
            env.close()
    seed = config.first_seed + attempt
    start = time.perf_counter()
    policy = build_policy(config.policy, env, seed)
    recording = EpisodeRecording()
    run_episode(
        env,
        policy,
        seed,
        preview=config.preview,
        max_steps=config.max_steps,
        observers=[recording],
    )
    wall = time.perf_counter() - start
    record = resample(config, env.unwrapped, attempt, seed, recording)
    record.metadata.update(_smoother_metadata(config, env, recording.last_info))
    describe = getattr(policy, "episode_metadata", None)
    if callable(describe):  # what the policy itself did in the episode (JSON-ready)
        record.metadata["policy_record"] = describe()
    record.wall_time_s = wall
    return record


def _grid(config: CollectionConfig, base: Any, episode: EpisodeRecording) -> dict[str, Any]:
    """Return the recording's frames on the dataset grid and where they fall.

    ``observations``, ``infos``, ``setpoints`` (what the frames index), ``times`` [s],
    ``frames`` (the grid's indices into them), ``policy_steps`` (policy steps before each
    frame) and ``tick_index`` (control ticks before each frame; None without a tick log).

    Raises
    ------
    RuntimeError
        If the wrapper's captures are not one dataset period apart.
    """
    if episode.captured:
        # The wrapper observed the env at every grid instant (inside its steps).
        infos = episode.frame_infos
        times = np.array([i["task_time"] for i in infos], dtype=np.float64)
        expected = np.arange(len(times)) * config.dataset_period
        if np.any(np.abs(times - expected) > 0.5 * base.config.control_period):
            raise RuntimeError(
                f"captures are not {config.dataset_period} s apart: {times[:5].tolist()} ... s"
            )
        return {
            "observations": episode.frames,
            "infos": infos,
            "setpoints": episode.frame_setpoints,
            "times": times,
            "frames": np.arange(len(episode.frames)),
            "policy_steps": np.asarray(episode.frame_steps, dtype=np.int64),
            "tick_index": np.asarray(episode.frame_ticks, dtype=np.int64),
        }
    infos = episode.infos
    times = np.array([i["task_time"] for i in infos], dtype=np.float64)
    frames = grid_indices(times, config.dataset_period, 0.5 * base.config.control_period)
    return {
        "observations": episode.observations,
        "infos": infos,
        "setpoints": episode.setpoints,
        "times": times,
        "frames": frames,
        "policy_steps": frames,
        "tick_index": np.cumsum(episode.tick_counts)[frames] if episode.ticks else None,
    }


def _episode_motion(
    config: CollectionConfig,
    base: Any,
    obs_out: dict[str, np.ndarray],
    info_out: dict[str, Any],
    task_time: float | None,
) -> dict[str, Any]:
    """Return the episode's ``motion_metrics`` (dataset frames) and ``motion_metrics_dense``."""
    out: dict[str, Any] = {}
    joints = obs_out.get("agent_pos")
    if joints is not None:
        figures = _motion_metrics(joints[:, :N_ARM_JOINTS], config.dataset_period, task_time)
        if figures is not None:
            out["motion_metrics"] = figures
    if "ticks" in info_out:
        period = base.config.control_period
        figures = _motion_metrics(info_out["ticks"]["position"], period, task_time)
        if figures is not None:
            out["motion_metrics_dense"] = figures
    return out


def resample(
    config: CollectionConfig,
    base: Any,
    attempt: int,
    seed: int,
    episode: EpisodeRecording,
) -> EpisodeRecord:
    """Put a recorded episode on the dataset's grid (see :mod:`dpl_aug_env.data.collect`).

    Parameters
    ----------
    config : CollectionConfig
    base : GarmentPickPlaceEnv
        The unwrapped env (its control period sets the grid's tolerance).
    attempt, seed : int
        The attempt and its seed.
    episode : EpisodeRecording
        What the observer kept.
    """
    rewards, waypoints, ticks = episode.rewards, episode.waypoints, episode.ticks
    terminated = episode.terminated
    final_time = float(episode.infos[-1]["task_time"])
    grid = _grid(config, base, episode)
    observations, infos, setpoints = grid["observations"], grid["infos"], grid["setpoints"]
    times, frames, policy_steps = grid["times"], grid["frames"], grid["policy_steps"]
    tick_index = grid["tick_index"]
    steps = len(frames) - 1
    success = bool(episode.last_info.get("is_success", False))
    cumulative = np.concatenate([[0.0], np.cumsum(rewards)])
    obs_out = {k: np.stack([observations[i][k] for i in frames]) for k in observations[0]}
    info_out: dict[str, Any] = {k: np.asarray([infos[i][k] for i in frames]) for k in infos[0]}
    info_out["policy_step"] = policy_steps
    if waypoints:
        info_out["waypoints"] = np.stack(waypoints)
    if ticks:
        info_out["ticks"] = {k: np.concatenate([log[k] for log in ticks]) for k in ticks[0]}
        info_out["tick_index"] = tick_index
    terminations = np.zeros(steps, dtype=bool)
    truncations = np.zeros(steps, dtype=bool)
    if steps:
        terminations[-1] = terminated
        truncations[-1] = not terminated
    metadata = {
        "attempt": attempt,
        "seed": seed,
        "policy": config.policy_id,
        "speed": config.speed,
        "smoother": config.smoother or ENV_SMOOTHER,
        "preview": config.preview,
        "success": success,
        "terminated": bool(terminated),
        "truncated": bool(not terminated),
        "task_time_s": final_time,
        "policy_steps": len(rewards),
        "dataset_steps": steps,
        "dataset_period": config.dataset_period,
        "dropped_tail_s": final_time - float(times[frames[-1]]),
    }
    if config.governor is not None:
        # The pace the motion ran at: waypoints played per waypoint period of simulated time.
        metadata["governor"] = dict(config.governor)
        metadata["mean_speed"] = len(rewards) * base.config.policy_period / final_time
    metadata.update(
        _episode_motion(config, base, obs_out, info_out, final_time if success else None)
    )
    return EpisodeRecord(
        attempt=attempt,
        seed=seed,
        success=success,
        observations=obs_out,
        actions=np.stack([setpoints[i] for i in frames[1:]]) if steps else np.zeros((0, 9)),
        rewards=cumulative[policy_steps[1:]] - cumulative[policy_steps[:-1]],
        terminations=terminations,
        truncations=truncations,
        infos=info_out,
        metadata=metadata,
    )


def _motion_metrics(
    position: np.ndarray, period: float, task_time: float | None
) -> dict[str, Any] | None:
    """:func:`dpl_aug_env.metrics.motion_metrics` as JSON, or None for too short a motion."""
    from dpl_aug_env.metrics import motion_metrics

    try:
        return motion_metrics(position, period, task_time_s=task_time).to_json()
    except ValueError:
        return None


def _smoother_metadata(
    config: CollectionConfig, env: gym.Env, last_info: Mapping[str, Any]
) -> dict[str, Any]:
    if not config.wrapped:
        return {}
    out: dict[str, Any] = {"smoother_options": dict(config.smoother_options)}
    smoother = getattr(env, "smoother", None)
    solver = getattr(smoother, "solver", None) or config.smoother_options.get("solver")
    if solver is not None:
        out["solver"] = str(solver)
    name = getattr(env, "smoother_name", None)
    if name is not None:
        out["smoother"] = str(name)
    stats = last_info.get("smoother_stats")
    if stats is None and hasattr(smoother, "stats_summary"):  # stopped by max_steps
        stats = smoother.stats_summary()
    if isinstance(stats, Mapping):
        out["smoother_stats"] = dict(stats)
    return out
