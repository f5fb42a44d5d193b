"""``GarmentPickPlace-v2``: v1's task and draws, a gripper that squeezes up to its own limit."""

import gymnasium as gym
import pytest

from dpl_aug_env._registration import ENV_IDS, V1_ENV_ID, V2_ENV_ID
from dpl_aug_env.data.store import demos_dataset_id
from dpl_aug_env.envs import GarmentPickPlaceV2Env, GripperPhysics
from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1
from dpl_aug_env.robot import GRIPPER_OPENING_RANGE
from dpl_aug_env.rollout import env_id_of, make_demonstrator


def _largest_gripper_force(env: gym.Env, ticks: int = 20) -> float:
    """Close the open gripper at once (a step far beyond any force limit); read the force [N]."""
    base = env.unwrapped
    q, _ = base.measured_state()
    largest = 0.0
    for _ in range(ticks):
        base.tick(q, gripper=GRIPPER_OPENING_RANGE[0])
        largest = max(largest, abs(float(base.data.actuator_force[base._gripper_actuator])))
    return largest


@pytest.mark.parametrize(("env_id", "limit"), [(V2_ENV_ID, 20.0), (V1_ENV_ID, 8.0)])
def test_the_gripper_squeezes_up_to_the_version_s_limit(env_id, limit):
    env = gym.make(env_id, obs_mode="state")
    try:
        env.reset(seed=3)
        assert _largest_gripper_force(env) == pytest.approx(limit)
    finally:
        env.close()


def test_a_chosen_limit_is_applied_and_the_draws_are_v1_s():
    v1 = gym.make(V1_ENV_ID, obs_mode="state")
    v2 = gym.make(V2_ENV_ID, obs_mode="state", gripper=GripperPhysics(force_limit=12.5))
    try:
        for seed in (0, 7):
            _, info_1 = v1.reset(seed=seed)
            _, info_2 = v2.reset(seed=seed)
            assert info_2["task"] == info_1["task"]
        assert _largest_gripper_force(v2) == pytest.approx(12.5)
        assert v2.observation_space == v1.observation_space
        assert v2.action_space == v1.action_space
    finally:
        v1.close()
        v2.close()


@pytest.mark.parametrize("bad", [0, -5.0, float("nan"), float("inf"), 250.0, True, "20"])
def test_bad_force_limits_are_refused(bad):
    with pytest.raises(ValueError, match="force_limit"):
        GripperPhysics(force_limit=bad)


def test_a_gripper_of_another_type_is_refused():
    with pytest.raises(ValueError, match="GripperPhysics"):
        GarmentPickPlaceV2Env(gripper=20.0, obs_mode="state")


def test_v2_is_registered_with_its_id_demonstrator_and_dataset():
    assert V2_ENV_ID in ENV_IDS
    env = GarmentPickPlaceV2Env(obs_mode="state")
    try:
        assert env_id_of(env) == V2_ENV_ID
        env.reset(seed=0)
        assert isinstance(make_demonstrator(env, seed=0), ScriptedDemonstratorV1)
    finally:
        env.close()
    assert demos_dataset_id(V2_ENV_ID) == "dpl_aug_env/demos-v2"
