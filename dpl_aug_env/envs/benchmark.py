"""Speed of the environment: v1 against v0 on one control stream, and each against bare ``mj_step``.

:func:`run_env_benchmark` records a scripted demonstrator's actions, closed loop, in one env
(by default the measured one, so the stream grasps and carries its cloth), then, in one
process, plays that fixed stream through
``env.step`` of each env and replays each env's recorded servo controls with bare
``mujoco.mj_step`` on a copy of its state after reset, with each tick's noslip iterations (no
rendering, no servo bookkeeping; the same physics, so ``baseline_state_drift`` is 0). The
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
    """Return the env's demonstrator's first ``steps`` actions on ``seed``, closed loop.

    An episode that ends sooner is padded with its last action (the arm holds still).
    """
    from dpl_aug_env.policies.factory import make_demonstrator
    from dpl_aug_env.rollout import reset_policy

    obs, _ = env.reset(seed=seed)
    expert = make_demonstrator(env, "clean", seed)
    reset_policy(expert, seed)
    actions: list[np.ndarray] = []
    while len(actions) < steps:
        actions.append(np.array(expert.act(obs), dtype=np.float32))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        if terminated or truncated:
            break
    return actions + [actions[-1]] * (steps - len(actions))


def _time_once(env: Any, actions: list[np.ndarray], seed: int) -> tuple[float, float, float]:
    """One repeat: wall time of ``env.step`` and of bare ``mj_step`` [s], and their state drift."""
    config = env.config
    controls: list[np.ndarray] = []
    noslip: list[int] = []
    apply_setpoint = env._apply_setpoint

    def recording_apply(apply=apply_setpoint, log=controls) -> None:
        apply()
        log.append(env.data.ctrl.copy())
        noslip.append(env._noslip_for_tick())  # v1 runs them only while a pad holds cloth

    env._apply_setpoint = recording_apply  # untimed pass: the servo controls of every tick
    env.reset(seed=seed)
    controls.clear()  # reset's own setpoint is not a tick
    noslip.clear()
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
    options = env.model.opt
    start = time.perf_counter()
    for ctrl, iterations in zip(stream, noslip, strict=True):
        start_data.ctrl[:] = ctrl
        options.noslip_iterations = iterations  # the same physics as env.step's tick
        mujoco.mj_step(env.model, start_data, config.substeps)
    raw_time = time.perf_counter() - start
    return env_time, raw_time, float(np.max(np.abs(start_data.qpos - env.data.qpos)))


def _figures(
    runs: list[tuple[float, float, float]], simulated: float, steps: int
) -> dict[str, float]:
    """Return one env's figures from its repeats' (env time, mj_step time, drift) [s]."""
    env_time = min(r[0] for r in runs)
    raw_time = min(r[1] for r in runs)
    return {
        "realtime_factor": simulated / env_time,
        "mj_step_realtime_factor": simulated / raw_time,
        "overhead_vs_mj_step": env_time / raw_time - 1.0,
        "env_step_ms": 1e3 * env_time / steps,
        "baseline_state_drift": max(r[2] for r in runs),
    }


def run_env_benchmark(
    steps: int = 150,
    garment_resolution: int = 9,
    obs_mode: str = "pixels",
    repeats: int = 3,
    seed: int = 0,
    env_id: str = V1,
    baseline_env_id: str = V0,
    config: Any = None,
    stream_env_id: str | None = None,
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
    stream_env_id : str, optional
        The env whose demonstrator records the stream (``env_id`` or ``baseline_env_id``;
        default ``env_id``). A stream fits its own env's garment and basket: in the other env
        the hand meets the cloth elsewhere, or not at all, so the figure depends on it;
        measure both streams to bound the speed-up.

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
    stream_env_id = stream_env_id or env_id
    if stream_env_id not in (env_id, baseline_env_id):
        raise ValueError(
            f"stream_env_id must be the measured env {env_id!r} or the baseline "
            f"{baseline_env_id!r}, got {stream_env_id!r}"
        )
    envs = {
        "measured": _make(env_id, obs_mode, garment_resolution, config),
        "baseline": _make(baseline_env_id, obs_mode, garment_resolution),
    }
    try:
        source = "measured" if stream_env_id == env_id else "baseline"
        actions = _stream(envs[source], steps, seed)
        times: dict[str, list[tuple[float, float, float]]] = {key: [] for key in envs}
        for _ in range(repeats):
            for key, env in envs.items():
                times[key].append(_time_once(env, actions, seed))
        config = envs["measured"].config
        simulated = steps * config.policy_period
        figures = {key: _figures(runs, simulated, steps) for key, runs in times.items()}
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
        "stream_env_id": stream_env_id,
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
