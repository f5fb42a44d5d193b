"""SpeedSmoothingWrapper over the real environment."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

from dpl_aug_env.envs import GarmentPickPlaceEnv
from dpl_aug_env.envs.expert import ScriptedDemonstrator
from dpl_aug_env.smoothing import make_smoother
from dpl_aug_env.wrappers import (
    SPEED_RANGE,
    TICK_LOG_KEYS,
    SpeedSmoothingWrapper,
    stack_tick_logs,
)


@pytest.fixture(scope="module")
def base_env():
    env = GarmentPickPlaceEnv(obs_mode="state")
    yield env
    env.close()


def _demo_actions(env, seed, n):
    agent = ScriptedDemonstrator(env, seed=seed)
    agent.reset(seed=seed)
    return agent.plan[:n]


def test_time_accounting_carries_fractional_ticks(base_env):
    # At 3x a waypoint lasts 100/3 ms = 6.67 ticks of 5 ms.
    wrapper = SpeedSmoothingWrapper(base_env, speed=3.0, smoother="linear")
    wrapper.reset(seed=0)
    actions = _demo_actions(base_env, 0, 12)
    counts = []
    for m, action in enumerate(actions, start=1):
        _, _, _, _, info = wrapper.step(action)
        counts.append(info["n_ticks"])
        assert wrapper.elapsed_ticks == math.floor(m * (0.1 / 3) / 0.005 + 1e-9)
        assert base_env.sim_time == pytest.approx(wrapper.elapsed_ticks * 0.005, abs=1e-9)
        assert len(info["ticks"]["time"]) == info["n_ticks"]
    assert set(counts) == {6, 7}
    assert sum(counts) == 80  # 12 waypoints x 33.3 ms = 400 ms exactly
    np.testing.assert_allclose(np.diff(stack_tick_logs([info["ticks"]])["time"]), 0.005)


def test_captures_keep_the_grid_through_speed_changes(base_env):
    wrapper = SpeedSmoothingWrapper(base_env, speed=1.5, smoother="linear", capture_period=0.1)
    actions = _demo_actions(base_env, 0, 10)
    for _ in range(2):  # the second episode checks that reset restores the speed
        wrapper.reset(seed=0)
        assert wrapper.speed == 1.5
        captures, ticks_after = [], []
        for m, action in enumerate(actions):
            if m == 5:
                wrapper.set_speed(2.5)
            _, _, _, _, info = wrapper.step(action)
            captures += info["captures"]
            ticks_after.append(wrapper.elapsed_ticks)
            assert info["speed"] == (1.5 if m < 5 else 2.5)
        # 5 x 66.7 ms, then 5 x 40 ms: 533.3 ms, 106 whole ticks.
        assert ticks_after[4] == 66 and ticks_after[-1] == 106
        assert [c["tick"] for c in captures] == [20, 40, 60, 80, 100]
        np.testing.assert_allclose([c["time"] for c in captures], [0.1, 0.2, 0.3, 0.4, 0.5])
        # 0.2 s ends step 3 (3 x 66.7 ms); the others fall inside steps.
        assert [c["step_end"] for c in captures] == [False, True, False, False, False]
        for capture in captures:
            assert capture["obs"]["agent_pos"].shape == (9,) and "is_success" in capture["info"]
            assert capture["setpoint"].dtype == np.float32
    with pytest.raises(ValueError, match="speed"):
        wrapper.set_speed(0.0)


def test_slow_speed_runs_more_ticks(base_env):
    wrapper = SpeedSmoothingWrapper(base_env, speed=0.7, smoother="zoh")
    wrapper.reset(seed=0)
    counts = [wrapper.step(a)[4]["n_ticks"] for a in _demo_actions(base_env, 0, 7)]
    assert sum(counts) == 200  # 7 x (100 / 0.7) ms = 1 s
    assert set(counts) <= {28, 29}


def test_linear_at_1x_matches_env_step():
    reference_env = GarmentPickPlaceEnv(obs_mode="state")
    wrapped_env = GarmentPickPlaceEnv(obs_mode="state")
    try:
        reference_env.reset(seed=3)
        wrapper = SpeedSmoothingWrapper(wrapped_env, speed=1.0, smoother="linear")
        wrapper.reset(seed=3)
        for action in _demo_actions(reference_env, 3, 25):
            obs_ref, *_ = reference_env.step(action)
            obs, *_ = wrapper.step(action)
            np.testing.assert_allclose(obs["agent_pos"], obs_ref["agent_pos"], atol=1e-6)
        np.testing.assert_allclose(wrapped_env.data.qpos, reference_env.data.qpos, atol=1e-7)
    finally:
        reference_env.close()
        wrapped_env.close()


def test_setpoints_respect_joint_bounds(base_env):
    limits = base_env.arm_limits
    wrapper = SpeedSmoothingWrapper(base_env, speed=4.0, smoother="mpc")
    wrapper.reset(seed=1)
    far = [np.append(limits.position_max + 1.0, 0.05), np.append(limits.position_min - 1.0, 0.0)]
    logs = []
    for k in range(16):
        logs.append(wrapper.step(far[(k // 4) % 2])[4]["ticks"])
    log = stack_tick_logs(logs)
    tol = 1e-9
    assert (log["setpoint_position"] <= limits.position_max + tol).all()
    assert (log["setpoint_position"] >= limits.position_min - tol).all()
    assert (np.abs(log["setpoint_velocity"]) <= limits.velocity_max + tol).all()
    assert (np.abs(log["setpoint_acceleration"]) <= limits.acceleration_max + 1e-6).all()
    # The bounds bind on this stream: the QP path is exercised, not just the unconstrained one.
    assert wrapper.smoother.stats_summary()["qp_ticks"] > 0


def test_reset_clears_state_bit_identically(base_env):
    actions = _demo_actions(base_env, 2, 15)

    def run(wrapper):
        wrapper.reset(seed=2)
        return stack_tick_logs([wrapper.step(a)[4]["ticks"] for a in actions])

    wrapper = SpeedSmoothingWrapper(base_env, speed=2.0, smoother="mpc", preview=1)
    first = run(wrapper)
    # Dirty every state: steps, ticks, the MPC's warm start and previous input.
    wrapper.reset(seed=5)
    for a in _demo_actions(base_env, 5, 9):
        wrapper.step(a)
    second = run(wrapper)
    fresh = run(SpeedSmoothingWrapper(base_env, speed=2.0, smoother="mpc", preview=1))
    for key in ("position", "velocity", "setpoint_position", "setpoint_acceleration", "time"):
        assert np.array_equal(first[key], second[key]), key
        assert np.array_equal(first[key], fresh[key]), key
    assert wrapper.elapsed_steps == 15


def test_chunk_actions_and_preview(base_env):
    wrapper = SpeedSmoothingWrapper(base_env, speed=2.0, smoother="mpc", preview=4)
    assert wrapper.action_space.shape == (4, 9)
    assert wrapper.action_space.dtype == np.float32
    obs, _ = wrapper.reset(seed=0)
    agent = ScriptedDemonstrator(base_env, seed=0)
    agent.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4, 9\)"):
        wrapper.step(agent.reference(obs, 3))
    with_preview = []
    for _ in range(10):
        chunk = agent.reference(obs, 4)
        agent.act(obs)
        assert wrapper.action_space.contains(chunk)
        obs, _, _, _, info = wrapper.step(chunk)
        with_preview.append(info["ticks"]["setpoint_position"])
    single = SpeedSmoothingWrapper(base_env, speed=2.0, smoother="mpc", preview=1)
    assert single.action_space.shape == (9,)
    single.reset(seed=0)
    without = [single.step(row)[4]["ticks"]["setpoint_position"] for row in agent.plan[:10]]
    # The MPC plans over its horizon with the preview, so the setpoints differ.
    assert not np.allclose(np.concatenate(with_preview), np.concatenate(without))


def test_nan_and_bad_actions_raise(base_env):
    wrapper = SpeedSmoothingWrapper(base_env, speed=2.0, smoother="linear")
    wrapper.reset(seed=0)
    action = np.append(base_env.setpoint[0], 0.05)
    action[2] = np.nan
    with pytest.raises(ValueError, match="j3"):
        wrapper.step(action)
    with pytest.raises(ValueError, match=r"shape \(9,\)"):
        wrapper.step(np.zeros(8))
    chunked = SpeedSmoothingWrapper(base_env, speed=2.0, smoother="linear", preview=2)
    chunked.reset(seed=0)
    bad = np.tile(np.append(base_env.setpoint[0], 0.05), (2, 1))
    bad[1, 8] = np.inf
    with pytest.raises(ValueError, match="waypoint 1"):
        chunked.step(bad)


def test_failed_solves_fall_back_and_the_episode_continues(base_env):
    limits = base_env.arm_limits
    wrapper = SpeedSmoothingWrapper(
        base_env,
        speed=2.0,
        smoother="mpc",
        solver="osqp",
        solver_options={"max_iter": 1},
        force_qp=True,
    )
    wrapper.reset(seed=0)
    target = np.append(limits.position_max, 0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(4):
            obs, _, _, _, info = wrapper.step(target)
    assert info["ticks"]["fallback"].all()
    assert np.isfinite(obs["agent_pos"]).all()
    log = info["ticks"]
    assert (log["setpoint_position"] <= limits.position_max + 1e-9).all()
    assert wrapper.smoother.stats_summary()["fallbacks"] == wrapper.elapsed_ticks


def test_info_log_and_episode_statistics():
    env = gym.make("dpl_aug_env/GarmentPickPlace-v0", obs_mode="state", max_episode_steps=5)
    wrapper = SpeedSmoothingWrapper(env, speed=2.5, smoother="minjerk")
    assert wrapper.max_episode_steps == 5
    _, info = wrapper.reset(seed=0)
    assert info["waypoint_period"] == pytest.approx(0.04)
    hold = np.append(wrapper.base_env.setpoint[0], 0.09)
    for step in range(1, 6):
        *_, truncated, info = wrapper.step(hold)
        assert set(info["ticks"]) == set(TICK_LOG_KEYS)
        assert info["ticks"]["position"].shape == (8, 8)
        assert truncated == (step == 5)
    assert info["smoother_stats"]["smoother"] == "minjerk"
    assert info["smoother_stats"]["ticks"] == 40
    assert wrapper._saved_kwargs["speed"] == 2.5
    env.close()


def test_record_ticks_off_and_ready_smoother(base_env):
    smoother = make_smoother("linear", 8, 0.005)
    wrapper = SpeedSmoothingWrapper(base_env, speed=1.5, smoother=smoother, record_ticks=False)
    wrapper.reset(seed=0)
    _, _, _, _, info = wrapper.step(np.append(base_env.setpoint[0], 0.05))
    assert "ticks" not in info and info["n_ticks"] == 13
    assert wrapper.smoother is smoother


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"speed": 0.0}, "speed"),
        ({"speed": SPEED_RANGE[1] * 2}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"speed": True}, "speed"),
        ({"preview": 0}, "preview"),
        ({"capture_period": 0.0}, "capture_period"),
        ({"capture_period": float("nan")}, "capture_period"),
        ({"capture_period": True}, "capture_period"),
        ({"capture_period": 0.0125}, "whole number of control periods"),
        ({"smoother": "spline"}, "known"),
        ({"smoother": "mpc", "solver": "no-such-solver"}, "solver"),
        ({"smoother": "mpc", "R1": -1.0}, "R1"),
        ({"smoother": make_smoother("linear", 7)}, "8 joints"),
        ({"smoother": make_smoother("linear", 8, 0.01)}, "control period"),
        ({"smoother": make_smoother("linear", 8), "R1": 1.0}, "ready Smoother"),
    ],
)
def test_bad_arguments_raise(base_env, kwargs, message):
    with pytest.raises(ValueError, match=message):
        SpeedSmoothingWrapper(base_env, **kwargs)


def test_rejects_wrappers_it_would_bypass(base_env):
    inner = gym.wrappers.ClipAction(base_env)
    with pytest.raises(ValueError, match="ClipAction"):
        SpeedSmoothingWrapper(inner)
    with pytest.raises(ValueError, match="GarmentPickPlaceEnv"):
        SpeedSmoothingWrapper(gym.make("CartPole-v1"))


def test_step_before_reset_raises():
    env = GarmentPickPlaceEnv(obs_mode="state")
    wrapper = SpeedSmoothingWrapper(env, smoother="linear")
    with pytest.raises(RuntimeError, match="reset"):
        wrapper.step(np.zeros(9, dtype=np.float32))
    env.close()


@pytest.mark.slow
def test_registered_smooth_env_passes_gymnasium_checks():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(
        "dpl_aug_env/GarmentPickPlaceSmooth-v0",
        speed=1.5,
        smoother="linear",
        obs_mode="state",
        max_episode_steps=3,
    )
    inner = env
    while not isinstance(inner, SpeedSmoothingWrapper):
        inner = inner.env
    assert inner.speed == 1.5 and inner.smoother_name == "linear"
    check_env(inner, skip_render_check=True)
    env.reset(seed=0)
    flags = [env.step(env.action_space.sample())[3] for _ in range(3)]
    assert flags == [False, False, True]  # gym.make's TimeLimit counts the wrapper's steps
    env.close()
