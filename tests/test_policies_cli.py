"""The policy subcommands (``train``, ``bench policy``) and the ``sarnn`` evaluation policy."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from dpl_aug_env.cli import main
from dpl_aug_env.policies import SARNNPolicy, load_checkpoint

pytestmark = pytest.mark.usefixtures("restore_torch_threads")


def write_npz(path, n=3, length=8, size=16):
    rng = np.random.default_rng(0)
    arrays = {}
    for i in range(n):
        arrays[f"images_{i}"] = rng.integers(0, 256, (length, size, size, 3), dtype=np.uint8)
        joints = rng.normal(size=(length, 9)).astype(np.float32)
        arrays[f"joints_{i}"] = joints
        arrays[f"actions_{i}"] = joints[1:] + 0.01
        arrays[f"success_{i}"] = np.array(True)
    arrays["images_bad"] = arrays["images_0"]
    arrays["joints_bad"] = arrays["joints_0"]
    arrays["success_bad"] = np.array(False)  # failed episodes are skipped
    np.savez(path, **arrays)
    return path


def test_train_command_writes_checkpoint_plot_and_json(tmp_path, capsys):
    data = write_npz(tmp_path / "demos.npz")
    out = tmp_path / "model.pt"
    code = main(
        ["train", "--data", str(data), "--out", str(out), "--epochs", "2", "--threads", "1",
         "--quiet", "--json", str(tmp_path / "train.json")]
    )  # fmt: skip
    assert code == 0
    report = json.loads((tmp_path / "train.json").read_text())
    assert report["epochs_run"] == 2 and report["train_episodes"] == 2
    assert report["val_episodes"] == 1 and report["targets"] == "targets"
    assert (tmp_path / "model.losses.png").is_file()
    ckpt = load_checkpoint(out)
    assert ckpt.model_config.image_size == (16, 16)
    assert ckpt.metadata["command"].startswith("dpl-aug")
    # Fine-tuning from it (continual learning) keeps its config and normalisation.
    from contextlib import nullcontext

    from dpl_aug_env.policies.sarnn import native_bfloat16

    emulated = pytest.warns(UserWarning, match="without native bf16 kernels")
    with nullcontext() if native_bfloat16() else emulated:
        code = main(
            ["train", "--data", str(data), "--out", str(tmp_path / "tuned.pt"), "--init",
             str(out), "--epochs", "1", "--threads", "1", "--quiet", "--conv-precision",
             "bfloat16", "--foreground-weight", "4"]
        )  # fmt: skip
    assert code == 0
    tuned = load_checkpoint(tmp_path / "tuned.pt")
    assert tuned.metadata["train_config"]["conv_precision"] == "bfloat16"
    assert tuned.metadata["train_config"]["foreground_weight"] == 4.0
    np.testing.assert_array_equal(tuned.normalizer.low, ckpt.normalizer.low)
    assert tuned.metadata["init"] == str(out)
    assert "trained on 2 episodes" in capsys.readouterr().out


def test_train_command_reports_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    data = write_npz(tmp_path / "demos.npz")
    code = main(["train", "--data", str(data), "--out", str(tmp_path / "m.pt"),
                 "--init", str(bad), "--quiet"])  # fmt: skip
    assert code == 2
    assert "not a readable SARNN checkpoint" in capsys.readouterr().err


def test_bench_policy_reports_the_fast_path_against_plain_eager(tmp_path):
    report = tmp_path / "bench.json"
    code = main(["bench", "policy", "--repeats", "5", "--json", str(report)])
    assert code == 0
    result = json.loads(report.read_text())
    for key in ("act_median_s", "reference_median_s", "plain_act_median_s", "act_speedup"):
        assert result[key] > 0
    assert result["max_abs_diff_act"] < 1e-4  # the same network on both paths
    assert result["threads"] == 1 and result["horizon"] == 5


def test_bench_train_times_each_conv_precision(tmp_path):
    from dpl_aug_env.policies.train_benchmark import run_training_benchmark

    report = tmp_path / "bench.json"
    code = main(["bench", "train", "--frames", "4", "--repeats", "1", "--threads", "1",
                 "--json", str(report)])  # fmt: skip
    assert code == 0
    result = json.loads(report.read_text())
    assert set(result["ms_per_frame"]) == {"float32", "bfloat16"}
    assert all(v > 0 for v in result["ms_per_frame"].values())
    ms = result["ms_per_frame"]
    assert result["speedup_vs_float32"]["bfloat16"] == pytest.approx(ms["float32"] / ms["bfloat16"])
    with pytest.raises(ValueError, match="precisions must be among"):
        run_training_benchmark(frames=4, repeats=1, precisions=("float16",))
    with pytest.raises(ValueError, match="frames must be >= 2"):
        run_training_benchmark(frames=1)


def test_make_policy_knows_sarnn(tmp_path):
    from dpl_aug_env.evaluation import POLICIES, make_policy

    data = write_npz(tmp_path / "demos.npz")
    out = tmp_path / "m.pt"
    assert main(["train", "--data", str(data), "--out", str(out), "--epochs", "1",
                 "--threads", "1", "--quiet"]) == 0  # fmt: skip
    assert "sarnn" in POLICIES
    policy = make_policy("sarnn", env=None, checkpoint=str(out))
    assert isinstance(policy, SARNNPolicy)
    policy.reset()
    action = policy.act({"pixels": np.zeros((16, 16, 3), np.uint8), "agent_pos": np.zeros(9)})
    assert action.shape == (9,)


@pytest.mark.benchmark
def test_fast_path_is_at_least_twice_plain_eager():
    from dpl_aug_env.policies.benchmark import run_policy_benchmark

    result = run_policy_benchmark(repeats=200, threads=1)
    assert result["act_speedup"] >= 2.0
    assert result["reference_speedup"] >= 2.0


@pytest.mark.parametrize(
    "argv", [["train"], ["attention"], ["bench", "policy"], ["bench", "train"]]
)
def test_policy_subcommands_have_help(argv, capsys):
    from dpl_aug_env.cli import build_parser

    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([*argv, "--help"])
    assert exit_info.value.code == 0
    assert "usage: dpl-aug" in capsys.readouterr().out


@pytest.mark.slow
def test_policy_drives_the_speed_smoothing_wrapper_with_its_reference(tmp_path, pixel_env):
    from dpl_aug_env.policies import SARNN, JointNormalizer, save_checkpoint
    from dpl_aug_env.wrappers import SpeedSmoothingWrapper

    torch.manual_seed(0)
    low, high = pixel_env.action_space.low, pixel_env.action_space.high
    path = save_checkpoint(tmp_path / "random.pt", SARNN(), JointNormalizer(low, high))
    policy = SARNNPolicy(path)
    env = SpeedSmoothingWrapper(pixel_env, speed=2.0, smoother="linear", preview=3)
    obs, _ = env.reset(seed=0)
    policy.reset()
    for _ in range(3):
        waypoints = policy.reference(obs, 3, advance=True)
        assert waypoints.shape == (3, 9)
        assert np.all((waypoints >= low - 1e-6) & (waypoints <= high + 1e-6))
        obs, _, terminated, truncated, info = env.step(waypoints)
        assert not (terminated or truncated)
    assert info["n_ticks"] == 10  # 0.05 s per waypoint at 2x, 5 ms ticks


def test_the_packaged_v0_checkpoint_loads_and_names_its_20_demonstrations():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    ckpt = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v0.pt")
    names = ckpt.metadata["train_episodes"] + ckpt.metadata["val_episodes"]
    assert len(names) == 20 and len(ckpt.metadata["val_episodes"]) == 4
    assert len(set(names)) == 20 and all(n.startswith("dpl_aug_env/demos-v0#") for n in names)
    assert ckpt.metadata.get("init") is None  # trained from scratch
    assert ckpt.metadata["best_epoch"] == 262 and ckpt.metadata["epochs_run"] == 300
    policy = SARNNPolicy(ckpt)
    obs = {"pixels": np.zeros((64, 64, 3), np.uint8), "agent_pos": np.zeros(9, np.float32)}
    assert policy.act(obs).shape == (9,)


def test_the_packaged_fast_checkpoint_names_v1_and_its_continual_round():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    ckpt = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_fast.pt")
    assert ckpt.env_id == "dpl_aug_env/GarmentPickPlace-v1"
    assert ckpt.metadata["continual_round"] == 2 and ckpt.metadata["speed"] == 1.5
    assert ckpt.metadata["data"]["dataset_ids"] == ["dpl_aug_env/continual-round2-v0"]
    assert len(ckpt.metadata["train_episodes"]) == 16 and len(ckpt.metadata["val_episodes"]) == 4
    assert ckpt.metadata["init"].endswith("continual_v1b/round1.pt")  # round 1 fine-tuned again
    recipe = ckpt.metadata["train_config"]
    assert recipe["conv_precision"] == "bfloat16"
    assert recipe["epochs"] == 12 and recipe["lr"] == 1e-3
    obs = {"pixels": np.zeros((64, 64, 3), np.uint8), "agent_pos": np.zeros(9, np.float32)}
    assert SARNNPolicy(ckpt).act(obs).shape == (9,)


def test_train_command_offers_every_conv_precision(capsys):
    from dpl_aug_env.cli import build_parser
    from dpl_aug_env.policies.sarnn import CONV_PRECISIONS

    parser = build_parser()
    for precision in CONV_PRECISIONS:
        args = parser.parse_args(
            ["train", "--data", "x.npz", "--out", "m.pt", "--conv-precision", precision]
        )
        assert args.conv_precision == precision
    base = ["train", "--data", "x.npz", "--out", "m.pt"]

    def refused(argv, message):
        with pytest.raises(SystemExit, match=r"^2$"):  # argparse's usage error
            parser.parse_args([*base, *argv])
        assert message in capsys.readouterr().err

    refused(["--conv-precision", "x"], "--conv-precision: invalid choice: 'x'")
    refused(["--foreground-weight", "-1"], "must be a finite number >= 0, got -1")
    refused(["--foreground-weight", "nan"], "must be a finite number >= 0, got nan")
    refused(["--foreground-weight", "heavy"], "must be a number, got 'heavy'")
    for flag, rule in (
        ("--heatmap-size", "must be a finite number > 0"),
        ("--softmax-temperature", "must be a finite number > 0"),
        ("--attention-points", "must be an integer >= 1"),
    ):
        for bad in ("0", "-1"):
            refused([flag, bad], f"{flag}: {rule}, got {bad}")


def test_train_command_builds_the_architecture_asked_for(tmp_path, capsys):
    data = write_npz(tmp_path / "demos.npz")
    out = tmp_path / "wide.pt"
    code = main(
        ["train", "--data", str(data), "--out", str(out), "--epochs", "1", "--threads", "1",
         "--quiet", "--attention-points", "3", "--heatmap-size", "0.02",
         "--softmax-temperature", "0.01"]
    )  # fmt: skip
    assert code == 0
    config = load_checkpoint(out).model_config
    assert (config.k_dim, config.heatmap_size, config.temperature) == (3, 0.02, 0.01)
    assert config.image_size == (16, 16)
    code = main(
        ["train", "--data", str(data), "--out", str(tmp_path / "tuned.pt"), "--init", str(out),
         "--quiet", "--heatmap-size", "0.05"]
    )  # fmt: skip
    assert code == 2
    assert "--init fine-tunes a checkpoint, whose architecture is fixed" in capsys.readouterr().err


def test_train_command_trains_on_a_frozen_attention_init_with_points_computed_once(tmp_path):
    data = write_npz(tmp_path / "demos.npz")
    encoder = tmp_path / "encoder.pt"
    argv = ["train", "--data", str(data), "--epochs", "1", "--threads", "1", "--quiet"]
    assert main([*argv, "--out", str(encoder), "--softmax-temperature", "0.01"]) == 0
    out = tmp_path / "points.pt"
    code = main(
        [*argv, "--out", str(out), "--attention-init", str(encoder), "--freeze-attention",
         "--image-weight", "0", "--no-image-augmentation", "--point-noise", "0.01"]
    )  # fmt: skip
    assert code == 0
    ckpt, source = load_checkpoint(out), load_checkpoint(encoder)
    assert ckpt.metadata["points_computed_once"] is True
    assert ckpt.metadata["attention_init"] == str(encoder)
    config = ckpt.metadata["train_config"]
    assert (config["point_noise"], config["image_weight"], config["image_augmentation"]) == (
        0.01,
        0.0,
        None,
    )
    assert ckpt.model_config == source.model_config
    for key, value in source.state_dict.items():
        if key.startswith("pos_encoder."):
            assert torch.equal(ckpt.state_dict[key], value), key
    wide = tmp_path / "wide.pt"
    code = main([*argv, "--out", str(wide), "--attention-init", str(encoder), "--freeze-attention",
                 "--image-weight", "0", "--lstm-size", "12"])  # fmt: skip
    assert code == 0
    assert load_checkpoint(wide).model_config == replace(source.model_config, rec_dim=12)


def test_architecture_options_that_shape_the_encoder_are_refused_with_an_attention_init(
    tmp_path, capsys
):
    data = write_npz(tmp_path / "demos.npz")
    encoder = tmp_path / "encoder.pt"
    argv = ["train", "--data", str(data), "--epochs", "1", "--threads", "1", "--quiet"]
    assert main([*argv, "--out", str(encoder)]) == 0
    code = main([*argv, "--out", str(tmp_path / "x.pt"), "--attention-init", str(encoder),
                 "--attention-points", "3", "--lstm-size", "12"])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert "--attention-points shape the position encoder" in err and "--lstm-size" in err
    assert not (tmp_path / "x.pt").exists()


def test_a_checkpoint_records_its_env_id_and_warns_on_another(tmp_path):
    import warnings

    import gymnasium as gym

    from dpl_aug_env.policies import SARNN, JointNormalizer, save_checkpoint
    from dpl_aug_env.policies.factory import make_policy

    normalizer = JointNormalizer(np.zeros(9, np.float32), np.ones(9, np.float32))
    env = gym.make("dpl_aug_env/GarmentPickPlace-v0", obs_mode="pixels", garment_resolution=5)
    try:
        for env_id, warns in (
            ("dpl_aug_env/GarmentPickPlace-v1", True),
            ("dpl_aug_env/GarmentPickPlace-v0", False),
            (None, False),
        ):
            path = save_checkpoint(
                tmp_path / "m.pt", SARNN(), normalizer, {"data": {"env_ids": [env_id]}}
            )
            assert load_checkpoint(path).env_id == env_id
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                make_policy("sarnn", env, checkpoint=path)
            messages = [str(w.message) for w in caught if w.category is UserWarning]
            assert bool(messages) == warns, messages
            if warns:
                assert "trained on dpl_aug_env/GarmentPickPlace-v1" in messages[0]
                assert "used on dpl_aug_env/GarmentPickPlace-v0" in messages[0]
    finally:
        env.close()


def test_every_packaged_checkpoint_records_the_env_its_name_says():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    paths = sorted(CHECKPOINT_DIR.glob("*.pt"))
    assert paths
    for path in paths:
        version = path.stem.split("_")[2]  # sarnn_garment_v<N>[_...]
        assert load_checkpoint(path).env_id == f"dpl_aug_env/GarmentPickPlace-{version}", path
    v0 = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v0.pt")
    with pytest.warns(UserWarning, match="trained on dpl_aug_env/GarmentPickPlace-v0"):
        v0.check_env_id("dpl_aug_env/GarmentPickPlace-v1")


def test_the_packaged_fast_checkpoint_kept_the_supervised_encoder_fixed():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    ckpt = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_fast.pt")
    assert ckpt.metadata["train_config"]["freeze_attention"] is True
    assert ckpt.model_config.k_dim == 5 and ckpt.model_config.temperature == 1e-2
    assert ckpt.model_config.rec_dim == 50
    default = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_points240.pt")
    # Two recipes from the one supervised encoder: its weights are the same bit for bit in both,
    # every other weight differs.
    for key, value in ckpt.state_dict.items():
        same = key in default.state_dict and torch.equal(default.state_dict[key], value)
        assert same == key.startswith("pos_encoder."), key
    obs = {"pixels": np.zeros((64, 64, 3), np.uint8), "agent_pos": np.zeros(9, np.float32)}
    assert SARNNPolicy(ckpt).act(obs).shape == (9,)


def _check_wider_recurrent_half(name, dataset_ids, train_episodes):
    """Check that packaged ``name`` is a 100-unit recurrent half around the supervised encoder.

    The supervised encoder is checked against the one the fast checkpoint carries
    (:func:`test_the_packaged_fast_checkpoint_kept_the_supervised_encoder_fixed`).
    """
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    ckpt = load_checkpoint(CHECKPOINT_DIR / name)
    encoder = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_fast.pt")
    assert ckpt.env_id == "dpl_aug_env/GarmentPickPlace-v1"
    assert ckpt.metadata["attention_init"].endswith("sarnn_garment_v1_supervised.pt")
    assert ckpt.metadata["points_computed_once"] is True
    assert ckpt.metadata["data"]["dataset_ids"] == dataset_ids
    assert ckpt.metadata["data"]["train_episodes"] == train_episodes
    recipe = ckpt.metadata["train_config"]
    assert recipe["freeze_attention"] and recipe["image_weight"] == 0.0
    assert recipe["image_augmentation"] is None and recipe["seed"] == 1
    assert ckpt.model_config.rec_dim == 100 and encoder.model_config.rec_dim == 50
    assert ckpt.model_config.k_dim == encoder.model_config.k_dim
    encoder_keys = [key for key in encoder.state_dict if key.startswith("pos_encoder.")]
    assert encoder_keys
    for key in encoder_keys:
        assert torch.equal(ckpt.state_dict[key], encoder.state_dict[key]), key
    obs = {"pixels": np.zeros((64, 64, 3), np.uint8), "agent_pos": np.zeros(9, np.float32)}
    policy = SARNNPolicy(ckpt)
    assert policy.act(obs).shape == (9,)
    assert policy.reference(obs, horizon=5).shape == (5, 9)


def test_the_packaged_default_is_the_same_recipe_on_three_v1_datasets():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR, default_checkpoint_path

    path = CHECKPOINT_DIR / "sarnn_garment_v1_points240.pt"
    assert default_checkpoint_path("dpl_aug_env/GarmentPickPlace-v1") == path
    datasets = [
        "dpl_aug_env/demos-v1",
        "dpl_aug_env/demos-v1-more-v0",
        "dpl_aug_env/demos-v1-more2-v0",
    ]
    _check_wider_recurrent_half(path.name, datasets, 192)


def test_a_sarnn_without_checkpoint_is_the_packaged_one_of_its_env():
    import gymnasium as gym

    from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID, V1_ENV_ID
    from dpl_aug_env.envs import GarmentPickPlaceV1Env
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR, default_checkpoint_path
    from dpl_aug_env.policies.factory import NamedPolicy, env_id_of, make_policy

    assert DEFAULT_ENV_ID == V1_ENV_ID
    assert default_checkpoint_path() == default_checkpoint_path(V1_ENV_ID)
    with pytest.raises(ValueError, match="no packaged SARNN checkpoint for 'other/Task-v0'"):
        default_checkpoint_path("other/Task-v0")
    for env_id in (V0_ENV_ID, V1_ENV_ID):
        env = gym.make(env_id, obs_mode="pixels", garment_resolution=5)
        try:
            policy = make_policy("sarnn", env)  # warnings are errors here: it must match
            assert policy.checkpoint.env_id == env_id
            assert policy.checkpoint.path == default_checkpoint_path(env_id)
        finally:
            env.close()
        resolved = NamedPolicy("sarnn").validate(env_id)
        assert resolved.checkpoint == str(default_checkpoint_path(env_id))
    bare = GarmentPickPlaceV1Env(garment_resolution=5)
    try:
        assert env_id_of(bare) == V1_ENV_ID
    finally:
        bare.close()
    assert default_checkpoint_path(V1_ENV_ID).parent == CHECKPOINT_DIR
