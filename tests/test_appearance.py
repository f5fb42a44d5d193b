"""The room's appearance option of ``GarmentPickPlace-v1`` (``appearance=``)."""

from __future__ import annotations

import colorsys
import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import dpl_aug_env  # noqa: F401
from dpl_aug_env.envs.appearance import (
    APPEARANCES,
    FLOOR_PATTERNS,
    HELDOUT,
    TRAIN,
    Appearance,
    bands_overlap,
    floor_texture,
    resolve,
)

V1 = "dpl_aug_env/GarmentPickPlace-v1"


def make(appearance: str | None = None):
    kwargs = {} if appearance is None else {"appearance": appearance}
    return gym.make(V1, **kwargs)


def in_bands(value: float, bands) -> bool:
    return any(low <= value <= high for low, high in bands)


def test_the_train_and_heldout_sets_are_disjoint():
    assert not set(TRAIN.floor_patterns) & set(HELDOUT.floor_patterns)
    assert set(TRAIN.floor_patterns) | set(HELDOUT.floor_patterns) == set(FLOOR_PATTERNS)
    for name in ("hues", "light_factor", "light_tilt"):
        assert not bands_overlap(getattr(TRAIN, name), getattr(HELDOUT, name)), name


def test_bands_overlap_is_not_fooled_by_touching_bands():
    assert bands_overlap(((0.0, 0.5),), ((0.4, 0.6),))
    assert not bands_overlap(((0.0, 0.5),), ((0.5, 0.6),))


@pytest.mark.parametrize("own, other", [(TRAIN, HELDOUT), (HELDOUT, TRAIN)])
def test_every_draw_falls_in_its_own_set_and_outside_the_other(own, other):
    rng = np.random.default_rng(3)
    for _ in range(200):
        drawn = own.draw(rng)
        assert drawn["floor_pattern"] in own.floor_patterns
        assert in_bands(drawn["light_factor"], own.light_factor)
        assert not in_bands(drawn["light_factor"], other.light_factor)
        assert in_bands(drawn["light_tilt_rad"], own.light_tilt)
        assert not in_bands(drawn["light_tilt_rad"], other.light_tilt)
        hue = colorsys.rgb_to_hsv(*drawn["housing_colour"])[0]
        if colorsys.rgb_to_hsv(*drawn["housing_colour"])[1] > 0.01:  # a hue to speak of
            assert in_bands(hue, own.hues) and not in_bands(hue, other.hues), hue
        assert np.all(np.abs(drawn["camera_shift_m"]) <= own.camera_shift)


def test_the_default_room_is_v1_as_it_was():
    plain, named = make(), make("default")
    for seed in (0, 4):
        a, info_a = plain.reset(seed=seed)
        b, info_b = named.reset(seed=seed)
        assert np.array_equal(a["pixels"], b["pixels"])
        assert "appearance" not in info_a and "appearance" not in info_b
    assert resolve("default") is None and resolve(None) is None


def test_a_room_repeats_under_its_seed_and_changes_across_seeds():
    first, second = make("train"), make("train")
    a, info_a = first.reset(seed=11)
    b, info_b = second.reset(seed=11)
    assert info_a["appearance"] == info_b["appearance"]
    assert np.array_equal(a["pixels"], b["pixels"])
    _, info_c = first.reset(seed=12)
    assert info_c["appearance"] != info_a["appearance"]


def test_the_room_leaves_the_task_and_the_physics_alone():
    """Same seed, same actions: the same states in all three rooms, other pixels."""
    envs = [make(), make("train"), make("heldout")]
    outs = [env.reset(seed=5) for env in envs]
    assert all(out[1]["task"] == outs[0][1]["task"] for out in outs)
    action = envs[0].action_space.sample()
    for _ in range(3):
        steps = [env.step(action) for env in envs]
        for obs, *_ in steps[1:]:
            assert np.array_equal(obs["agent_pos"], steps[0][0]["agent_pos"])
    base = envs[0].unwrapped
    for env in envs[1:]:
        assert np.array_equal(env.unwrapped.data.qpos, base.data.qpos)
        assert not np.array_equal(env.unwrapped._observation()["pixels"],
                                  base._observation()["pixels"])  # fmt: skip


def test_an_existing_renderer_shows_the_new_floor_after_a_reset():
    """The floor texture drawn at a reset reaches a renderer made at an earlier reset."""
    reused, fresh = make("heldout"), make("heldout")
    reused.reset(seed=1)
    obs, _ = reused.reset(seed=2)
    expected, _ = fresh.reset(seed=2)
    assert np.array_equal(obs["pixels"], expected["pixels"])


def test_floor_textures_are_two_coloured_patterns():
    rng = np.random.default_rng(0)
    for pattern in FLOOR_PATTERNS:
        drawn = {**TRAIN.draw(rng), "floor_pattern": pattern}
        texture = floor_texture(drawn, 64, 64)
        assert texture.shape == (64, 64, 3) and texture.dtype == np.uint8
        colours = 255 * np.asarray(drawn["floor_colours"])
        low, high = colours.min(axis=0) - 1, colours.max(axis=0) + 1
        assert np.all(texture >= low) and np.all(texture <= high)


def test_bad_appearances_are_refused_with_the_choices():
    with pytest.raises(ValueError, match=r"unknown appearance 'office'.*heldout"):
        make("office")
    with pytest.raises(ValueError, match="floor_patterns must be some of"):
        dataclasses.replace(TRAIN, floor_patterns=("carpet",))
    with pytest.raises(ValueError, match=r"light_factor must be \(low, high\) pairs"):
        dataclasses.replace(TRAIN, light_factor=((1.5, 1.0),))
    with pytest.raises(ValueError, match=r"camera_shift must be in \[0, 0.1\] m"):
        dataclasses.replace(TRAIN, camera_shift=0.5)
    assert sorted(APPEARANCES) == ["default", "heldout", "train"]
    assert isinstance(resolve(TRAIN), Appearance)


def test_evaluate_runs_in_a_heldout_room_and_says_so(tmp_path, capsys):
    from dpl_aug_env.cli import main

    out = tmp_path / "heldout.json"
    argv = ["evaluate", "--policy", "replay", "--episodes", "1", "--max-steps", "3",
            "--appearance", "heldout", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    import json

    result = json.loads(out.read_text())
    assert result["appearance"] == "heldout"
    assert result["provenance"]["command"].endswith("--json " + str(out))


def test_appearance_is_refused_on_an_env_without_rooms(capsys):
    from dpl_aug_env.cli import main

    argv = ["evaluate", "--episodes", "1", "--appearance", "train",
            "--env", "dpl_aug_env/GarmentPickPlace-v0"]  # fmt: skip
    assert main(argv) == 2
    assert "--appearance train needs an env with rooms" in capsys.readouterr().err


def test_the_attention_measurement_runs_in_the_room_asked_for(tmp_path):
    import json

    from dpl_aug_env.cli import main

    found = {}
    for room in ("default", "heldout"):
        out = tmp_path / f"{room}.json"
        argv = ["attention", "--episodes", "1", "--max-steps", "4", "--appearance", room,
                "--json", str(out)]  # fmt: skip
        assert main(argv) == 0
        found[room] = json.loads(out.read_text())
        assert found[room]["appearance"] == room
    # Same seed and physics, other pixels and camera: the distances to the targets differ.
    default, heldout = (found[r]["gripper"]["per_point_median_px"] for r in found)
    assert default != heldout


def test_a_frame_size_for_videos_keeps_v1s_physics():
    """``record_rollout`` asks for its frame size this way; v1's physics settings must stay."""
    from dataclasses import replace

    from dpl_aug_env.envs.garment_pick_place_v1 import V1_CONFIG

    env = gym.make(V1, obs_mode="state", appearance="train", render_size=(240, 320))
    try:
        assert env.unwrapped.config == replace(V1_CONFIG, render_size=(240, 320))
    finally:
        env.close()


def test_the_room_sheet_has_a_row_per_room_and_a_column_per_seed():
    from dpl_aug_env.video import room_sheet

    sheet = room_sheet([0, 1], ("default", "heldout"), size=32)
    assert sheet.shape == (64, 64, 3)
    assert not np.array_equal(sheet[:32, 32:], sheet[32:, 32:])  # seed 1 in two rooms


@pytest.mark.slow
@pytest.mark.parametrize("appearance", ["train", "heldout"])
def test_gymnasiums_checker_passes_in_every_room(appearance):
    from checkers import JOINT_TARGET_ACTIONS, check_env_strictly
    from gymnasium.utils.env_checker import check_env

    env = make(appearance)
    try:
        check_env_strictly(check_env, env.unwrapped, JOINT_TARGET_ACTIONS, skip_render_check=True)
    finally:
        env.close()


def test_the_rooms_command_writes_a_row_per_room(tmp_path):
    from PIL import Image

    from dpl_aug_env.cli import main

    out = tmp_path / "rooms.png"
    argv = ["rooms", str(out), "--episodes", "2", "--size", "32",
            "--appearances", "default", "heldout"]  # fmt: skip
    assert main(argv) == 0
    assert np.asarray(Image.open(out)).shape == (64, 64, 3)
