"""Collectors and datasets: round trip, resume, parallel runs, success filtering, bad inputs."""

import json
import shutil

import gymnasium as gym
import h5py
import minari
import numpy as np
import pytest

from dpl_aug_env.cli import main
from dpl_aug_env.data import (
    DatasetError,
    collect,
    episode_metadata,
    load_sequences,
    open_dataset,
    package_metadata,
)
from dpl_aug_env.envs import HOME_POSTURE
from dpl_aug_env.evaluation import make_policy
from dpl_aug_env.playback import Playback

ENV_ID = "dpl_aug_env/GarmentPickPlace-v0"
SMALL = {"image_size": 32, "garment_resolution": 7}
"""Small images and a 7 x 7 garment keep the rollouts cheap."""
SHORT = {"env_id": ENV_ID, "env_kwargs": SMALL, "keep": "all", "max_steps": 8, "progress": False}


def _same_episodes(root_a, id_a, root_b, id_b):
    """Assert two datasets hold equal episodes, dense tick logs included."""
    a, b = open_dataset(id_a, root_a), open_dataset(id_b, root_b)
    assert a.total_episodes == b.total_episodes
    for x, y in zip(a.iterate_episodes(), b.iterate_episodes(), strict=True):
        for key in x.observations:
            np.testing.assert_array_equal(x.observations[key], y.observations[key])
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.rewards, y.rewards)
        np.testing.assert_array_equal(x.terminations, y.terminations)
        np.testing.assert_array_equal(x.truncations, y.truncations)
        for key, value in x.infos.items():
            if isinstance(value, dict):
                assert set(value) == set(y.infos[key])
                for inner, array in value.items():
                    np.testing.assert_array_equal(array, y.infos[key][inner])
            else:
                np.testing.assert_array_equal(value, y.infos[key])
    ma = [{k: v for k, v in m.items() if k != "smoother_stats"} for m in episode_metadata(a)]
    mb = [{k: v for k, v in m.items() if k != "smoother_stats"} for m in episode_metadata(b)]
    assert ma == mb


class CrashOnce:
    """The demonstrator, raising partway through one episode while a flag file exists."""

    fingerprint = "tests.CrashOnce"

    def __init__(self, flag, seed=1, step=5):
        self.flag, self.seed, self.step = flag, seed, step

    def __call__(self, env, seed):
        """Return the episode's policy."""
        policy = make_policy("expert", env, seed=seed)
        if seed != self.seed or not self.flag.exists():
            return policy
        flag, step = self.flag, self.step

        class Crashing:
            def __init__(self):
                self.calls = 0

            def reset(self):
                policy.reset()

            def act(self, obs):
                self.calls += 1
                if self.calls == step:
                    flag.unlink()
                    raise RuntimeError("simulated crash mid-episode")
                return policy.act(obs)

        return Crashing()


class HoldOnOddSeeds:
    """The demonstrator on even seeds; on odd seeds the arm stays home (the episode fails)."""

    fingerprint = "tests.HoldOnOddSeeds"

    def __call__(self, env, seed):
        """Return the episode's policy."""
        if seed % 2 == 0:
            return make_policy("expert", env, seed=seed)

        class Hold:
            def act(self, obs):
                return np.append(HOME_POSTURE, 0.09).astype(np.float32)

        return Hold()


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Two short demonstrations (keep all) under a fresh root."""
    root = tmp_path_factory.mktemp("demos")
    result = collect("expert", "dpl_aug_env/demos-v0", root=root, episodes=2, **SHORT)
    return root, result


# ---------------------------------------------------------------------------------- round trip
def test_round_trip_gives_back_the_exact_frames_joints_and_actions(demos, monkeypatch):
    root, result = demos
    assert result.episodes == 2 and result.complete and result.added == 2
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    dataset = minari.load_dataset("dpl_aug_env/demos-v0")  # Minari's own loader
    assert dataset.total_episodes == 2 and dataset.total_steps == 16
    env = gym.make(ENV_ID, obs_mode="pixels", **SMALL)
    try:
        for seed, episode in enumerate(dataset.iterate_episodes()):
            policy = make_policy("expert", env, seed=seed)
            obs, _ = env.reset(seed=seed)
            policy.reset(seed=seed)
            frames, joints, targets = [obs["pixels"]], [obs["agent_pos"]], []
            for _ in range(8):
                action = policy.act(obs)
                targets.append(env.unwrapped.validate_action(action))
                obs, *_ = env.step(action)
                frames.append(obs["pixels"])
                joints.append(obs["agent_pos"])
            np.testing.assert_array_equal(episode.observations["pixels"], np.stack(frames))
            np.testing.assert_array_equal(episode.observations["agent_pos"], np.stack(joints))
            np.testing.assert_allclose(episode.actions, np.stack(targets), atol=1e-6)
            assert episode.observations["pixels"].dtype == np.uint8
            assert episode.truncations[-1] and not episode.terminations.any()
            np.testing.assert_allclose(episode.infos["task_time"], np.arange(9) * 0.1, atol=1e-9)
            np.testing.assert_array_equal(episode.infos["policy_step"], np.arange(9))
            assert episode.infos["waypoints"].shape == (8, 9)
    finally:
        env.close()


def test_metadata_of_the_dataset_and_its_episodes(demos):
    root, _ = demos
    dataset = open_dataset("dpl_aug_env/demos-v0", root)
    ours = package_metadata(dataset)
    assert ours["package_version"] and ours["env_id"] == ENV_ID
    assert ours["env_kwargs"] == {"obs_mode": "pixels", **SMALL}
    assert ours["dataset_period"] == 0.1 and ours["collection"]["keep"] == "all"
    assert ours["runs"][0]["command"]
    assert ours["summary"] == {"episodes": 2, "attempts": 2, "successes": 0, "dataset_steps": 16}
    assert dataset.storage.metadata["jpeg_encoding"] is False
    first, second = episode_metadata(dataset)
    assert (first["seed"], second["seed"]) == (0, 1)
    assert first["speed"] == 1.0 and first["smoother"] == "env-linear"
    assert first["success"] is False and first["policy"] == "expert"
    assert first["task_time_s"] == pytest.approx(0.8)
    assert first["dataset_steps"] == 8 and first["policy_steps"] == 8
    assert dataset.env_spec is not None and dataset.env_spec.kwargs["image_size"] == 32


def test_rerun_with_same_arguments_is_a_no_op_and_more_episodes_extend(demos, tmp_path):
    root, _ = demos
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    again = collect("expert", "dpl_aug_env/demos-v0", root=copy, episodes=2, **SHORT)
    assert (again.episodes, again.added, again.attempts) == (2, 0, 2)
    more = collect("expert", "dpl_aug_env/demos-v0", root=copy, episodes=3, **SHORT)
    assert (more.episodes, more.added, more.resumed_from) == (3, 1, 2)
    assert [m["seed"] for m in episode_metadata(open_dataset("dpl_aug_env/demos-v0", copy))] == [
        0,
        1,
        2,
    ]


# ---------------------------------------------------------------------------------- resume
def test_resume_after_a_crash_mid_episode_equals_an_uninterrupted_run(tmp_path):
    flag = tmp_path / "crash"
    flag.touch()
    policy = CrashOnce(flag)
    settings = {"episodes": 3, **SHORT}
    with pytest.raises(RuntimeError, match="simulated crash"):
        collect(policy, "dpl_aug_env/crash-v0", root=tmp_path / "a", **settings)
    partial = open_dataset("dpl_aug_env/crash-v0", tmp_path / "a")
    assert partial.total_episodes == 1  # the finished episode; nothing of the crashed one
    assert [m["seed"] for m in episode_metadata(partial)] == [0]
    resumed = collect(policy, "dpl_aug_env/crash-v0", root=tmp_path / "a", **settings)
    assert (resumed.resumed_from, resumed.added, resumed.episodes) == (1, 2, 3)
    reference = collect(policy, "dpl_aug_env/crash-v0", root=tmp_path / "b", **settings)
    assert reference.added == 3
    _same_episodes(tmp_path / "a", "dpl_aug_env/crash-v0", tmp_path / "b", "dpl_aug_env/crash-v0")


def test_an_episode_half_written_by_a_crash_is_removed_and_collected_again(tmp_path, monkeypatch):
    from minari.dataset._storages.hdf5_storage import HDF5Storage

    original = HDF5Storage.update_episode_metadata
    calls = []

    def killed_on_second(self, metadatas, episode_indices=None):
        calls.append(1)
        if len(calls) == 2:  # episode 1's data is on disk, its metadata is not
            raise KeyboardInterrupt
        return original(self, metadatas, episode_indices)

    monkeypatch.setattr(HDF5Storage, "update_episode_metadata", killed_on_second)
    with pytest.raises(KeyboardInterrupt):
        collect("expert", "dpl_aug_env/torn-v0", root=tmp_path / "a", episodes=2, **SHORT)
    monkeypatch.setattr(HDF5Storage, "update_episode_metadata", original)
    with h5py.File(tmp_path / "a/dpl_aug_env/torn-v0/data/main_data.hdf5", "r") as file:
        assert "episode_1" in file and "attempt" not in file["episode_1"].attrs
    assert open_dataset("dpl_aug_env/torn-v0", tmp_path / "a").total_episodes == 2
    resumed = collect("expert", "dpl_aug_env/torn-v0", root=tmp_path / "a", episodes=2, **SHORT)
    assert (resumed.resumed_from, resumed.episodes) == (1, 2)
    collect("expert", "dpl_aug_env/torn-v0", root=tmp_path / "b", episodes=2, **SHORT)
    _same_episodes(tmp_path / "a", "dpl_aug_env/torn-v0", tmp_path / "b", "dpl_aug_env/torn-v0")


# ---------------------------------------------------------------------------------- parallel
def test_two_workers_write_the_dataset_one_worker_writes(demos, tmp_path):
    root, _ = demos
    result = collect(
        "expert", "dpl_aug_env/demos-v0", root=tmp_path, episodes=2, workers=2, **SHORT
    )
    assert result.workers == 2 and result.backend == "process"
    _same_episodes(root, "dpl_aug_env/demos-v0", tmp_path, "dpl_aug_env/demos-v0")


@pytest.mark.slow
def test_ray_backend_writes_the_same_dataset(demos, tmp_path):
    ray = pytest.importorskip("ray")
    root, _ = demos
    try:
        result = collect(
            "expert",
            "dpl_aug_env/demos-v0",
            root=tmp_path,
            episodes=2,
            workers=2,
            backend="ray",
            **SHORT,
        )
    finally:
        if ray.is_initialized():
            ray.shutdown()
    assert result.backend == "ray" and result.episodes == 2
    _same_episodes(root, "dpl_aug_env/demos-v0", tmp_path, "dpl_aug_env/demos-v0")


# ---------------------------------------------------------------------------------- success
@pytest.mark.slow
def test_keep_success_drops_failed_episodes_but_records_their_attempts(tmp_path):
    result = collect(
        HoldOnOddSeeds(),
        "dpl_aug_env/success-v0",
        root=tmp_path,
        episodes=1,
        first_seed=1,
        env_kwargs=SMALL,
        keep="success",
        max_steps=220,
        progress=False,
    )
    assert (result.attempts, result.successes, result.episodes) == (2, 1, 1)
    dataset = open_dataset("dpl_aug_env/success-v0", tmp_path)
    (meta,) = episode_metadata(dataset)
    assert meta["seed"] == 2 and meta["success"] is True and meta["terminated"] is True
    episode = dataset[0]
    assert episode.terminations[-1] and episode.infos["is_success"][-1]
    assert not episode.infos["is_success"][:-1].any()
    ledger = json.loads((tmp_path / "dpl_aug_env/success-v0/collection.json").read_text())
    assert [(a["seed"], a["success"], a["kept"]) for a in ledger["attempts"]] == [
        (1, False, False),
        (2, True, True),
    ]
    # Resuming does not roll the failed attempt out again.
    again = collect(
        HoldOnOddSeeds(),
        "dpl_aug_env/success-v0",
        root=tmp_path,
        episodes=1,
        first_seed=1,
        env_kwargs=SMALL,
        keep="success",
        max_steps=220,
        progress=False,
    )
    assert (again.attempts, again.added, again.episode_wall_s) == (2, 0, [])


def test_max_attempts_stops_a_policy_that_never_succeeds(tmp_path):
    with pytest.warns(UserWarning, match="0 of 1 episodes after 2 attempts"):
        result = collect(
            "expert",
            "dpl_aug_env/never-v0",
            root=tmp_path,
            episodes=1,
            keep="success",
            max_attempts=2,
            max_steps=3,
            env_kwargs=SMALL,
            progress=False,
        )
    assert (result.episodes, result.attempts, result.complete) == (0, 2, False)


# ---------------------------------------------------------------------------------- loader
def test_loader_splits_by_episode_with_train_statistics(demos, tmp_path):
    root, _ = demos
    shutil.copytree(root, tmp_path, dirs_exist_ok=True)
    collect("expert", "dpl_aug_env/more-v0", root=tmp_path, episodes=2, first_seed=5, **SHORT)
    data = load_sequences(
        ["dpl_aug_env/demos-v0", "dpl_aug_env/more-v0"], tmp_path, validation_fraction=0.5
    )
    assert len(data.train) == 2 and len(data.validation) == 2
    for dataset_id in ("dpl_aug_env/demos-v0", "dpl_aug_env/more-v0"):  # both in both splits
        assert {e.dataset_id for e in data.train} >= {dataset_id}
        assert {e.dataset_id for e in data.validation} >= {dataset_id}
    keys = {(e.dataset_id, e.episode_id) for e in data.train}
    assert keys.isdisjoint((e.dataset_id, e.episode_id) for e in data.validation)
    assert all(e.actions.shape == (len(e) - 1, 9) for e in data.train)
    train_joints = np.concatenate([e.joints for e in data.train])
    np.testing.assert_array_equal(data.joint_min, train_joints.min(axis=0))
    np.testing.assert_array_equal(data.joint_max, train_joints.max(axis=0))
    normalized = data.normalize(train_joints)
    assert normalized.min() >= 0 and normalized.max() <= 1
    np.testing.assert_allclose(data.denormalize(normalized), train_joints, atol=1e-6)
    images, joints, lengths = data.stack("train")
    assert images.shape == (2, 9, 32, 32, 3) and joints.shape == (2, 9, 9)
    np.testing.assert_array_equal(lengths, [9, 9])
    assert data.period == 0.1 and data.summary()["train_frames"] == 18
    assert data.summary()["env_ids"] == [ENV_ID, ENV_ID]
    first = load_sequences("dpl_aug_env/demos-v0", tmp_path, validation_fraction=0.0,
                           max_episodes=1)  # fmt: skip
    assert [e.episode_id for e in first.train] == [0] and not first.validation
    full = load_sequences("dpl_aug_env/demos-v0", tmp_path, validation_fraction=0.0)
    assert [e.episode_id for e in full.train] == [0, 1]
    np.testing.assert_array_equal(first.train[0].joints, full.train[0].joints)
    # With a validation split, the first episodes' sets are the whole split's, cut to them.
    for seed in range(8):
        whole = load_sequences("dpl_aug_env/demos-v0", tmp_path, validation_fraction=0.5,
                               seed=seed)  # fmt: skip
        ids = {
            name: {e.episode_id for e in getattr(whole, name)} for name in ("train", "validation")
        }
        if 0 in ids["validation"]:
            with pytest.raises(DatasetError, match="are all held out"):
                load_sequences("dpl_aug_env/demos-v0", tmp_path, validation_fraction=0.5,
                               seed=seed, max_episodes=1)  # fmt: skip
        else:
            cut = load_sequences("dpl_aug_env/demos-v0", tmp_path, validation_fraction=0.5,
                                 seed=seed, max_episodes=1)  # fmt: skip
            assert [e.episode_id for e in cut.train] == [0] and not cut.validation
    with pytest.raises(DatasetError, match="holds 2 episodes, fewer than max_episodes=3"):
        load_sequences("dpl_aug_env/demos-v0", tmp_path, max_episodes=3)
    with pytest.raises(ValueError, match="max_episodes"):
        load_sequences("dpl_aug_env/demos-v0", tmp_path, max_episodes=0)
    same = load_sequences(
        ["dpl_aug_env/demos-v0", "dpl_aug_env/more-v0"], tmp_path, validation_fraction=0.5
    )
    assert [(e.dataset_id, e.episode_id) for e in same.validation] == [
        (e.dataset_id, e.episode_id) for e in data.validation
    ]


# ---------------------------------------------------------------------------------- bad inputs
def test_missing_and_corrupt_datasets_give_clear_errors(demos, tmp_path):
    root, _ = demos
    with pytest.raises(DatasetError, match=r"no dataset 'dpl_aug_env/nope-v0'.*demos-v0"):
        load_sequences("dpl_aug_env/nope-v0", root)
    shutil.copytree(root, tmp_path, dirs_exist_ok=True)
    main_file = tmp_path / "dpl_aug_env/demos-v0/data/main_data.hdf5"
    main_file.write_bytes(b"not an hdf5 file")
    with pytest.raises(DatasetError, match="corrupt"):
        load_sequences("dpl_aug_env/demos-v0", tmp_path)
    metadata = tmp_path / "dpl_aug_env/demos-v0/data/metadata.json"
    metadata.write_text('{"total_episodes": ')
    with pytest.raises(DatasetError, match="unreadable or corrupt"):
        open_dataset("dpl_aug_env/demos-v0", tmp_path)
    with pytest.raises(DatasetError, match="corrupt"):
        collect("expert", "dpl_aug_env/demos-v0", root=tmp_path, episodes=2, **SHORT)


def test_a_dataset_whose_spaces_do_not_match_the_env(demos, tmp_path):
    from minari.serialization import deserialize_space, serialize_space

    root, _ = demos
    env = gym.make(ENV_ID, obs_mode="pixels", image_size=48, garment_resolution=7)
    try:
        with pytest.raises(DatasetError, match="observation space"):
            load_sequences("dpl_aug_env/demos-v0", root, env=env)
    finally:
        env.close()
    # Same settings, other spaces (e.g. written by another version of the env): not resumed.
    shutil.copytree(root, tmp_path, dirs_exist_ok=True)
    path = tmp_path / "dpl_aug_env/demos-v0/data/metadata.json"
    metadata = json.loads(path.read_text())
    space = deserialize_space(metadata["observation_space"])
    space.spaces["pixels"] = gym.spaces.Box(0, 255, (48, 48, 3), np.uint8)
    metadata["observation_space"] = serialize_space(space)
    path.write_text(json.dumps(metadata))
    with pytest.raises(DatasetError, match=r"observation space .* does not match"):
        collect("expert", "dpl_aug_env/demos-v0", root=tmp_path, episodes=3, **SHORT)
    assert open_dataset("dpl_aug_env/demos-v0", tmp_path).total_episodes == 2


def test_a_collection_of_a_task_that_changed_is_not_resumed(demos, tmp_path, monkeypatch):
    import dpl_aug_env.rollout

    root, _ = demos
    shutil.copytree(root, tmp_path, dirs_exist_ok=True)
    stored = package_metadata(open_dataset("dpl_aug_env/demos-v0", tmp_path))["collection"]
    assert len(stored["task_fingerprint"]) == 16
    # The env's reset state differs from the one the dataset was collected on.
    monkeypatch.setattr(dpl_aug_env.rollout, "env_task_fingerprint", lambda env, seed: "0" * 16)
    with pytest.raises(DatasetError, match=r"other settings \(task_fingerprint: '[0-9a-f]{16}' "
                       r"there, '0{16}' now"):  # fmt: skip
        collect("expert", "dpl_aug_env/demos-v0", root=tmp_path, episodes=3, **SHORT)
    assert open_dataset("dpl_aug_env/demos-v0", tmp_path).total_episodes == 2


def test_an_output_path_holding_another_dataset_is_never_overwritten(demos, tmp_path):
    root, _ = demos
    shutil.copytree(root, tmp_path, dirs_exist_ok=True)
    before = (tmp_path / "dpl_aug_env/demos-v0/data/main_data.hdf5").read_bytes()
    with pytest.raises(DatasetError, match=r"other settings \(max_steps: 8 there, 4 now"):
        collect(
            "expert", "dpl_aug_env/demos-v0", root=tmp_path, episodes=2, **{**SHORT, "max_steps": 4}
        )
    with pytest.raises(DatasetError, match="other settings"):
        collect(
            "expert",
            "dpl_aug_env/demos-v0",
            root=tmp_path,
            episodes=2,
            **{**SHORT, "env_kwargs": {**SMALL, "image_size": 48}},
        )
    assert (tmp_path / "dpl_aug_env/demos-v0/data/main_data.hdf5").read_bytes() == before
    # A Minari dataset written by someone else.
    env = gym.make(ENV_ID, obs_mode="state")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
        with pytest.warns(UserWarning):
            minari.create_dataset_from_buffers("dpl_aug_env/foreign-v0", [], env=env)
    env.close()
    with pytest.raises(DatasetError, match="holds another dataset"):
        collect("expert", "dpl_aug_env/foreign-v0", root=tmp_path, episodes=1, **SHORT)
    # Files that are no dataset: an error, and overwrite refuses to delete them.
    (tmp_path / "dpl_aug_env/notes-v0").mkdir()
    (tmp_path / "dpl_aug_env/notes-v0/thesis.tex").write_text("keep me")
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="not a dataset"):
            collect(
                "expert",
                "dpl_aug_env/notes-v0",
                root=tmp_path,
                episodes=1,
                overwrite=overwrite,
                **SHORT,
            )
    assert (tmp_path / "dpl_aug_env/notes-v0/thesis.tex").read_text() == "keep me"
    # With overwrite, a dataset is replaced.
    replaced = collect(
        "expert",
        "dpl_aug_env/demos-v0",
        root=tmp_path,
        episodes=1,
        overwrite=True,
        **{**SHORT, "max_steps": 4},
    )
    assert (replaced.episodes, replaced.resumed_from, replaced.dataset_steps) == (1, 0, 4)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"episodes": 0}, "episodes must be"),
        ({"workers": 0}, "workers must be"),
        ({"keep": "most"}, "keep must be"),
        ({"backend": "dask"}, "backend must be"),
        ({"playback": Playback(2.0, "mpc", preview=0)}, "preview must be"),
        ({"dataset_period": 0.05}, "choose speed"),  # the env's own steps are 0.1 s
        ({"playback": Playback(1.5, "linear", 1), "dataset_period": 0.1025}, "control periods"),
        ({"dataset_id": "demos"}, "version suffix|malformed"),
        ({"policy": "no-such-policy"}, "unknown policy"),
        ({"env_kwargs": {"image_size": object()}}, "JSON-ready"),
    ],
)
def test_bad_arguments_are_refused_before_anything_is_written(tmp_path, settings, message):
    arguments = {
        "policy": "expert",
        "dataset_id": "dpl_aug_env/bad-v0",
        "root": tmp_path,
        **SHORT,
        **settings,
    }
    with pytest.raises(ValueError, match=message):
        collect(arguments.pop("policy"), arguments.pop("dataset_id"), **arguments)
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------------- CLI
def test_cli_demos_writes_json_and_resumes(tmp_path, capsys, monkeypatch):
    argv = [
        "demos",
        "--episodes", "1",
        "--max-steps", "3",
        "--keep", "all",
        "--out", str(tmp_path / "data"),
        "--image-size", "32",
        "--garment-resolution", "7",
        "--no-progress",
        "--json", str(tmp_path / "demos.json"),
    ]  # fmt: skip
    assert main(argv) == 0
    payload = json.loads((tmp_path / "demos.json").read_text())
    assert payload["dataset_id"] == "dpl_aug_env/demos-v1"  # the default env's
    assert payload["root"] == str((tmp_path / "data").absolute())
    assert payload["episodes"] == 1 and payload["complete"] is True
    monkeypatch.setenv("MINARI_DATASETS_PATH", payload["root"])
    assert minari.load_dataset(payload["dataset_id"]).total_steps == 3
    assert main(argv) == 0
    assert "1 episodes (0 added, resumed from 1)" in capsys.readouterr().out
    assert main([*argv[:-2], "--max-steps", "2"]) == 2
    assert "other settings" in capsys.readouterr().err


def test_signals_are_held_until_an_append_is_written():
    import os
    import signal

    from dpl_aug_env.data.store import deferred_signals

    reached = []
    # A process started in the background by a shell may inherit SIGINT ignored; the test
    # sets Python's own handler so that what it checks does not depend on how it was started.
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with deferred_signals():
                os.kill(os.getpid(), signal.SIGINT)
                reached.append("after the signal")
        assert reached == ["after the signal"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_a_file_that_is_no_checkpoint_fails_before_a_dataset_is_created(tmp_path):
    pytest.importorskip("torch")
    bogus = tmp_path / "notes.pt"
    bogus.write_text("not a checkpoint")
    with pytest.raises(ValueError, match=r"notes\.pt is not a readable SARNN checkpoint"):
        collect(str(bogus), "dpl_aug_env/bogus-v0", root=tmp_path / "data", episodes=1, **SHORT)
    assert not (tmp_path / "data").exists()


def test_demonstrations_are_named_after_their_env():
    from dpl_aug_env.data import DEMOS_DATASET_ID, demos_dataset_id

    assert demos_dataset_id("dpl_aug_env/GarmentPickPlace-v1") == "dpl_aug_env/demos-v1"
    assert demos_dataset_id("dpl_aug_env/GarmentPickPlace-v0") == "dpl_aug_env/demos-v0"
    assert DEMOS_DATASET_ID == "dpl_aug_env/demos-v1"  # the default env's
    assert demos_dataset_id("lab/FoldTowel-v2") == "dpl_aug_env/foldtowel-demos-v2"
    with pytest.raises(ValueError, match="not of the form"):
        demos_dataset_id("no-version")
