"""Speed of the environment: v1 against v0 on one control stream, and each against bare ``mj_step``.

:func:`run_env_benchmark` records the scripted demonstrator's actions on v0 (a fixed stream, so
the arm moves and touches the cloth), then, in one process, plays that stream through
``env.step`` of each env and replays each env's recorded servo controls with bare
``mujoco.mj_step`` on a copy of its state after reset (no rendering, no servo bookkeeping). The
repeats alternate between the envs, so a change of machine load falls on both; the fastest
repeat of each counts.
"""

from __future__ import annotations

import platform
import time
from typing import Any

import mujoco
import numpy as np

from dpl_aug_env._registration import V0_ENV_ID as V0
from dpl_aug_env._registration import V1_ENV_ID as V1


def _make(env_id: str, obs_mode: str, garment_resolution: int, config: Any = None) -> Any:
    import gymnasium as gym

    extra = {} if config is None else {"config": config}
    return gym.make(
        env_id, obs_mode=obs_mode, garment_resolution=garment_resolution, **extra
    ).unwrapped


def _stream(env: Any, steps: int, seed: int) -> list[np.ndarray]:
    """Return the demonstrator's first ``steps`` actions on ``seed`` (it plans at reset)."""
    from dpl_aug_env.envs.expert import ScriptedDemonstrator

    obs, _ = env.reset(seed=seed)
    expert = ScriptedDemonstrator(env, style="clean", seed=seed)
    expert.reset()
    return [expert.act(obs) for _ in range(steps)]


def _time_once(env: Any, actions: list[np.ndarray], seed: int) -> tuple[float, float, float]:
    """One repeat: wall time of ``env.step`` and of bare ``mj_step`` [s], and their state drift."""
    config = env.config
    controls: list[np.ndarray] = []
    apply_setpoint = env._apply_setpoint

    def recording_apply(apply=apply_setpoint, log=controls) -> None:
        apply()
        log.append(env.data.ctrl.copy())

    env._apply_setpoint = recording_apply  # untimed pass: the servo controls of every tick
    env.reset(seed=seed)
    controls.clear()  # reset's own setpoint is not a tick
    for action in actions:
        env.step(action)
    del env._apply_setpoint
    if len(controls) != len(actions) * config.ticks_per_step:
        raise RuntimeError(f"recorded {len(controls)} ticks, expected {len(actions)} steps' worth")
    env.reset(seed=seed)
    start_data = mujoco.MjData(env.model)
    mujoco.mj_copyData(start_data, env.model, env.data)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    env_time = time.perf_counter() - start
    stream = np.array(controls)
    start = time.perf_counter()
    for ctrl in stream:
        start_data.ctrl[:] = ctrl
        mujoco.mj_step(env.model, start_data, config.substeps)
    raw_time = time.perf_counter() - start
    return env_time, raw_time, float(np.max(np.abs(start_data.qpos - env.data.qpos)))


def run_env_benchmark(
    steps: int = 150,
    garment_resolution: int = 9,
    obs_mode: str = "pixels",
    repeats: int = 3,
    seed: int = 0,
    env_id: str = V1,
    baseline_env_id: str = V0,
    config: Any = None,
) -> dict[str, Any]:
    """Time ``env.step`` of ``env_id`` and ``baseline_env_id`` on one stream, in one process.

    Parameters
    ----------
    steps : int
        Policy steps of the stream (100 ms of simulated time each).
    garment_resolution : int
        Cloth vertices per side.
    obs_mode : str
        ``"pixels"`` renders the head camera every step.
    repeats : int
        Repeats per env (alternating); the fastest counts.
    seed : int
        Seed of the resets and of the stream.
    env_id, baseline_env_id : str
        The env measured and the one it is compared with.
    config : GarmentPickPlaceConfig, optional
        Configuration of the measured env (default: its own), e.g. one physics setting changed.

    Returns
    -------
    dict
        ``realtime_factor`` (simulated seconds per wall second of ``env.step`` of ``env_id``),
        ``mj_step_realtime_factor``, ``overhead_vs_mj_step`` (``env_time / mj_step_time - 1``),
        ``env_step_ms``; the same for the baseline with the prefix ``v0_``; ``speedup_vs_v0``
        (``realtime_factor / v0_realtime_factor``), and the configuration.
    """
    if steps < 1 or repeats < 1:
        raise ValueError(f"steps and repeats must be >= 1, got steps={steps}, repeats={repeats}")
    envs = {
        "measured": _make(env_id, obs_mode, garment_resolution, config),
        "baseline": _make(baseline_env_id, obs_mode, garment_resolution),
    }
    try:
        actions = _stream(envs["baseline"], steps, seed)
        times: dict[str, list[tuple[float, float, float]]] = {key: [] for key in envs}
        for _ in range(repeats):
            for key, env in envs.items():
                times[key].append(_time_once(env, actions, seed))
        config = envs["measured"].config
        simulated = steps * config.policy_period
        figures: dict[str, dict[str, float]] = {}
        for key, runs in times.items():
            env_time = min(r[0] for r in runs)
            raw_time = min(r[1] for r in runs)
            figures[key] = {
                "realtime_factor": simulated / env_time,
                "mj_step_realtime_factor": simulated / raw_time,
                "overhead_vs_mj_step": env_time / raw_time - 1.0,
                "env_step_ms": 1e3 * env_time / steps,
                "baseline_state_drift": max(r[2] for r in runs),
            }
        physics_timestep = {key: env.config.physics_timestep for key, env in envs.items()}
    finally:
        for env in envs.values():
            env.close()
    measured, baseline = figures["measured"], figures["baseline"]
    return {
        **measured,
        **{f"v0_{key}": value for key, value in baseline.items()},
        "speedup_vs_v0": measured["realtime_factor"] / baseline["realtime_factor"],
        "env_id": env_id,
        "baseline_env_id": baseline_env_id,
        "steps": steps,
        "simulated_s": simulated,
        "garment_resolution": garment_resolution,
        "obs_mode": obs_mode,
        "physics_timestep_s": physics_timestep["measured"],
        "v0_physics_timestep_s": physics_timestep["baseline"],
        "control_period_s": config.control_period,
        "repeats": repeats,
        "mujoco": mujoco.__version__,
        "machine": platform.machine(),
    }


__all__ = ["V0", "V1", "run_env_benchmark"]
