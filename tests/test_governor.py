"""SpeedGovernor: the speed per step, the wrapper playing it, a dataset recorded under it."""

import gymnasium as gym
import numpy as np
import pytest

from dpl_aug_env.data import collect, episode_metadata, open_dataset, package_metadata
from dpl_aug_env.envs import GarmentPickPlaceEnv
from dpl_aug_env.envs.expert import ScriptedDemonstrator
from dpl_aug_env.evaluation import make_policy
from dpl_aug_env.playback import Playback
from dpl_aug_env.wrappers import SpeedGovernor, SpeedSmoothingWrapper

LIMIT = np.full(8, 2.0)  # rad/s
PERIOD = 0.1  # s


def _waypoint(joint_step=0.0, joint=0, gripper=0.04):
    out = np.zeros(9)
    out[joint] = joint_step
    out[8] = gripper
    return out


def test_free_motion_runs_at_the_top_speed_and_a_fast_joint_is_held_to_its_share():
    governor = SpeedGovernor(max_speed=3.0, velocity_fraction=0.5)
    start = _waypoint()
    assert governor.speed(start, start, LIMIT, PERIOD) == 3.0
    assert governor.speed(start, _waypoint(0.02), LIMIT, PERIOD) == 3.0  # 0.6 rad/s at 3x
    # 0.05 rad in one step: at s the mean velocity is 0.5 s rad/s, held to 0.5 x 2 rad/s.
    speed = governor.speed(start, _waypoint(0.05, joint=5), LIMIT, PERIOD)
    assert speed == pytest.approx(2.0)
    assert 0.05 * speed / PERIOD == pytest.approx(0.5 * LIMIT[5])
    # Never below min_speed, even when 1x would already exceed the share.
    assert governor.speed(start, _waypoint(0.5), LIMIT, PERIOD) == 1.0
    floor = SpeedGovernor(3.0, min_speed=1.5, gripper_speed=1.5)
    assert floor.speed(start, _waypoint(0.5), LIMIT, PERIOD) == 1.5


def test_a_moving_gripper_caps_the_speed():
    governor = SpeedGovernor(max_speed=3.0, gripper_speed=1.25)
    start = _waypoint(gripper=0.04)
    assert governor.speed(start, _waypoint(gripper=0.0), LIMIT, PERIOD) == 1.25
    assert governor.speed(start, _waypoint(gripper=0.039), LIMIT, PERIOD) == 3.0  # within 2 mm
    free = SpeedGovernor(max_speed=3.0, gripper_speed=None)
    assert free.speed(start, _waypoint(gripper=0.0), LIMIT, PERIOD) == 3.0


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"max_speed": 9.0}, "speed must be a real number"),
        ({"max_speed": 2.0, "min_speed": 2.5}, "must not exceed max_speed"),
        ({"max_speed": 2.0, "velocity_fraction": 0.0}, "velocity_fraction"),
        ({"max_speed": 2.0, "velocity_fraction": float("nan")}, "velocity_fraction"),
        ({"max_speed": 2.0, "gripper_speed": 3.0}, "gripper_speed must be None or in"),
        ({"max_speed": 2.0, "gripper_tolerance": -1.0}, "gripper_tolerance"),
        ({"max_speed": 2.0, "fast": True}, "unknown governor settings"),
    ],
)
def test_bad_settings_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        SpeedGovernor.coerce(settings)


def test_the_wrapper_plays_each_step_at_the_governed_speed_and_keeps_time_exact():
    env = GarmentPickPlaceEnv(obs_mode="state")
    governor = SpeedGovernor(max_speed=3.0, velocity_fraction=0.3, gripper_speed=1.0)
    wrapper = SpeedSmoothingWrapper(env, speed=2.0, smoother="mpc", governor=governor.to_dict())
    try:
        agent = ScriptedDemonstrator(env, seed=2)
        wrapper.reset(seed=2)
        agent.reset(seed=2)
        previous = np.append(env.setpoint[0], env.gripper_target)
        limit = env.arm_limits.velocity_max
        elapsed, speeds = 0.0, []
        for _ in range(60):
            action = agent.act(None)
            expected = governor.speed(previous, action, limit, env.config.policy_period)
            _, _, _, _, info = wrapper.step(action)
            assert info["speed"] == expected
            speeds.append(info["speed"])
            elapsed += env.config.policy_period / info["speed"]
            # The executed time is the sum of the steps' durations, to the tick.
            assert wrapper.elapsed_ticks == int(
                np.floor(elapsed / env.config.control_period + 1e-9)
            )
            previous = np.asarray(action, dtype=np.float64)
        assert min(speeds) < 3.0 and max(speeds) == 3.0  # it varied
    finally:
        wrapper.close()


def test_a_dataset_recorded_under_a_varying_speed_holds_the_grid_frames(tmp_path):
    governor = {"max_speed": 3.0, "velocity_fraction": 0.3, "gripper_speed": 1.0}
    collect(
        "expert", "dpl_aug_env/governed-v0", root=tmp_path, episodes=1,
        playback=Playback(2.0, "mpc", preview=1), governor=governor, max_steps=40, keep="all",
        progress=False, env_kwargs={"image_size": 32},
    )  # fmt: skip
    dataset = open_dataset("dpl_aug_env/governed-v0", tmp_path)
    episode = dataset[0]
    ticks = episode.infos["ticks"]
    # Every frame sits on the 100 ms grid; its joints and its action are the tick log's there.
    at = episode.infos["tick_index"][1:] - 1
    np.testing.assert_allclose(ticks["time"][at], np.arange(1, len(at) + 1) * 0.1, atol=1e-9)
    np.testing.assert_allclose(episode.infos["task_time"], np.arange(len(at) + 1) * 0.1, atol=1e-9)
    np.testing.assert_array_equal(
        episode.observations["agent_pos"][1:, :8], ticks["position"][at].astype(np.float32)
    )
    # The same episode through the wrapper directly: the speed of each step and the steps the
    # 100 ms captures fall in.
    env = SpeedSmoothingWrapper(
        gym.make("dpl_aug_env/GarmentPickPlace-v1", obs_mode="pixels", image_size=32),
        speed=2.0, smoother="mpc", governor=governor, capture_period=0.1,
    )  # fmt: skip
    try:
        agent = make_policy("expert", env, seed=0)
        obs, _ = env.reset(seed=0)
        agent.reset(seed=0)
        speeds, captured_in = [], []
        for _ in range(40):
            obs, _, _, _, info = env.step(agent.act(obs))
            speeds.append(info["speed"])
            captured_in += [info["speed"]] * len(info["captures"])
    finally:
        env.close()
    speeds = np.asarray(speeds)
    assert len(set(speeds.tolist())) > 1
    # A frame's speed is that of the step it fell in (the reset frame: the built speed).
    np.testing.assert_array_equal(episode.infos["speed"], [2.0, *captured_in])
    (meta,) = episode_metadata(dataset)
    assert meta["governor"]["max_speed"] == 3.0
    # The episode lasted the sum of its steps' durations (to the 5 ms tick), so its pace is the
    # harmonic mean of their speeds.
    assert meta["task_time_s"] == pytest.approx(np.sum(0.1 / speeds), abs=0.005)
    assert meta["mean_speed"] == pytest.approx(len(speeds) / np.sum(1.0 / speeds), rel=0.005)
    ours = package_metadata(dataset)
    assert ours["recording"] == "captures" and ours["governor"]["velocity_fraction"] == 0.3
    with pytest.raises(ValueError, match="governor need a smoother"):
        collect("expert", "dpl_aug_env/bad-v0", root=tmp_path, governor=governor,
                progress=False)  # fmt: skip


def test_gym_make_passes_a_governor_to_the_smoothed_env():
    env = gym.make(
        "dpl_aug_env/GarmentPickPlaceSmooth-v0", speed=2.0, smoother="linear", obs_mode="state",
        governor={"max_speed": 4.0},
    )  # fmt: skip
    try:
        env.reset(seed=0)
        held = np.append(env.unwrapped.setpoint[0], env.unwrapped.gripper_target)
        assert env.step(held.astype(np.float32))[4]["speed"] == 4.0  # no motion: the top speed
    finally:
        env.close()
