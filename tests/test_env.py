"""The garment pick-and-place environment: API conformance, determinism, inputs, the tick API."""

import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from checkers import JOINT_TARGET_ACTIONS, check_env_strictly

from dpl_aug_env.envs import (
    GarmentPickPlaceConfig,
    GarmentPickPlaceEnv,
    ScriptedDemonstrator,
    scene,
)
from dpl_aug_env.robot import ARM_JOINT_NAMES, N_ARM_JOINTS, arm_limits


def test_make_without_prior_import():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('dpl_aug_env:dpl_aug_env/GarmentPickPlace-v0', obs_mode='state')\n"
        "obs, info = env.reset(seed=0)\n"
        "assert env.spec.max_episode_steps == 400\n"
        "print(sorted(obs))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "agent_pos" in out.stdout


@pytest.mark.slow
@pytest.mark.parametrize("obs_mode", ["pixels", "state"])
def test_gymnasium_check_env(obs_mode):
    from gymnasium.utils.env_checker import check_env

    env = GarmentPickPlaceEnv(obs_mode=obs_mode)
    check_env_strictly(check_env, env, JOINT_TARGET_ACTIONS, skip_render_check=True)
    env.close()


def test_sb3_check_env(pixel_env):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    check_env_strictly(check_env, pixel_env, JOINT_TARGET_ACTIONS, warn=True)


def test_spaces_and_dtypes(pixel_env):
    obs, info = pixel_env.reset(seed=1)
    assert pixel_env.action_space.dtype == np.float32
    assert pixel_env.action_space.shape == (N_ARM_JOINTS + 1,)
    assert obs["pixels"].dtype == np.uint8 and obs["pixels"].shape == (64, 64, 3)
    assert obs["agent_pos"].dtype == np.float32 and obs["agent_pos"].shape == (9,)
    assert pixel_env.observation_space.contains(obs)
    limits = arm_limits()
    np.testing.assert_allclose(pixel_env.action_space.low[:8], limits.position_min, rtol=1e-6)
    np.testing.assert_allclose(pixel_env.action_space.high[:8], limits.position_max, rtol=1e-6)
    for key in (
        "reward_reach",
        "reward_grasp",
        "reward_lift",
        "reward_place",
        "reward_success",
        "is_success",
        "task_time",
    ):
        assert key in info
    assert obs["pixels"].std() > 5, "the head camera should see a structured scene"


def test_privileged_observation():
    env = GarmentPickPlaceEnv(obs_mode="privileged", image_size=32)
    obs, _ = env.reset(seed=0)
    assert obs["pixels"].shape == (32, 32, 3)
    np.testing.assert_allclose(obs["garment_pos"], env.garment_vertices().mean(0), atol=1e-6)
    np.testing.assert_allclose(obs["gripper_pos"], env.gripper_position(), atol=1e-6)
    env.close()


def test_seeded_reset_is_bitwise_reproducible(pixel_env):
    action = pixel_env.action_space.sample()
    runs = []
    for _ in range(2):
        obs, _ = pixel_env.reset(seed=123)
        obs2, reward, *_ = pixel_env.step(action)
        runs.append((obs, obs2, reward, pixel_env.data.qpos.copy()))
    (a0, a1, ra, qa), (b0, b1, rb, qb) = runs
    for key in a0:
        assert np.array_equal(a0[key], b0[key]), key
        assert np.array_equal(a1[key], b1[key]), key
    assert ra == rb
    assert np.array_equal(qa, qb)


def test_different_seeds_place_the_garment_differently(state_env):
    state_env.reset(seed=0)
    first = state_env.garment_vertices()
    state_env.reset(seed=1)
    assert np.abs(state_env.garment_vertices() - first).max() > 0.01


def test_garment_settles_inside_the_drum(state_env):
    for seed in range(3):
        state_env.reset(seed=seed)
        vertices = state_env.garment_vertices()
        radial = np.hypot(vertices[:, 1] - scene.DRUM_AXIS_Y, vertices[:, 2] - scene.DRUM_AXIS_Z)
        assert radial.max() < scene.DRUM_RADIUS + 0.02  # 16 flat panels: corners lie further out
        assert vertices[:, 0].min() > scene.DRUM_X_RANGE[0] - 0.01
        assert vertices[:, 2].min() < scene.DRUM_AXIS_Z - 0.15, "the garment lies on the floor"
        speed = np.abs(state_env.data.qvel[state_env._garment_dof_index]).max()
        assert speed < 0.5, "settled, not falling"


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(8), "shape"),
        (np.zeros((9, 1)), "shape"),
        (np.r_[np.zeros(8), np.nan], "gripper=nan"),
        (np.r_[np.inf, np.zeros(8)], "j1_shoulder_pitch=inf"),
    ],
)
def test_bad_actions_raise(state_env, action, message):
    state_env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        state_env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"obs_mode": "depth"}, "obs_mode"),
        ({"render_mode": "human"}, "render_mode"),
        ({"garment_resolution": 2}, "resolution"),
        ({"image_size": 4}, "image_size"),
        ({"config": {"physics_timestep": 0.002}}, "GarmentPickPlaceConfig"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GarmentPickPlaceEnv(**kwargs)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"physics_timestep": 0.002}, "integer multiple"),
        ({"control_period": -0.005}, "positive"),
        ({"success_fraction": 1.5}, "success_fraction"),
    ],
)
def test_bad_config_raises(fields, message):
    with pytest.raises(ValueError, match=message):
        GarmentPickPlaceConfig(**fields)


def test_out_of_range_targets_are_clipped(state_env):
    state_env.reset(seed=0)
    limits = arm_limits()
    action = np.r_[limits.position_max + 1.0, 1.0].astype(np.float32)
    state_env.step(action)
    setpoint, _ = state_env.setpoint
    np.testing.assert_allclose(setpoint, limits.position_max)
    assert state_env.gripper_target == pytest.approx(0.12)
    measured, _ = state_env.measured_state()
    assert np.all(measured <= limits.position_max + 0.05)


def test_tick_api_advances_one_control_period_and_tracks(state_env):
    state_env.reset(seed=0)
    start, _ = state_env.measured_state()
    target = start.copy()
    target[3] -= 0.2  # the elbow
    t0 = state_env.sim_time
    for _ in range(60):
        state_env.tick(target, np.zeros(N_ARM_JOINTS), gripper=0.09)
    assert state_env.sim_time - t0 == pytest.approx(60 * state_env.config.control_period)
    measured, velocity = state_env.measured_state()
    assert measured.shape == velocity.shape == (N_ARM_JOINTS,)
    assert abs(measured[3] - target[3]) < 0.02, "the servo reaches the setpoint"
    assert abs(measured[3] - start[3]) > 0.15
    obs, reward, _, truncated, _ = state_env.finish_step()
    assert np.allclose(obs["agent_pos"][:8], measured, atol=1e-5)
    assert truncated is False and isinstance(reward, float)


def test_step_equals_linear_interpolation_through_ticks():
    env_a = GarmentPickPlaceEnv(obs_mode="state")
    env_b = GarmentPickPlaceEnv(obs_mode="state")
    env_a.reset(seed=5)
    env_b.reset(seed=5)
    start, _ = env_b.setpoint
    target = np.r_[start + 0.1, 0.05]
    env_a.step(target.astype(np.float32))
    n = env_b.config.ticks_per_step
    goal = target[:8].astype(np.float32).astype(np.float64)
    velocity = (goal - start) / env_b.config.policy_period
    for k in range(1, n + 1):
        env_b.tick(start + (goal - start) * (k / n), velocity, float(np.float32(0.05)))
    assert np.array_equal(env_a.data.qpos, env_b.data.qpos)


def test_limits_match_the_compiled_model(state_env):
    model = state_env.model
    limits = arm_limits()
    for i, name in enumerate(ARM_JOINT_NAMES):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert model.jnt_range[j, 0] == pytest.approx(limits.position_min[i])
        assert model.jnt_range[j, 1] == pytest.approx(limits.position_max[i])
        assert model.jnt_actfrcrange[j, 1] == pytest.approx(limits.torque_max[i])
    assert np.all(limits.velocity_max > 0) and np.all(limits.acceleration_max > 0)


def test_no_weld_or_adhesion_in_the_model(state_env):
    model = state_env.model
    welds = [i for i in range(model.neq) if model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD]
    assert welds == []
    assert np.all(model.geom_gap == 0)
    assert not hasattr(model, "geom_adhesion") or np.all(model.geom_adhesion == 0)


def test_render_rgb_array():
    env = gym.make(
        "dpl_aug_env/GarmentPickPlace-v0",
        render_mode="rgb_array",
        obs_mode="state",
        config=GarmentPickPlaceConfig(render_size=(120, 160)),
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    env.close()


@pytest.mark.slow
def test_scripted_grasp_lifts_the_garment_off_the_drum_floor(state_env):
    state_env.reset(seed=0)
    floor = state_env.garment_vertices()[:, 2].min()
    expert = ScriptedDemonstrator(state_env, style="clean", seed=0)
    expert.reset()
    grasped_and_lifted = False
    obs = None
    for _ in range(130):
        obs, _, _, _, info = state_env.step(expert.act(obs))
        lowest = state_env.garment_vertices()[:, 2].min()
        if info["is_grasped"] and lowest > floor + 0.05:
            grasped_and_lifted = True
            break
    assert grasped_and_lifted, "the pinch should lift the whole garment off the drum floor"


@pytest.mark.parametrize(
    ("position", "velocity", "message"),
    [
        (np.full(8, np.nan), None, "position setpoint has non-finite"),
        (np.zeros(7), None, r"position setpoint must have shape \(8,\)"),
        (np.zeros(8), np.r_[np.zeros(7), np.inf], "velocity setpoint has non-finite"),
    ],
)
def test_tick_rejects_bad_setpoints(state_env, position, velocity, message):
    state_env.reset(seed=0)
    before = state_env.data.qpos.copy()
    with pytest.raises(ValueError, match=message):
        state_env.tick(position, velocity)
    assert np.array_equal(state_env.data.qpos, before), "a rejected setpoint changes nothing"


def test_tick_rejects_a_non_finite_gripper_target_and_complex_setpoints(state_env):
    state_env.reset(seed=0)
    before = state_env.data.qpos.copy()
    position = state_env.setpoint[0]
    for gripper in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="gripper target must be a finite number"):
            state_env.tick(position, None, gripper=gripper)
    with pytest.raises(ValueError, match="must be real"):
        state_env.tick(position.astype(complex), None)
    assert np.array_equal(state_env.data.qpos, before)


def test_step_rejects_a_complex_action(state_env):
    state_env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be real"):
        state_env.step(np.zeros(9, dtype=complex))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"reach_scale": 0.0}, "reach_scale"),
        ({"success": float("nan")}, "success"),
    ],
)
def test_bad_reward_config_raises(kwargs, message):
    from dpl_aug_env.envs import RewardConfig

    with pytest.raises(ValueError, match=message):
        RewardConfig(**kwargs)


def test_large_render_size_gets_a_framebuffer():
    env = GarmentPickPlaceEnv(
        render_mode="rgb_array",
        obs_mode="state",
        config=GarmentPickPlaceConfig(render_size=(720, 960), settle_time=0.0),
    )
    env.reset(seed=0)
    assert env.render().shape == (720, 960, 3)
    env.close()


@pytest.mark.slow
def test_a_vector_env_forked_after_rendering_fails_clearly_and_spawn_works():
    import functools

    make = functools.partial(
        gym.make, "dpl_aug_env:dpl_aug_env/GarmentPickPlace-v0", image_size=32,
        garment_resolution=7,
    )  # fmt: skip
    env = make()
    first, _ = env.reset(seed=0)  # this process renders
    env.close()
    forked = gym.vector.AsyncVectorEnv([make] * 2, context="fork")
    try:
        with pytest.raises(RuntimeError, match="context='spawn'"):
            forked.reset(seed=[0, 1])
    finally:
        forked.close(terminate=True)
    spawned = gym.vector.AsyncVectorEnv([make] * 2, context="spawn")
    try:
        obs, _ = spawned.reset(seed=[0, 1])
    finally:
        spawned.close()
    np.testing.assert_array_equal(obs["pixels"][0], first["pixels"])


@pytest.mark.slow
def test_arm_washer_contacts_are_counted_per_tick_and_cleared_by_reset(state_env):
    from dpl_aug_env.policies.factory import make_policy
    from dpl_aug_env.rollout import run_episode

    seen = []

    class Count:
        def on_reset(self, env, obs, info):
            seen.append(info["arm_washer_contacts"])

        def on_step(self, env, transition):
            seen.append(transition.info["arm_washer_contacts"])

    policy = make_policy("expert", state_env, seed=0)
    run_episode(state_env, policy, 0, max_steps=145, observers=[Count()])
    counts = np.array(seen)
    assert counts[0] == 0 and np.all(np.diff(counts) >= 0)
    assert counts[110] == 0, "no contact while the hand reaches in and grasps"
    # The demonstrator's palm and wrist brush the door ring while pulling the garment out
    # (steps 116-139 on seed 0): some but not all of those steps' 10 ticks touch.
    assert 0 < counts[140] - counts[110] < 30 * 10
    assert state_env.unwrapped.arm_washer_contact_ticks == counts[-1]
    _, info = state_env.reset(seed=0)
    assert info["arm_washer_contacts"] == 0


def test_env_benchmark_runs_v1_and_v0_on_one_stream():
    from dpl_aug_env.envs.benchmark import run_env_benchmark

    result = run_env_benchmark(steps=4, obs_mode="state", repeats=1, garment_resolution=7)
    assert result["env_id"].endswith("-v1") and result["baseline_env_id"].endswith("-v0")
    for key in ("realtime_factor", "v0_realtime_factor", "mj_step_realtime_factor",
                "v0_mj_step_realtime_factor", "speedup_vs_v0"):  # fmt: skip
        assert np.isfinite(result[key]) and result[key] > 0, key
    assert result["speedup_vs_v0"] == result["realtime_factor"] / result["v0_realtime_factor"]
    # The bare mj_step replay follows the env's own trajectory (the same physics).
    assert result["baseline_state_drift"] < 1e-6 and result["v0_baseline_state_drift"] < 1e-6
    assert result["stream_env_id"] == result["env_id"]
    other = run_env_benchmark(steps=2, obs_mode="state", repeats=1, garment_resolution=5,
                              stream_env_id=result["baseline_env_id"])  # fmt: skip
    assert other["stream_env_id"] == result["baseline_env_id"]
    with pytest.raises(ValueError, match="stream_env_id must be"):
        run_env_benchmark(steps=2, stream_env_id="dpl_aug_env/Nope-v0")


@pytest.mark.slow
def test_the_bare_mj_step_replay_of_v1_follows_the_env_through_the_grasp():
    # v1 runs the noslip iterations only while a pad touches the garment: the replay must too,
    # or it simulates another grasp (5 cm apart after 10 s) and times other physics.
    from dpl_aug_env.envs.benchmark import V1, _make, _stream, _time_once

    env = _make(V1, "state", 9)
    try:
        actions = _stream(env, 75, 0)  # the demonstrator pinches the cloth at step 69 on seed 0
        _, _, drift = _time_once(env, actions, 0)
        assert env.garment_contacts() != (False, False)
    finally:
        env.close()
    assert drift == 0.0


_PIXELS_DIGEST = """
import hashlib, gymnasium as gym, dpl_aug_env, os
env = gym.make("dpl_aug_env/GarmentPickPlace-v1")
obs, _ = env.reset(seed=0)
digest = hashlib.sha256(obs["pixels"].tobytes())
for _ in range(5):
    obs, *_ = env.step(env.action_space.sample() * 0 + obs["agent_pos"])
    digest.update(obs["pixels"].tobytes())
print(os.environ["LP_NUM_THREADS"], digest.hexdigest())
"""


@pytest.mark.slow
def test_the_package_keeps_llvmpipe_to_one_thread_and_the_pixels_do_not_depend_on_it():
    import os
    import subprocess
    import sys

    def run(threads):
        env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
        if threads is not None:
            env["LP_NUM_THREADS"] = threads
        out = subprocess.run([sys.executable, "-c", _PIXELS_DIGEST], env=env, check=True,
                             capture_output=True, text=True).stdout.split()  # fmt: skip
        return out[0], out[1]

    default, one = run(None)
    assert default == "1"  # set by `import dpl_aug_env` when the user has not set it
    chosen, two = run("2")
    assert chosen == "2"  # a user's own setting is kept
    assert one == two  # the rasteriser's thread count changes no pixel
