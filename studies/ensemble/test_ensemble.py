"""Merging recurrent halves around one encoder: the merged SARNN is the members' average.

Run with ``python -m pytest studies/ensemble`` (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from ensemble import merge_recurrent, save_ensemble, union_normalizer

from dpl_aug_env.policies import JointNormalizer, SARNNConfig, SARNNPolicy, load_checkpoint
from dpl_aug_env.policies.checkpoint import save_checkpoint
from dpl_aug_env.policies.sarnn import SARNN

_spec = importlib.util.spec_from_file_location("ensemble_run", Path(__file__).with_name("run.py"))
_run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_run)
main = _run.main
TINY = SARNNConfig(joint_dim=3, k_dim=3, rec_dim=8, image_size=(16, 16), channels=(4, 6))


def _member(path, seed, rec_dim, low, high, encoder=None, train=("d#0",), val=("d#1",)):
    torch.manual_seed(seed)
    model = SARNN(replace(TINY, rec_dim=rec_dim))
    with torch.no_grad():
        for name, value in model.named_parameters():
            if name.endswith("bias"):
                value.uniform_(-0.3, 0.3)  # nonzero biases: their folding is checked too
    if encoder is not None:
        model.pos_encoder.load_state_dict(encoder.pos_encoder.state_dict())
    normalizer = JointNormalizer(np.asarray(low), np.asarray(high))
    meta = {"env_id": "dpl_aug_env/GarmentPickPlace-v1", "train_episodes": list(train),
            "val_episodes": list(val), "train_config": {"seed": seed}}  # fmt: skip
    save_checkpoint(path, model, normalizer, meta)
    return model


@pytest.fixture
def members(tmp_path):
    first = _member(tmp_path / "a.pt", 0, 8, [-1.0, 0.0, 0.0], [1.0, 2.0, 0.1])
    _member(tmp_path / "b.pt", 1, 5, [-1.5, 0.2, 0.0], [0.5, 2.5, 0.08], first, ("d#1",), ("d#2",))
    _member(tmp_path / "c.pt", 2, 8, [-0.8, -0.5, 0.01], [1.2, 1.5, 0.1], first, ("d#0",), ("d#3",))
    return [tmp_path / name for name in ("a.pt", "b.pt", "c.pt")]


def _observations(steps, seed=0):
    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 256, (steps, 16, 16, 3), dtype=np.uint8)
    joints = rng.uniform(-1.0, 1.0, (steps, 3)).astype(np.float32)
    return [{"pixels": p, "agent_pos": j} for p, j in zip(pixels, joints, strict=True)]


def test_the_merged_sarnn_predicts_the_mean_of_its_members(members, tmp_path):
    model, normalizer, meta = merge_recurrent(members)
    assert model.config == replace(TINY, rec_dim=21)
    merged = SARNNPolicy(save_ensemble(members, tmp_path / "merged.pt"), clip=False)
    policies = [SARNNPolicy(path, clip=False) for path in members]
    for policy in [merged, *policies]:
        policy.reset()
    for obs in _observations(6):  # the LSTM state carries over: each block evolves as its member
        expected = np.mean([p.act(obs) for p in policies], axis=0)
        np.testing.assert_allclose(merged.act(obs), expected, rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(merged.last_enc_points, policies[0].last_enc_points)
        mean_points = np.mean([p.last_dec_points for p in policies], axis=0)
        assert merged.last_dec_points.shape == mean_points.shape
    assert meta["train_episodes"] == ["d#0", "d#1"] and meta["val_episodes"] == ["d#2", "d#3"]
    assert [m["rec_dim"] for m in meta["ensemble"]] == [8, 5, 8]
    assert meta["env_id"] == "dpl_aug_env/GarmentPickPlace-v1"
    union = union_normalizer([load_checkpoint(p).normalizer for p in members])
    np.testing.assert_array_equal(normalizer.low, union.low)
    np.testing.assert_array_equal(union.low, [-1.5, -0.5, 0.0])
    np.testing.assert_array_equal(union.high, [1.2, 2.5, 0.1])


def test_an_ensemble_of_one_model_twice_is_that_model(members, tmp_path):
    single = SARNNPolicy(members[0], clip=False)
    twice = SARNNPolicy(save_ensemble([members[0]] * 2, tmp_path / "twice.pt"), clip=False)
    single.reset(), twice.reset()
    for obs in _observations(4, seed=1):
        np.testing.assert_allclose(twice.act(obs), single.act(obs), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(twice.last_dec_points, single.last_dec_points, atol=1e-6)


def test_members_must_share_the_encoder_and_the_architecture(members, tmp_path):
    _member(tmp_path / "other.pt", 5, 8, [-1.0, 0.0, 0.0], [1.0, 2.0, 0.1])
    with pytest.raises(ValueError, match="another position encoder than checkpoint 0"):
        merge_recurrent([members[0], tmp_path / "other.pt"])
    with pytest.raises(ValueError, match="at least 2 checkpoints, got 1"):
        merge_recurrent(members[:1])
    torch.manual_seed(0)
    wide = SARNN(replace(TINY, k_dim=2))
    save_checkpoint(tmp_path / "k2.pt", wide, JointNormalizer(np.zeros(3), np.ones(3)))
    with pytest.raises(ValueError, match="checkpoint 1 differs from checkpoint 0 in k_dim"):
        merge_recurrent([members[0], tmp_path / "k2.pt"])


def test_the_ensemble_script_writes_a_checkpoint_every_command_loads(members, tmp_path, capsys):
    out = tmp_path / "ensemble.pt"
    code = main([*map(str, members), "--out", str(out)])
    assert code == 0
    assert "3 members" in capsys.readouterr().out
    ckpt = load_checkpoint(out)
    assert ckpt.model_config.rec_dim == 21
    assert [m["path"] for m in ckpt.metadata["ensemble"]] == [str(p) for p in members]
    assert ckpt.metadata["command"].startswith("python studies/ensemble/run.py")
    direct = save_ensemble(members, tmp_path / "direct.pt")
    assert torch.equal(load_checkpoint(direct).state_dict["rec.weight_hh"],
                       ckpt.state_dict["rec.weight_hh"])  # fmt: skip
    assert main([str(members[0]), "--out", str(tmp_path / "one.pt")]) == 2
    assert "at least 2 checkpoints" in capsys.readouterr().err
    assert not (tmp_path / "one.pt").exists()
