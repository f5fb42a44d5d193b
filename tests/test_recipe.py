"""``dpl-aug recipe``: attention targets, the encoder and the recurrent half, end to end."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.cli import main
from dpl_aug_env.data import collect
from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.policies import load_checkpoint
from dpl_aug_env.policies.attention_encoder import EncoderConfig
from dpl_aug_env.policies.attention_targets import (
    TARGET_NAMES,
    collect_states,
    load_frames,
    state_path,
    to_feature_coordinates,
)
from dpl_aug_env.policies.augment import ImageAugmentation
from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR
from dpl_aug_env.policies.recipe import RECIPES, RecipeConfig, recipe_config

REPO = Path(__file__).resolve().parents[1]
DATA = "test/demos-v0"


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Three 8-step demonstrations on v1."""
    root = tmp_path_factory.mktemp("data")
    collect("expert", DATA, root=root, episodes=3, env_id=V1_ENV_ID, keep="all", max_steps=8,
            progress=False)  # fmt: skip
    return root


def test_the_v1_recipe_is_the_one_that_made_the_shipped_default():
    recipe = RECIPES["v1-default"]
    shipped = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_points240.pt")
    recorded = shipped.metadata["train_config"]
    made = json.loads(json.dumps(recipe.train_config().to_dict()))
    assert {key: made[key] for key in recorded} == recorded
    assert list(recipe.data) == shipped.metadata["data"]["dataset_ids"]
    assert shipped.model_config.rec_dim == recipe.lstm_size
    # The encoder's settings and data are those of the run that made the shipped encoder.
    report = REPO / "studies/supervised_attention/results/supervised_attention.json"
    settings = json.loads(report.read_text())["settings"]
    assert list(recipe.encoder_data) == settings["data"]
    for key, value in recipe.encoder.to_dict().items():
        if key == "augmentation":  # fixed in the code, not a setting, when that encoder was made
            assert recipe.encoder.augmentation == ImageAugmentation(erase_p=0.0)
            continue
        assert settings[key] == value, key
    assert shipped.model_config.temperature == recipe.encoder.softmax_temperature


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"data": ()}, "data must be a non-empty tuple of dataset ids"),
        ({"encoder_data": "dpl_aug_env/demos-v1"}, "encoder_data must be a non-empty tuple"),
        ({"lstm_size": 0}, "lstm_size must be an int >= 1"),
        ({"epochs": 1.5}, "epochs must be an int >= 1"),
        ({"lr": float("nan")}, "lr must be a finite number > 0"),
        ({"val_fraction": 1.0}, r"val_fraction must be in \[0, 1\)"),
        ({"max_episodes": 0}, "max_episodes must be None or an int >= 1"),
        ({"encoder": {"epochs": 1}}, "encoder must be an EncoderConfig"),
    ],
)
def test_bad_recipe_settings_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        RecipeConfig(**changes)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"epochs": 0}, "epochs must be an int >= 1"),
        ({"batch": True}, "batch must be an int >= 1"),
        ({"softmax_temperature": 0.0}, "softmax_temperature must be a finite number > 0"),
        ({"seed": 0.5}, "seed must be an int"),
        ({"augmentation": {"hue": (0, 1)}}, "augmentation must be an ImageAugmentation"),
    ],
)
def test_bad_encoder_settings_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        EncoderConfig(**changes)


def test_the_rooms_recipe_is_the_default_recipe_on_the_training_rooms_demonstrations():
    default, rooms = RECIPES["v1-default"], RECIPES["v1-rooms"]
    assert replace(rooms, encoder_data=default.encoder_data, data=default.data) == default
    assert all("-rooms" in dataset for dataset in rooms.data + rooms.encoder_data)
    assert set(rooms.encoder_data) < set(rooms.data)


def test_an_unknown_recipe_lists_the_known_ones():
    with pytest.raises(ValueError, match="no recipe 'v2'; recipes: v1-default, v1-rooms"):
        recipe_config("v2")
    assert recipe_config("v1-default", epochs=3).epochs == 3


def test_the_targets_are_the_rerun_states_projected_into_the_frames(demos, tmp_path):
    data = load_sequences([DATA], str(demos), validation_fraction=0.2, seed=0)
    sequences = list(data.train) + list(data.validation)
    assert collect_states(sequences, V1_ENV_ID, tmp_path, workers=1, log=lambda s: None) == 3
    assert collect_states(sequences, V1_ENV_ID, tmp_path, workers=1, log=lambda s: None) == 0
    images, targets = load_frames(sequences, V1_ENV_ID, tmp_path)
    assert images.shape == (27, 64, 64, 3) and targets.shape == (27, len(TARGET_NAMES), 2)
    # The basket never moves in an episode; the pinch point (the hand) does.
    first = targets[:9]
    np.testing.assert_allclose(first[:, 2], np.broadcast_to(first[0, 2], (9, 2)))
    assert np.ptp(first[:, 1], axis=0).max() > 0.5
    assert np.all((first >= 0) & (first <= 64))
    points = to_feature_coordinates(first, (60, 60))
    assert np.all((points[np.isfinite(points)] >= 0) & (points[np.isfinite(points)] <= 1))
    states = np.load(state_path(tmp_path, sequences[0]))
    assert states["vertices"].shape == (9, 81, 3) and states["pinch"].shape == (9, 3)


def test_a_rerun_that_does_not_match_its_recording_is_refused(demos, tmp_path):
    data = load_sequences([DATA], str(demos), validation_fraction=0.2, seed=0)
    seq = replace(data.train[0], seed=int(data.train[0].seed) + 100)
    with pytest.raises(RuntimeError, match="rerun joints differ from the recorded ones"):
        collect_states([seq], V1_ENV_ID, tmp_path, workers=1, log=lambda s: None)
    with pytest.raises(FileNotFoundError, match=r"no rerun states at .*collect the states first"):
        load_frames([data.train[0]], V1_ENV_ID, tmp_path / "empty")


def test_the_targets_are_projected_through_the_camera_of_the_recording_s_room(tmp_path):
    import gymnasium as gym

    from dpl_aug_env.policies.attention import project_to_image

    root = tmp_path / "data"
    collect("expert", "test/rooms-v0", root=root, episodes=1, env_id=V1_ENV_ID, keep="all",
            max_steps=4, env_kwargs={"appearance": "train"}, progress=False)  # fmt: skip
    data = load_sequences(["test/rooms-v0"], str(root), validation_fraction=0.0, seed=0)
    seqs = list(data.train)
    collect_states(seqs, V1_ENV_ID, tmp_path / "states", workers=1, log=lambda s: None)
    rooms = {"test/rooms-v0": data.env_kwargs[0]["appearance"]}
    _, in_room = load_frames(seqs, V1_ENV_ID, tmp_path / "states", rooms)
    _, default_room = load_frames(seqs, V1_ENV_ID, tmp_path / "states")
    env = gym.make(V1_ENV_ID, appearance="train")
    try:
        obs, _ = env.reset(seed=int(seqs[0].seed))
        assert np.array_equal(obs["pixels"], seqs[0].images[0])  # the recording's camera
        base = env.unwrapped
        basket = project_to_image(base.model, base.data, "head_camera",
                                  base.basket_centre[None], (64, 64))  # fmt: skip
    finally:
        env.close()
    np.testing.assert_allclose(in_room[0, 2], basket[0], atol=1e-6)
    assert np.abs(default_room[0, 2] - in_room[0, 2]).max() > 0.3  # the jitter moved it


@pytest.mark.slow
def test_the_recipe_command_writes_a_sarnn_around_its_encoder(demos, tmp_path, capsys):
    work, out, report = tmp_path / "work", tmp_path / "sarnn.pt", tmp_path / "recipe.json"
    argv = ["recipe", "v1-default", "--root", str(demos), "--work-dir", str(work),
            "--data", DATA, "--encoder-data", DATA, "--epochs", "2", "--encoder-epochs", "1",
            "--threads", "1", "--workers", "1", "--quiet"]  # fmt: skip
    assert main([*argv, "--out", str(out), "--json", str(report)]) == 0
    result = json.loads(report.read_text())
    assert result["checkpoint"] == str(out) and result["best_epoch"] in (1, 2)
    assert result["recipe"]["lstm_size"] == 100 and result["recipe"]["encoder"]["epochs"] == 1
    encoder_report = json.loads((work / "attention_encoder.json").read_text())
    assert encoder_report["train_frames"] + encoder_report["held_out_frames"] == 27
    assert set(encoder_report["held_out"]) == set(TARGET_NAMES)
    assert len(list((work / "states").rglob("*.npz"))) == 3
    sarnn, encoder = load_checkpoint(out), load_checkpoint(work / "attention_encoder.pt")
    assert sarnn.env_id == encoder.env_id == V1_ENV_ID
    assert sarnn.model_config.rec_dim == 100 and encoder.model_config.rec_dim == 50
    assert sarnn.model_config.k_dim == 5 and sarnn.model_config.temperature == 1e-2
    assert sarnn.metadata["attention_init"] == str(work / "attention_encoder.pt")
    assert sarnn.metadata["points_computed_once"] is True
    assert sarnn.metadata["train_config"]["seed"] == 1
    assert sarnn.metadata["command"].startswith("dpl-aug recipe v1-default --data test/demos-v0")
    assert f"--out {out}" in sarnn.metadata["command"]
    for key, value in sarnn.state_dict.items():  # the encoder held fixed, the rest trained
        if key.startswith("pos_encoder."):
            assert torch.equal(value, encoder.state_dict[key]), key
    from dpl_aug_env.policies import SARNNPolicy

    obs = {"pixels": np.zeros((64, 64, 3), np.uint8), "agent_pos": np.zeros(9, np.float32)}
    assert SARNNPolicy(out).reference(obs, 5).shape == (5, 9)
    # The recurrent half is what dpl-aug train makes around that encoder, bit for bit.
    train = ["train", "--data", DATA, "--root", str(demos), "--attention-init",
             str(work / "attention_encoder.pt"), "--freeze-attention", "--image-weight", "0",
             "--no-image-augmentation", "--lstm-size", "100", "--epochs", "2", "--threads", "1",
             "--seed", "1", "--out", str(tmp_path / "train.pt"), "--quiet"]  # fmt: skip
    assert main(train) == 0
    trained = load_checkpoint(tmp_path / "train.pt")
    assert trained.metadata["train_config"] == sarnn.metadata["train_config"]
    for key, value in trained.state_dict.items():
        assert torch.equal(value, sarnn.state_dict[key]), key
    # Run again into the same work directory: the encoder is reused, not trained again.
    stamp = (work / "attention_encoder.pt").stat().st_mtime_ns
    assert main([*argv, "--out", str(tmp_path / "again.pt")]) == 0
    assert (work / "attention_encoder.pt").stat().st_mtime_ns == stamp
    again = load_checkpoint(tmp_path / "again.pt")
    for key, value in again.state_dict.items():  # the same run, bit for bit
        assert torch.equal(value, sarnn.state_dict[key]), key
    # Other encoder settings in that directory are refused.
    assert main([*argv[:-5], "--encoder-epochs", "2", "--threads", "1", "--workers", "1",
                 "--quiet", "--out", str(tmp_path / "other.pt")]) == 2  # fmt: skip
    assert "was made with other data or settings" in capsys.readouterr().err
