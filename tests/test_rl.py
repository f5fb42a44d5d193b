"""RL baselines: SB3 conformance of the envs and wrappers, vector-env seeding, short real runs."""

import json

import gymnasium as gym
import numpy as np
import pytest
from checkers import JOINT_TARGET_ACTIONS, check_env_strictly

from dpl_aug_env.envs import GarmentPickPlaceEnv
from dpl_aug_env.envs.reach_grasp import (
    CartesianDeltaAction,
    GarmentReachGraspEnv,
    ReachGraspConfig,
)
from dpl_aug_env.rl import REACH_GRASP_ID, env_factory, normalized
from dpl_aug_env.wrappers import SpeedSmoothingWrapper

sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3.common.env_checker import check_env  # noqa: E402


def test_variant_is_registered_and_sb3_conformant():
    env = gym.make(REACH_GRASP_ID)
    assert env.spec.max_episode_steps == 50
    assert env.action_space.shape == (4,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    assert "pixels" not in env.observation_space.spaces
    check_env_strictly(check_env, env.unwrapped, JOINT_TARGET_ACTIONS, warn=True)
    check_env_strictly(check_env, env, warn=True)
    env.close()


def test_variant_through_mpc_wrapper_with_action_rescaling():
    # Joint-target action, MPC on it, RescaleAction outside the smoothing wrapper.
    env = normalized(SpeedSmoothingWrapper(GarmentReachGraspEnv(), speed=1.0, smoother="mpc"))
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    check_env_strictly(check_env, env, warn=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(9, np.float32))
    assert info["ticks"]["position"].shape == (20, 8)
    # -1 and 1 are the joint range limits.
    base = env.unwrapped
    np.testing.assert_allclose(env.action(np.ones(9, np.float32)), base.action_space.high)
    # The Cartesian action goes outside the smoothing wrapper too.
    cart = CartesianDeltaAction(SpeedSmoothingWrapper(GarmentReachGraspEnv(), smoother="mpc"))
    check_env_strictly(check_env, cart, warn=True)
    with pytest.raises(ValueError, match="absolute"):
        CartesianDeltaAction(SpeedSmoothingWrapper(GarmentReachGraspEnv(), preview=3))


@pytest.mark.parametrize("obs_mode", ["state", "privileged"])
def test_main_env_sb3_check_env_with_rescaled_mpc(obs_mode):
    env = normalized(
        SpeedSmoothingWrapper(
            gym.make("dpl_aug_env/GarmentPickPlace-v0", obs_mode=obs_mode), speed=2.0
        )
    )
    check_env_strictly(check_env, env, warn=True)
    env.close()


def test_variant_reset_is_seeded_and_moves_the_rail():
    env = GarmentReachGraspEnv()
    a, _ = env.reset(seed=3)
    rail_a = env.rail_top
    b, _ = env.reset(seed=3)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(rail_a, env.rail_top)
    env.reset(seed=4)
    assert not np.allclose(rail_a, env.rail_top)
    # The garment hangs on the rail: its centroid is below the rail's top, near it.
    c = a["garment_pos"]
    assert rail_a[2] - 0.12 < c[2] < rail_a[2]
    env.close()


def test_variant_reward_terms_and_a_scripted_pinch_succeeds():
    env = CartesianDeltaAction(GarmentReachGraspEnv())
    base = env.unwrapped
    for seed in (0, 2):
        _, info = env.reset(seed=seed)
        assert info["reward_reach"] < 0 and not info["is_success"]
        for k in range(50):
            target = base.grasp_point()
            above = target + np.array([0.0, 0.0, 0.06])  # approach from above the rail
            goal = target
            if np.linalg.norm((above - env.target)[:2]) > 0.01 and env.target[2] < above[2] - 0.005:
                goal = above
            delta = np.clip((goal - env.target) / env.max_step, -1, 1)
            near = np.linalg.norm(target - base.gripper_position()) < 0.015
            _, reward, terminated, _, info = env.step(np.append(delta, -1.0 if near else 0.6))
            terms = sum(v for k, v in info.items() if k.startswith("reward_"))
            assert reward == pytest.approx(terms)
            if terminated:
                break
        assert info["is_success"] and terminated
        assert info["gripper_opening"] < base.config.pinch_opening
        assert info["reward_success"] == base.config.task_reward.success
    env.close()


def test_variant_config_validation():
    with pytest.raises(ValueError, match="pinch_opening"):
        ReachGraspConfig(pinch_opening=0.5)
    with pytest.raises(ValueError, match="ReachGraspConfig"):
        GarmentReachGraspEnv(config=object())
    with pytest.raises(ValueError, match="action"):
        gym.make(REACH_GRASP_ID, action="polar")
    env = GarmentReachGraspEnv()
    with pytest.raises(ValueError, match="finite"):
        CartesianDeltaAction(env).action(np.array([np.nan, 0, 0, 0]))


def test_main_env_has_no_rail():
    env = GarmentPickPlaceEnv(obs_mode="state")
    import mujoco

    assert mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, "rail") == -1
    env.close()


def test_multi_input_policy_on_pixels_and_joints():
    from stable_baselines3 import PPO
    from stable_baselines3.common.torch_layers import NatureCNN

    env = gym.make(REACH_GRASP_ID, obs_mode="pixels")
    assert set(env.observation_space.spaces) == {"pixels", "agent_pos"}
    check_env_strictly(check_env, env, warn=True)
    model = PPO("MultiInputPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0)
    assert isinstance(model.policy.features_extractor.extractors["pixels"], NatureCNN)
    model.learn(32)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (4,)
    env.close()


def test_ppo_few_hundred_steps_through_mpc_wrapper():
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = gym.make(REACH_GRASP_ID, smoother="mpc", speed=1.0)
    assert isinstance(env.unwrapped, GarmentReachGraspEnv)
    model = PPO("MultiInputPolicy", env, n_steps=128, batch_size=64, n_epochs=2, seed=0)
    model.learn(256)
    assert model.num_timesteps == 256
    env.close()


def _subproc_rollout(seed: int) -> list[np.ndarray]:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = SubprocVecEnv([env_factory(REACH_GRASP_ID, seed, rank) for rank in range(2)])
    vec.seed(seed)
    rng = np.random.default_rng(seed)
    out = [vec.reset()["garment_pos"].copy()]
    for _ in range(3):
        obs, _, _, _ = vec.step(rng.uniform(-1, 1, (2, 4)).astype(np.float32))
        out.append(obs["gripper_pos"].copy())
    vec.close()
    return out


@pytest.mark.slow
def test_subproc_vec_env_seeding_is_reproducible():
    first, second = _subproc_rollout(5), _subproc_rollout(5)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.allclose(first[0][0], first[0][1])  # the two workers got different seeds


def test_async_vector_env_seeding_is_reproducible():
    def rollout() -> list[np.ndarray]:
        vec = gym.vector.AsyncVectorEnv([env_factory(REACH_GRASP_ID, 0, r) for r in range(2)])
        obs, _ = vec.reset(seed=11)
        out = [obs["garment_pos"].copy()]
        for _ in range(3):
            obs, *_ = vec.step(np.full((2, 4), 0.5, np.float32))
            out.append(obs["gripper_pos"].copy())
        vec.close()
        return out

    first, second = rollout(), rollout()
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.allclose(first[0][0], first[0][1])


@pytest.mark.slow
def test_train_checkpoints_resumes_and_logs_curves(tmp_path):
    from dpl_aug_env.rl.train import learning_curve, load_agent, plot_learning_curves, train

    out = tmp_path / "run"
    first = train(
        "ppo",
        None,
        out,
        total_timesteps=256,
        n_envs=2,
        checkpoint_every=128,
        hyperparameters={"n_steps": 64, "n_epochs": 1},
    )
    assert first["timesteps"] == 256 and not first["resumed"]
    assert list((out / "checkpoints").glob("ppo_*_steps.zip"))
    second = train(
        "ppo",
        None,
        out,
        total_timesteps=512,
        n_envs=2,
        hyperparameters={"n_steps": 64, "n_epochs": 1},
    )
    assert second["resumed"] and second["timesteps"] == 512
    assert second["wall_time_s_total"] > second["wall_time_s"]
    curve = learning_curve(out)
    assert len(list((out / "monitor").glob("seg*"))) == 2  # one monitor folder per segment
    assert 300 <= curve["timesteps"][-1] <= 512  # finished episodes over both segments
    assert np.all(np.diff(curve["wall_time_s"]) >= 0)
    assert load_agent(out / "last.zip").num_timesteps == 512
    png = plot_learning_curves({"ppo": out}, tmp_path / "curves.png", random_success=0.1)
    assert png.stat().st_size > 10_000


def test_evaluation_mpc_lowers_jerk_of_random_actions(tmp_path):
    from dpl_aug_env.rl.train import evaluate_policy_motion, plot_evaluation, summary_table

    linear = evaluate_policy_motion("random", smoother="linear", episodes=2, seed=0)
    mpc = evaluate_policy_motion("random", smoother="mpc", episodes=2, seed=0)
    assert linear["episodes"] == mpc["episodes"] == 2
    assert mpc["metrics_all"]["mean_abs_jerk"] < 0.7 * linear["metrics_all"]["mean_abs_jerk"]
    assert set(mpc["metrics_mpc_joints"]) >= {"mean_abs_vel", "mean_abs_acc", "mean_abs_jerk"}
    json.dumps(mpc, default=float)
    rows = [{"label": "random", **linear}, {"label": "random", **mpc}]
    assert summary_table(rows).count("| random |") == 2
    assert plot_evaluation(rows, tmp_path / "eval.png").stat().st_size > 10_000


def test_cli_rl_evaluate_random(tmp_path):
    from dpl_aug_env.cli import main

    out = tmp_path / "eval.json"
    assert main(["rl", "evaluate", "--model", "random", "--episodes", "1", "--json", str(out)]) == 0
    row = json.loads(out.read_text())
    assert row["episodes"] == 1 and row["smoother"] == "mpc"


def test_study_run_specs():
    from dpl_aug_env.rl.study import parse_run, run_name

    assert parse_run("ppo:mpc") == ("ppo", "mpc", None)
    assert parse_run("sac:none:8") == ("sac", None, 8.0)
    assert parse_run("ppo") == ("ppo", None, None)
    assert run_name("sac", None) == "sac_none"
    for bad, message in (
        ("dqn:mpc", r"run 'dqn:mpc': algorithm must be one of \('ppo', 'sac'\)"),
        ("ppo:mpc:lots", "the budget must be a number of minutes"),
        ("ppo:mpc:45", r"the budget must be in \(0, 30\] min"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_run(bad)
