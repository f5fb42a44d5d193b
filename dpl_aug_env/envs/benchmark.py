"""Speed of the environment: real-time factor and overhead against bare ``mj_step`` calls."""

from __future__ import annotations

import platform
import time
from typing import Any

import mujoco
import numpy as np

from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceConfig, GarmentPickPlaceEnv


def run_env_benchmark(
    steps: int = 150,
    garment_resolution: int = 9,
    obs_mode: str = "pixels",
    repeats: int = 3,
    seed: int = 0,
) -> dict[str, Any]:
    """Time ``env.step`` against raw ``mj_step`` for the same simulated time, in one process.

    The env is driven by its scripted demonstrator (so the arm moves and touches the cloth);
    the baseline replays the same number of physics steps with ``mujoco.mj_step`` on a copy of
    the model and data taken after reset, with the same controls, no rendering, no Python
    servo bookkeeping. Each measurement is repeated and the fastest run is kept.

    Returns
    -------
    dict
        ``realtime_factor`` (simulated seconds per wall second of ``env.step``, camera on when
        ``obs_mode`` has pixels), ``mj_step_realtime_factor``, ``overhead_vs_mj_step``
        (``env_time / mj_step_time - 1``; 0.15 means 15 %), plus the configuration.
    """
    from dpl_aug_env.envs.expert import ScriptedDemonstrator

    if steps < 1 or repeats < 1:
        raise ValueError(f"steps and repeats must be >= 1, got steps={steps}, repeats={repeats}")
    env = GarmentPickPlaceEnv(obs_mode=obs_mode, garment_resolution=garment_resolution)
    config: GarmentPickPlaceConfig = env.config
    env_times, raw_times = [], []
    per_tick = config.substeps
    physics_steps = steps * config.ticks_per_step * per_tick
    for _ in range(repeats):
        obs, _ = env.reset(seed=seed)
        expert = ScriptedDemonstrator(env, style="clean", seed=seed)
        expert.reset()
        actions = [expert.act(obs) for _ in range(steps)]
        # Untimed pass: record the servo controls of every tick.
        controls: list[np.ndarray] = []
        apply_setpoint = env._apply_setpoint

        def recording_apply(apply=apply_setpoint, log=controls) -> None:
            apply()
            log.append(env.data.ctrl.copy())

        env._apply_setpoint = recording_apply  # type: ignore[method-assign]
        env.reset(seed=seed)
        controls.clear()  # reset's own setpoint is not a tick
        for action in actions:
            env.step(action)
        del env._apply_setpoint
        if len(controls) != steps * config.ticks_per_step:
            raise RuntimeError(f"recorded {len(controls)} ticks, expected {steps} steps' worth")
        # Timed pass: the same episode through env.step.
        env.reset(seed=seed)
        start_data = mujoco.MjData(env.model)
        mujoco.mj_copyData(start_data, env.model, env.data)
        start = time.perf_counter()
        for action in actions:
            env.step(action)
        env_times.append(time.perf_counter() - start)
        # Baseline: the same physics steps and controls through bare mj_step.
        controls_array = np.array(controls)
        start = time.perf_counter()
        for ctrl in controls_array:
            start_data.ctrl[:] = ctrl
            mujoco.mj_step(env.model, start_data, per_tick)
        raw_times.append(time.perf_counter() - start)
        drift = float(np.max(np.abs(start_data.qpos - env.data.qpos)))
    env.close()
    simulated = physics_steps * config.physics_timestep
    env_time, raw_time = min(env_times), min(raw_times)
    return {
        "realtime_factor": simulated / env_time,
        "mj_step_realtime_factor": simulated / raw_time,
        "overhead_vs_mj_step": env_time / raw_time - 1.0,
        "env_step_ms": 1e3 * env_time / steps,
        "steps": steps,
        "simulated_s": simulated,
        "garment_resolution": garment_resolution,
        "obs_mode": obs_mode,
        "physics_timestep_s": config.physics_timestep,
        "control_period_s": config.control_period,
        "repeats": repeats,
        "mujoco": mujoco.__version__,
        "machine": platform.machine(),
        "baseline_state_drift": drift,
    }
