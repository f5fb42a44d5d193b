"""Downsampled datasets: the kept frames, exactly; resuming; loading; errors."""

import json
import math

import numpy as np
import pytest

from dpl_aug_env.cli import main
from dpl_aug_env.data import DatasetError, collect, episode_metadata, load_sequences, open_dataset
from dpl_aug_env.data.downsample import downsample, kept_frames

SOURCE = "dpl_aug_env/short-v0"
SMALL = {"image_size": 32, "garment_resolution": 7}


@pytest.fixture(scope="module")
def source_root(tmp_path_factory):
    """Three short demonstrations, 25 and 26 steps long (odd and even lengths)."""
    root = tmp_path_factory.mktemp("downsample")
    collect("expert", SOURCE, root=root, episodes=3, env_kwargs=SMALL, keep="all", max_steps=25,
            progress=False)  # fmt: skip
    return root


@pytest.mark.parametrize(
    ("steps", "factor", "frames"),
    [
        (10, 2, [0, 2, 4, 6, 8, 10]),
        (9, 2, [0, 2, 4, 6, 8, 9]),
        (5, 10, [0, 5]),
        (3, 3, [0, 3]),
        (10, 1.5, [0, 2, 3, 5, 6, 8, 9, 10]),
        (9, 2.25, [0, 2, 5, 7, 9]),
    ],
)
def test_every_kth_frame_and_always_the_last_is_kept(steps, factor, frames):
    assert kept_frames(steps, factor).tolist() == frames


@pytest.mark.parametrize("factor", [1.5, 2.25, 3.375, 2, 3.0])
def test_kept_frames_are_factor_steps_apart_on_average(factor):
    frames = kept_frames(400, factor)
    gaps = np.diff(frames[:-1])
    assert set(gaps.tolist()) <= {math.floor(factor), math.ceil(factor)}
    assert frames[-2] / (len(frames) - 2) == pytest.approx(factor, abs=1 / len(frames))


def test_a_fractional_factor_names_its_dataset_with_a_p(source_root):
    result = downsample(SOURCE, 1.5, source_root, command="test")
    assert result.dataset_id == f"{SOURCE}-every1p5-v0" and result.factor == 1.5
    first = next(open_dataset(result.dataset_id, source_root).iterate_episodes())
    source = next(open_dataset(SOURCE, source_root).iterate_episodes())
    frames = kept_frames(len(source.actions), 1.5)
    pixels = source.observations["pixels"]
    np.testing.assert_array_equal(first.observations["pixels"], pixels[frames])
    assert episode_metadata(open_dataset(result.dataset_id, source_root))[0]["speed"] == 1.5
    # A whole factor given as a float is the int's dataset, not another one.
    assert downsample(SOURCE, 3.0, source_root, command="test").dataset_id == f"{SOURCE}-every3-v0"


def test_the_downsampled_episodes_are_the_source_frames_actions_and_rewards(source_root):
    result = downsample(SOURCE, 3, source_root, command="test")
    assert result.dataset_id == f"{SOURCE}-every3-v0" and result.episodes == 3
    source = list(open_dataset(SOURCE, source_root).iterate_episodes())
    written = open_dataset(result.dataset_id, source_root)
    for before, after in zip(source, written.iterate_episodes(), strict=True):
        frames = kept_frames(len(before.actions), 3)
        for key in ("pixels", "agent_pos"):
            np.testing.assert_array_equal(after.observations[key], before.observations[key][frames])
        np.testing.assert_array_equal(after.actions, before.actions[frames[1:] - 1])
        assert after.rewards.sum() == pytest.approx(before.rewards.sum(), rel=1e-12)
        assert after.terminations[-1] == before.terminations[-1]
        assert after.truncations[-1] == before.truncations[-1]
        assert not after.terminations[:-1].any() and not after.truncations[:-1].any()
        np.testing.assert_array_equal(after.infos["task_time"], before.infos["task_time"][frames])
        assert "waypoints" not in after.infos
    metas = episode_metadata(written)
    assert [m["seed"] for m in metas] == [0, 1, 2]
    assert all(m["speed"] == 3.0 and m["source_episode_id"] == i for i, m in enumerate(metas))
    training = load_sequences(result.dataset_id, source_root, validation_fraction=0.0)
    assert training.period == pytest.approx(0.1)
    assert sum(len(e) for e in training.train) == result.dataset_steps + result.episodes


def test_an_interrupted_downsampling_resumes_to_the_same_dataset(source_root, tmp_path):
    whole = downsample(SOURCE, 2, source_root, dataset_id="dpl_aug_env/whole-v0", command="t")
    part = downsample(SOURCE, 2, source_root, dataset_id="dpl_aug_env/part-v0", max_episodes=1,
                      command="t")  # fmt: skip
    assert part.episodes == 1
    resumed = downsample(SOURCE, 2, source_root, dataset_id="dpl_aug_env/part-v0", command="t")
    assert resumed.resumed_from == 1 and resumed.episodes == 3
    assert resumed.dataset_steps == whole.dataset_steps
    a = open_dataset("dpl_aug_env/whole-v0", source_root).iterate_episodes()
    b = open_dataset("dpl_aug_env/part-v0", source_root).iterate_episodes()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.observations["pixels"], y.observations["pixels"])
        np.testing.assert_array_equal(x.actions, y.actions)
    # Another factor into the same dataset.
    with pytest.raises(DatasetError, match=r"other settings \(factor: 2 there, 3 now"):
        downsample(SOURCE, 3, source_root, dataset_id="dpl_aug_env/part-v0", command="t")


def test_the_downsampled_dataset_can_be_written_to_another_directory(source_root, tmp_path):
    result = downsample(SOURCE, 2, source_root, out_root=tmp_path, dataset_id=SOURCE, command="t")
    assert result.root == str(tmp_path) and result.episodes == 3
    beside = downsample(SOURCE, 2, source_root, command="t")  # the same frames beside the source
    a = open_dataset(SOURCE, tmp_path).iterate_episodes()
    b = open_dataset(beside.dataset_id, source_root).iterate_episodes()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.observations["pixels"], y.observations["pixels"])


def test_bad_arguments_are_refused(source_root):
    for factor in (1, 0.5, float("nan"), True, "2"):
        with pytest.raises(ValueError, match="factor must be a real number > 1"):
            downsample(SOURCE, factor, source_root)
    with pytest.raises(ValueError, match="max_episodes"):
        downsample(SOURCE, 2, source_root, max_episodes=0)
    with pytest.raises(DatasetError, match="fewer than"):
        downsample(SOURCE, 2, source_root, max_episodes=9)
    with pytest.raises(ValueError, match="differ"):
        downsample(SOURCE, 2, source_root, dataset_id=SOURCE)
    with pytest.raises(DatasetError, match="no dataset 'dpl_aug_env/absent-v0' in"):
        downsample("dpl_aug_env/absent-v0", 2, source_root)


def test_the_command_writes_the_documented_json(source_root, tmp_path, capsys):
    out = tmp_path / "d.json"
    status = main(["downsample", "--data", SOURCE, "--factor", "4", "--root", str(source_root),
                   "--json", str(out)])  # fmt: skip
    assert status == 0
    written = json.loads(out.read_text())
    assert written["dataset_id"] == f"{SOURCE}-every4-v0" and written["factor"] == 4
    assert main(["downsample", "--data", SOURCE, "--factor", "1", "--root", str(source_root)]) == 2
    assert "factor" in capsys.readouterr().err
