"""Augmented data: episodes through SpeedSmoothingWrapper, resampled to the dataset period."""

import json

import gymnasium as gym
import numpy as np
import pytest

from dpl_aug_env.cli import main
from dpl_aug_env.data import (
    collect,
    episode_metadata,
    load_sequences,
    open_dataset,
    package_metadata,
)
from dpl_aug_env.evaluation import make_policy
from dpl_aug_env.playback import Playback
from dpl_aug_env.wrappers import SpeedSmoothingWrapper, stack_tick_logs

ENV_ID = "dpl_aug_env/GarmentPickPlace-v0"
SMALL = {"image_size": 32, "garment_resolution": 7}
FAST = {"env_id": ENV_ID, "env_kwargs": SMALL, "keep": "all", "progress": False}


def _rollout(speed, smoother, steps, seed=0, **options):
    """Every observation, info and action of the wrapper, step by step."""
    env = SpeedSmoothingWrapper(
        gym.make(ENV_ID, obs_mode="pixels", **SMALL), speed=speed, smoother=smoother, **options
    )
    try:
        policy = make_policy("expert", env, seed=seed)
        obs, info = env.reset(seed=seed)
        policy.reset(seed=seed)
        observations, infos, actions = [obs], [info], []
        for _ in range(steps):
            actions.append(policy.act(obs))
            obs, _, _, _, info = env.step(actions[-1])
            observations.append(obs)
            infos.append(info)
        return observations, infos, np.stack(actions)
    finally:
        env.close()


def _assert_frames_are_the_tick_log_at_their_instants(episode):
    """Frame j sits at j x 100 ms; its joints and its action are the tick log's there."""
    ticks = episode.infos["ticks"]
    at = episode.infos["tick_index"][1:] - 1
    np.testing.assert_allclose(ticks["time"][at], np.arange(1, len(at) + 1) * 0.1, atol=1e-9)
    np.testing.assert_array_equal(
        episode.observations["agent_pos"][1:, :8], ticks["position"][at].astype(np.float32)
    )
    expected_actions = np.column_stack(
        [ticks["setpoint_position"][at], ticks["gripper_target"][at]]
    )
    np.testing.assert_array_equal(episode.actions, expected_actions.astype(np.float32))


@pytest.fixture(scope="module")
def mpc_2x(tmp_path_factory):
    """One episode of the demonstrator at 2x through the MPC, 16 wrapper steps."""
    root = tmp_path_factory.mktemp("aug")
    result = collect(
        "expert",
        "dpl_aug_env/aug-2x-v0",
        root=root,
        episodes=1,
        playback=Playback(2.0, "mpc", preview=1),
        max_steps=16,
        **FAST,
    )
    return root, result


def test_2x_dataset_holds_every_second_real_frame_and_the_joints_at_that_instant(mpc_2x):
    root, result = mpc_2x
    assert result.dataset_steps == 8  # 16 waypoints of 50 ms: 0.8 s at 10 Hz
    episode = open_dataset("dpl_aug_env/aug-2x-v0", root)[0]
    observations, infos, actions = _rollout(2.0, "mpc", 16)
    frames = np.stack([o["pixels"] for o in observations[::2]])
    joints = np.stack([o["agent_pos"] for o in observations[::2]])
    np.testing.assert_array_equal(episode.observations["pixels"], frames)
    np.testing.assert_array_equal(episode.observations["agent_pos"], joints)
    np.testing.assert_allclose(episode.infos["task_time"], np.arange(9) * 0.1, atol=1e-9)
    np.testing.assert_array_equal(episode.infos["policy_step"], np.arange(0, 17, 2))
    np.testing.assert_array_equal(episode.infos["waypoints"], actions)
    # The dense log, whole: 16 steps of 10 ticks, and the frames sit at its grid ticks.
    log = stack_tick_logs([i["ticks"] for i in infos[1:]])
    ticks = episode.infos["ticks"]
    for key in log:
        np.testing.assert_array_equal(ticks[key], log[key])
    np.testing.assert_array_equal(episode.infos["tick_index"], np.arange(9) * 20)
    _assert_frames_are_the_tick_log_at_their_instants(episode)


def test_2x_episode_metadata(mpc_2x):
    root, _ = mpc_2x
    (meta,) = episode_metadata(open_dataset("dpl_aug_env/aug-2x-v0", root))
    assert meta["speed"] == 2.0 and meta["smoother"] == "mpc" and meta["solver"] == "daqp"
    assert meta["policy_steps"] == 16 and meta["dataset_steps"] == 8
    assert meta["smoother_stats"]["ticks"] == 160
    assert meta["motion_metrics"]["duration_s"] == pytest.approx(0.8)
    assert meta["motion_metrics_dense"]["duration_s"] == pytest.approx(159 * 0.005)
    assert len(meta["motion_metrics"]["per_joint"]["mean_abs_jerk"]) == 8
    env = open_dataset("dpl_aug_env/aug-2x-v0", root).recover_environment()  # the wrapper too
    try:
        assert isinstance(env, SpeedSmoothingWrapper) and env.speed == 2.0
        assert env.smoother_name == "mpc"
    finally:
        env.close()


def test_3x_keeps_every_third_frame_despite_fractional_tick_counts(tmp_path):
    collect(
        "expert",
        "dpl_aug_env/aug-3x-v0",
        root=tmp_path,
        episodes=1,
        playback=Playback(3.0, "linear", preview=1),
        max_steps=10,
        **FAST,
    )
    episode = open_dataset("dpl_aug_env/aug-3x-v0", tmp_path)[0]
    observations, infos, _ = _rollout(3.0, "linear", 10)
    assert {i["n_ticks"] for i in infos[1:]} == {6, 7}
    np.testing.assert_array_equal(episode.infos["policy_step"], [0, 3, 6, 9])
    np.testing.assert_array_equal(
        episode.observations["pixels"], np.stack([o["pixels"] for o in observations[:10:3]])
    )
    np.testing.assert_allclose(episode.infos["task_time"], [0.0, 0.1, 0.2, 0.3], atol=1e-9)
    (meta,) = episode_metadata(open_dataset("dpl_aug_env/aug-3x-v0", tmp_path))
    assert meta["dropped_tail_s"] == pytest.approx(1 / 30, abs=0.005)


def test_1_5x_records_the_grid_instants_inside_the_steps(tmp_path):
    # At 1.5x a step lasts 66.7 ms: the 100 ms grid falls inside every other step.
    collect(
        "expert",
        "dpl_aug_env/aug-1p5x-v0",
        root=tmp_path,
        episodes=1,
        playback=Playback(1.5, "linear", preview=1),
        max_steps=12,
        **FAST,
    )
    dataset = open_dataset("dpl_aug_env/aug-1p5x-v0", tmp_path)
    episode = dataset[0]
    observations, infos, actions = _rollout(1.5, "linear", 12, capture_period=0.1)
    captures = [capture for info in infos[1:] for capture in info["captures"]]
    assert len(captures) == 8  # 12 x 66.7 ms = 0.8 s
    frames = np.stack([observations[0]["pixels"], *[c["obs"]["pixels"] for c in captures]])
    np.testing.assert_array_equal(episode.observations["pixels"], frames)
    np.testing.assert_allclose(episode.infos["task_time"], np.arange(9) * 0.1, atol=1e-9)
    np.testing.assert_array_equal(episode.infos["tick_index"], np.arange(9) * 20)
    np.testing.assert_array_equal(episode.infos["policy_step"], [0, 1, 3, 4, 6, 7, 9, 10, 12])
    np.testing.assert_array_equal(episode.infos["waypoints"], actions)
    # A grid instant at a step's end is that step's observation (0.2 s: the end of step 3) ...
    np.testing.assert_array_equal(episode.observations["pixels"][2], observations[3]["pixels"])
    assert not np.array_equal(episode.observations["pixels"][1], observations[1]["pixels"])
    # ... and every frame's joints and action are the tick log's at its instant.
    _assert_frames_are_the_tick_log_at_their_instants(episode)
    ours = package_metadata(dataset)
    assert ours["recording"] == "captures" and ours["frames_per_dataset_period"] is None
    (meta,) = episode_metadata(dataset)
    assert meta["speed"] == 1.5 and meta["dataset_steps"] == 8 and meta["policy_steps"] == 12
    assert meta["dropped_tail_s"] == pytest.approx(0.0, abs=1e-9)
    env = dataset.recover_environment()
    try:
        assert env.capture_period == 0.1
    finally:
        env.close()


def test_preview_chunks_and_two_workers_give_the_serial_dataset(tmp_path):
    settings = {
        "episodes": 2,
        "playback": Playback(2.0, "mpc", preview=3),
        "max_steps": 6,
        **FAST,
    }
    collect("expert", "dpl_aug_env/prev-v0", root=tmp_path / "a", **settings)
    collect("expert", "dpl_aug_env/prev-v0", root=tmp_path / "b", workers=2, **settings)
    a = open_dataset("dpl_aug_env/prev-v0", tmp_path / "a")
    b = open_dataset("dpl_aug_env/prev-v0", tmp_path / "b")
    for x, y in zip(a.iterate_episodes(), b.iterate_episodes(), strict=True):
        assert x.infos["waypoints"].shape == (6, 3, 9)
        np.testing.assert_array_equal(x.observations["pixels"], y.observations["pixels"])
        np.testing.assert_array_equal(x.observations["agent_pos"], y.observations["agent_pos"])
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.infos["ticks"]["position"], y.infos["ticks"]["position"])


def test_cli_augment_and_loading_it_with_demonstrations(tmp_path):
    out = tmp_path / "data"
    common = ["--env", ENV_ID, "--episodes", "1", "--keep", "all", "--max-steps", "4", "--out",
              str(out)]  # fmt: skip
    small = ["--image-size", "32", "--garment-resolution", "7", "--no-progress"]
    argv = ["augment", "--policy", "expert", "--speed", "2", "--smoother", "linear"]
    assert main([*argv, *common, *small, "--json", str(tmp_path / "aug.json")]) == 0
    payload = json.loads((tmp_path / "aug.json").read_text())
    assert payload["dataset_id"] == "dpl_aug_env/augmented-2x-linear-v0"
    assert payload["episodes"] == 1 and payload["dataset_steps"] == 2
    assert main(["demos", *common, *small]) == 0
    data = load_sequences(
        ["dpl_aug_env/demos-v0", "dpl_aug_env/augmented-2x-linear-v0"],
        out,
        validation_fraction=0,
    )
    assert [len(e) for e in data.train] == [5, 3] and data.period == 0.1
    slow = collect(
        "expert",
        "dpl_aug_env/slow-v0",
        root=out,
        episodes=1,
        dataset_period=0.2,
        max_steps=4,
        **FAST,
    )
    assert slow.dataset_steps == 2  # every second 10 Hz frame
    with pytest.raises(ValueError, match="share one period"):
        load_sequences(["dpl_aug_env/demos-v0", "dpl_aug_env/slow-v0"], out)


def test_a_sarnn_checkpoint_collects_the_same_dataset_with_one_or_two_workers(tmp_path):
    torch = pytest.importorskip("torch")
    from dpl_aug_env.policies.checkpoint import save_checkpoint
    from dpl_aug_env.policies.normalization import JointNormalizer
    from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig

    env = gym.make(ENV_ID, obs_mode="pixels", **SMALL)
    low, high = env.action_space.low, env.action_space.high
    env.close()
    torch.manual_seed(0)
    model = SARNN(SARNNConfig(k_dim=3, rec_dim=8, image_size=(32, 32), channels=(4, 6)))
    path = save_checkpoint(tmp_path / "tiny.pt", model, JointNormalizer(low, high))
    settings = {"episodes": 2, "playback": Playback(2.0, "mpc", preview=1), "max_steps": 6, **FAST}
    collect(str(path), "dpl_aug_env/sarnn-v0", root=tmp_path / "a", **settings)
    collect(str(path), "dpl_aug_env/sarnn-v0", root=tmp_path / "b", workers=2, **settings)
    a = open_dataset("dpl_aug_env/sarnn-v0", tmp_path / "a")
    b = open_dataset("dpl_aug_env/sarnn-v0", tmp_path / "b")
    for x, y in zip(a.iterate_episodes(), b.iterate_episodes(), strict=True):
        np.testing.assert_array_equal(x.infos["waypoints"], y.infos["waypoints"])
        np.testing.assert_array_equal(x.observations["pixels"], y.observations["pixels"])
        np.testing.assert_array_equal(x.observations["agent_pos"], y.observations["agent_pos"])
    policy = episode_metadata(a)[0]["policy"]
    assert policy["checkpoint"] == "tiny.pt" and len(policy["sha256"]) == 64


def test_the_default_augmented_id_is_a_valid_id_at_any_speed():
    from dpl_aug_env.cli.data import default_augmented_id
    from dpl_aug_env.data.store import check_dataset_id

    v1 = "dpl_aug_env/GarmentPickPlace-v1"
    assert default_augmented_id(ENV_ID, 2.0, "linear") == "dpl_aug_env/augmented-2x-linear-v0"
    assert default_augmented_id(v1, 1.5, "mpc") == "dpl_aug_env/augmented-1p5x-mpc-v1"
    assert default_augmented_id(v1, 2, "mpc", True) == "dpl_aug_env/augmented-2x-mpc-governed-v1"
    for speed in (1.5, 0.75, 2.25):
        check_dataset_id(default_augmented_id(v1, speed, "mpc"))
    with pytest.raises(ValueError, match=r"env id 'Garment' is not of the form"):
        default_augmented_id("Garment", 2.0, "mpc")


def test_augment_names_the_env_version_it_recorded_on(tmp_path):
    out, report = tmp_path / "data", tmp_path / "aug.json"
    argv = ["augment", "--policy", "expert", "--speed", "2", "--smoother", "linear",
            "--env", "dpl_aug_env/GarmentPickPlace-v1", "--episodes", "1", "--keep", "all",
            "--max-steps", "2", "--out", str(out), "--image-size", "32",
            "--garment-resolution", "7", "--no-progress", "--json", str(report)]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(report.read_text())["dataset_id"] == "dpl_aug_env/augmented-2x-linear-v1"


def test_augment_sets_the_qp_backend_through_smoother_option_only(tmp_path, capsys):
    from dpl_aug_env.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["augment", "--policy", "expert", "--smoother-option", "solver=osqp"])
    assert args.smoother_option == [("solver", "osqp")] and args.preview is None
    with pytest.raises(SystemExit):
        main(["augment", "--help"])
    shown = capsys.readouterr().out
    assert "--smoother-option KEY=VALUE" in shown and "--solver" not in shown
    with pytest.raises(SystemExit):
        parser.parse_args(["augment", "--policy", "expert", "--solver", "osqp"])
    assert "unrecognized arguments: --solver" in capsys.readouterr().err
    # A bad option ends the command with one line before anything is written.
    code = main(["augment", "--policy", "expert", "--smoother-option", "solver=nope",
                 "--out", str(tmp_path / "data"), "--no-progress"])  # fmt: skip
    assert code == 2 and not (tmp_path / "data").exists()
    assert capsys.readouterr().err.count("\n") == 1


def test_augment_records_with_the_mpc_preview_of_every_command(tmp_path):
    out = tmp_path / "data"
    argv = ["augment", "--policy", "expert", "--env", ENV_ID, "--episodes", "1", "--keep",
            "all", "--max-steps", "2", "--out", str(out), "--image-size", "32",
            "--garment-resolution", "7", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    (meta,) = episode_metadata(open_dataset("dpl_aug_env/augmented-2x-mpc-v0", out))
    assert meta["preview"] == 5  # Table I's, as evaluate, video and continual

    from dpl_aug_env.playback import MPC_PREVIEW

    assert MPC_PREVIEW == 5


def test_a_checkpoint_collection_resumes_from_another_directory_and_a_legacy_fingerprint(
    tmp_path,
):
    torch = pytest.importorskip("torch")
    import hashlib
    import shutil

    from dpl_aug_env.data.store import METADATA_KEY, DatasetError, fingerprint_digest
    from dpl_aug_env.policies.checkpoint import save_checkpoint
    from dpl_aug_env.policies.normalization import JointNormalizer
    from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig

    env = gym.make(ENV_ID, obs_mode="pixels", **SMALL)
    low, high = env.action_space.low, env.action_space.high
    env.close()
    config = SARNNConfig(k_dim=3, rec_dim=8, image_size=(32, 32), channels=(4, 6))
    torch.manual_seed(0)
    normalizer = JointNormalizer(low, high)
    first = save_checkpoint(tmp_path / "here" / "tiny.pt", SARNN(config), normalizer)
    moved = tmp_path / "there" / "tiny.pt"
    moved.parent.mkdir()
    shutil.copyfile(first, moved)
    settings = {"root": tmp_path / "data", "max_steps": 3, **FAST}
    dataset_id = "dpl_aug_env/sarnn-v0"
    collect(str(first), dataset_id, episodes=1, **settings)
    policy = episode_metadata(open_dataset(dataset_id, tmp_path / "data"))[0]["policy"]
    assert policy == {
        "checkpoint": "tiny.pt",
        "sha256": hashlib.sha256(first.read_bytes()).hexdigest(),
    }
    result = collect(str(moved), dataset_id, episodes=2, **settings)
    assert (result.resumed_from, result.episodes) == (1, 2)

    # A dataset whose settings name the checkpoint's absolute path (as written before) resumes.
    dataset = open_dataset(dataset_id, tmp_path / "data")
    ours = dict(dataset.storage.metadata[METADATA_KEY])
    legacy = dict(ours["collection"])
    legacy["policy"] = {**legacy["policy"], "checkpoint": str(first.resolve())}
    ours.update(collection=legacy, fingerprint=fingerprint_digest(legacy))
    dataset.storage.update_metadata({METADATA_KEY: ours})
    result = collect(str(moved), dataset_id, episodes=3, **settings)
    assert (result.resumed_from, result.episodes) == (2, 3)
    stored = open_dataset(dataset_id, tmp_path / "data").storage.metadata[METADATA_KEY]
    assert stored["fingerprint"] == ours["fingerprint"]

    # Other bytes under the same name are another policy.
    torch.manual_seed(1)
    save_checkpoint(moved, SARNN(config), normalizer)
    with pytest.raises(DatasetError, match="other settings"):
        collect(str(moved), dataset_id, episodes=4, **settings)


def test_the_packaged_checkpoint_is_named_as_results_name_it():
    import hashlib

    from dpl_aug_env._registration import V1_ENV_ID
    from dpl_aug_env.data.config import policy_identity
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path

    packaged = default_checkpoint_path(V1_ENV_ID)
    assert policy_identity("sarnn", V1_ENV_ID) == {
        "name": "sarnn",
        "checkpoint": f"dpl_aug_env/policies/checkpoints/{packaged.name}",
        "sha256": hashlib.sha256(packaged.read_bytes()).hexdigest(),
    }
    # Given by its path, it is the same file: the same identity but for the name "sarnn".
    assert policy_identity(str(packaged), V1_ENV_ID) == {
        "checkpoint": f"dpl_aug_env/policies/checkpoints/{packaged.name}",
        "sha256": hashlib.sha256(packaged.read_bytes()).hexdigest(),
    }
