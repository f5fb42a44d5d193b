"""Takeover episodes: a policy starts, v1's demonstrator takes over from where it left the scene."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dpl_aug_env  # noqa: F401  (registers the envs)
from dpl_aug_env._registration import V0_ENV_ID, V1_ENV_ID
from dpl_aug_env.envs import expert_v1
from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1
from dpl_aug_env.policies.factory import default_checkpoint_for, make_demonstrator
from dpl_aug_env.takeover import Takeover, TakeoverPolicy

CHECKPOINT = default_checkpoint_for(V1_ENV_ID)


@pytest.fixture(scope="module")
def v1_env():
    env = gym.make(V1_ENV_ID, obs_mode="state")
    yield env
    env.close()


def test_takeover_refuses_bad_settings(v1_env, tmp_path):
    with pytest.raises(ValueError, match=r"first_step \(30\) must not exceed last_step \(10\)"):
        Takeover(CHECKPOINT, 30, 10)
    with pytest.raises(ValueError, match="first_step must be an int >= 0"):
        Takeover(CHECKPOINT, -1, 10)
    with pytest.raises(ValueError, match="style must be one of"):
        Takeover(CHECKPOINT, style="robotic")
    with pytest.raises(ValueError, match="is not a file"):
        Takeover(str(tmp_path / "missing.pt"))
    demonstrator = make_demonstrator(v1_env, "clean", 0)
    with pytest.raises(ValueError, match="switch_step must be an int >= 0"):
        TakeoverPolicy(demonstrator, demonstrator, -3)
    v0 = gym.make(V0_ENV_ID, obs_mode="state")
    try:
        with pytest.raises(ValueError, match="cannot take over an episode"):
            TakeoverPolicy(demonstrator, make_demonstrator(v0, "clean", 0), 5)
    finally:
        v0.close()


def test_the_hand_over_step_is_drawn_per_seed_within_its_range():
    factory = Takeover(CHECKPOINT, 20, 150)
    steps = [factory.switch_step(seed) for seed in range(200)]
    assert steps == [factory.switch_step(seed) for seed in range(200)]
    assert min(steps) >= 20 and max(steps) <= 150 and len(set(steps)) > 50
    assert Takeover(CHECKPOINT, 7, 7).switch_step(123) == 7
    assert factory.fingerprint != Takeover(CHECKPOINT, 20, 151).fingerprint
    assert factory.fingerprint == Takeover(CHECKPOINT, 20, 150).fingerprint


def test_the_learner_plays_first_then_the_demonstrator_goes_on_from_its_setpoint(v1_env):
    obs, _ = v1_env.reset(seed=2)
    learner = ScriptedDemonstratorV1(v1_env, style="clean", seed=9)
    learner.reset(seed=9)
    expected = learner.plan[:40].astype(np.float32)
    learner.reset(seed=9)
    policy = TakeoverPolicy(learner, ScriptedDemonstratorV1(v1_env, style="human"), 40)
    policy.reset(seed=2)
    played = []
    for _ in range(40):
        played.append(policy.act(obs))
        obs, *_ = v1_env.step(played[-1])
    np.testing.assert_array_equal(np.array(played), expected)
    assert policy.took_over is None
    setpoint = v1_env.unwrapped.setpoint[0].copy()
    first = policy.act(obs)
    # On its way into the drum, nothing held: a fresh grasp, from the arm's last setpoint.
    assert policy.took_over == "grasp"
    assert policy.demonstrator.events == [(40, "take over: grasp")]
    assert policy.demonstrator.attempts == 1
    np.testing.assert_allclose(first[:8], setpoint, atol=0.05)
    assert sorted(policy.demonstrator._checks.values()) == ["carry", "grasp", "release"]
    assert policy.episode_metadata() == {
        "switch_step": 40,
        "took_over": "grasp",
        "demonstrator_attempts": 1,
    }


def test_a_held_garment_is_carried_on_to_the_basket(v1_env, monkeypatch):
    base = v1_env.unwrapped
    obs, _ = v1_env.reset(seed=1)
    demonstrator = ScriptedDemonstratorV1(v1_env, style="clean", seed=1)
    demonstrator.reset(seed=1)
    grasp_at = next(i for i, name in demonstrator._checks.items() if name == "grasp")
    for _ in range(grasp_at + 5):
        obs, *_ = v1_env.step(demonstrator.act(obs))
    monkeypatch.setattr(type(base), "gripper_opening", property(lambda self: 0.01))
    monkeypatch.setattr(base, "garment_contacts", lambda: (True, True))
    assert demonstrator.take_over(grasp_at + 5) == "carry"
    plan = demonstrator.plan
    # No second grasp: closed from the start, carried (checked once), released over the basket.
    assert sorted(demonstrator._checks.values()) == ["carry", "release"]
    assert np.all(plan[: min(demonstrator._checks), 8] <= expert_v1.GRIPPER_CLOSED + 1e-6)
    assert plan[-1, 8] == pytest.approx(expert_v1.GRIPPER_RELEASE)
    hand, _ = demonstrator.ik.pose(plan[-1, :8].astype(np.float64))
    bx, by, _ = base.basket_centre
    assert abs(hand[0] - bx) < 0.08 and abs(hand[1] - by) < 0.08
    np.testing.assert_allclose(plan[0, :8], base.setpoint[0], atol=0.05)


def test_a_collected_takeover_episode_records_its_hand_over(tmp_path):
    from dpl_aug_env.data import collect, episode_metadata, open_dataset

    result = collect(
        Takeover(CHECKPOINT, 6, 6),
        "test/takeover-v0",
        root=tmp_path,
        episodes=1,
        first_seed=4,
        env_id=V1_ENV_ID,
        keep="all",
        max_steps=12,
        progress=False,
    )
    assert result.episodes == 1
    (meta,) = episode_metadata(open_dataset("test/takeover-v0", tmp_path))
    assert meta["policy_record"] == {
        "switch_step": 6,
        "took_over": "grasp",
        "demonstrator_attempts": 1,
    }
    assert meta["policy_steps"] == 12


def test_the_command_refuses_an_env_without_a_demonstrator_that_takes_over(tmp_path, capsys):
    from dpl_aug_env.cli import main

    v0_checkpoint = default_checkpoint_for(V0_ENV_ID)
    argv = [
        "takeover",
        "--env",
        V0_ENV_ID,
        "--checkpoint",
        v0_checkpoint,
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "cannot take over an episode" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_takeover_episode_labels_only_the_demonstrators_steps(tmp_path):
    from dpl_aug_env.data import collect
    from dpl_aug_env.data.loader import load_training_episodes

    collect(Takeover(CHECKPOINT, 6, 6), "test/takeover-v0", root=tmp_path, episodes=2,
            first_seed=4, env_id=V1_ENV_ID, keep="all", max_steps=12, progress=False)  # fmt: skip
    collect("expert", "test/demos-v0", root=tmp_path, episodes=1, first_seed=4,
            env_id=V1_ENV_ID, keep="all", max_steps=12, progress=False)  # fmt: skip
    train, val, _ = load_training_episodes(
        ["test/takeover-v0", "test/demos-v0"], str(tmp_path), 0.5, 0
    )
    takeover = [ep for ep in train + val if ep.name.startswith("test/takeover")]
    assert len(takeover) == 2
    for ep in takeover:
        np.testing.assert_array_equal(ep.joint_mask, np.arange(12) >= 6)
    (demo,) = [ep for ep in train + val if ep.name.startswith("test/demos")]
    assert demo.joint_mask is None
