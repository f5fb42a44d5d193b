"""Attention measurement: the camera projection, the points' pixels, the pairing with frames."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from dpl_aug_env.policies.attention import (
    AttentionMeter,
    attention_pixels,
    project_to_image,
    summarise_attention,
)
from dpl_aug_env.policies.factory import make_demonstrator
from dpl_aug_env.policies.visualize import draw_points
from dpl_aug_env.rollout import run_episode

V1 = "dpl_aug_env/GarmentPickPlace-v1"


@pytest.fixture(scope="module")
def v1():
    env = gym.make(V1, obs_mode="state")
    env.reset(seed=0)
    yield env
    env.close()


def test_the_projection_follows_the_camera_and_the_renderer(v1):
    base = v1.unwrapped
    model, data = base.model, base.data
    cam = model.camera("head_camera").id
    position, axes = data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3)
    half = np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    points = np.array(
        [
            position - 0.8 * axes[:, 2],  # on the optical axis
            position - 0.8 * axes[:, 2] + 0.8 * half * axes[:, 1],  # top edge of the view
            position + 0.5 * axes[:, 2],  # behind the camera
        ]
    )
    pixels = project_to_image(model, data, "head_camera", points, (64, 64))
    np.testing.assert_allclose(pixels[0], (32.0, 32.0), atol=1e-9)
    np.testing.assert_allclose(pixels[1], (32.0, 0.0), atol=1e-9)
    assert np.isnan(pixels[2]).all()
    # Against MuJoCo's renderer: the basket floor's centre on the centroid of its pixels.
    renderer = mujoco.Renderer(model, 64, 64)
    try:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera="head_camera", scene_option=base._camera_option)
        segmentation = renderer.render()
    finally:
        renderer.close()
    floor = model.geom("basket_floor").id
    rows, cols = np.nonzero(
        (segmentation[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & (segmentation[..., 0] == floor)
    )
    centre = project_to_image(model, data, "head_camera", data.geom_xpos[floor][None], (64, 64))
    assert np.linalg.norm(centre[0] - (cols.mean() + 0.5, rows.mean() + 0.5)) < 1.5
    with pytest.raises(ValueError, match="no camera named"):
        project_to_image(model, data, "nose_camera", points, (64, 64))


@pytest.mark.parametrize("feature_size", [None, (58, 58)])
def test_points_land_where_they_are_drawn(feature_size):
    points = np.array([[0.3, 0.7]])
    drawn = draw_points(np.zeros((64, 64, 3), np.uint8), points, radius=2,
                        model_image_size=(64, 64), feature_size=feature_size)  # fmt: skip
    rows, cols = np.nonzero(drawn.any(axis=2))
    expected = attention_pixels(points, (64, 64), feature_size)[0]
    np.testing.assert_allclose((cols.mean() + 0.5, rows.mean() + 0.5), expected, atol=0.5)


class _PointsOnTheHand:
    """The demonstrator, with attention points on the pinch point, in a corner, on the basket."""

    def __init__(self, env):
        self.env = env
        self.demonstrator = make_demonstrator(env, "clean", 0)
        self.last_enc_points = None

    def reset(self):
        self.demonstrator.reset()
        self.last_enc_points = None

    def act(self, obs):
        base = self.env.unwrapped
        world = np.vstack([base.data.site_xpos[base._pinch_site], base.basket_centre])
        pixels = project_to_image(base.model, base.data, "head_camera", world, (64, 64))
        hand, basket = (pixels - 0.5) / 63
        self.last_enc_points = np.array([hand, (0.0, 0.0), basket])
        return self.demonstrator.act(obs)


def test_the_meter_pairs_each_step_s_points_with_the_frame_they_came_from(v1):
    policy = _PointsOnTheHand(v1)
    meter = AttentionMeter(policy, (64, 64))
    run_episode(v1, policy, 2, observers=[meter], max_steps=130)
    to_garment, to_gripper, before = meter.record.arrays()
    assert to_gripper.shape == to_garment.shape == (130, 3) and np.isfinite(to_garment).all()
    # The hand moves between frames: paired with any other frame, the distance would not be 0.
    np.testing.assert_allclose(to_gripper[:, 0], 0.0, atol=1e-6)
    assert to_gripper[:, 1].min() > 4.0
    np.testing.assert_allclose(meter.record.basket_distances()[:, 2], 0.0, atol=1e-6)
    assert 0 < before.sum() < 130  # the garment counts until the first grasp
    summary = summarise_attention([meter.record])
    assert summary["gripper"]["fraction_with_a_point_within"] == 1.0
    assert summary["gripper"]["per_point_fraction_within"][:2] == [1.0, 0.0]
    assert summary["basket"]["per_point_fraction_within"][1:] == [0.0, 1.0]
    assert summary["basket"]["frames"] == 130
    assert summary["garment"]["frames"] == int(before.sum())
    assert summarise_attention([])["garment"] == {"frames": 0}


def test_the_attention_command_measures_the_packaged_v1_sarnn(tmp_path, capsys):
    import json

    from dpl_aug_env.cli import main
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    out = tmp_path / "attention.json"
    v1_checkpoint = str(CHECKPOINT_DIR / "sarnn_garment_v1_points240.pt")
    code = main(["attention", "--env", V1, "--checkpoint", v1_checkpoint, "--episodes", "2",
                 "--seed", "4", "--max-steps", "6", "--pixels", "frozen",
                 "--json", str(out)])  # fmt: skip
    assert code == 0
    result = json.loads(out.read_text())
    assert result["seeds"] == [4, 5] and result["pixels"] == "frozen"
    assert result["gripper"]["frames"] == 12 and len(result["per_episode"]) == 2
    assert len(result["gripper"]["per_point_median_px"]) == 5  # the packaged SARNN's k
    for target in ("garment", "gripper", "basket"):
        entry = result[target]
        # Counted again from the per-episode summaries, each over its own frames.
        frames = "frames_before_grasp" if target == "garment" else "frames"
        counted = sum(one[frames] * one[f"{target}_fraction"] for one in result["per_episode"])
        total = sum(one[frames] for one in result["per_episode"])
        assert entry["fraction_with_a_point_within"] == pytest.approx(counted / total)
        # Some point within the radius: at least as often as the best point, at most the sum.
        per_point = entry["per_point_fraction_within"]
        assert max(per_point) <= entry["fraction_with_a_point_within"] <= min(1.0, sum(per_point))
    # The packaged v1 SARNN's attention was trained on the targets: on these 12 frames, before
    # any grasp, three of its points lie on the garment and one on the hand, on every frame.
    assert result["garment"]["fraction_with_a_point_within"] == 1.0
    assert result["garment"]["per_point_fraction_within"].count(1.0) == 3
    assert result["gripper"]["fraction_with_a_point_within"] == 1.0
    assert "some point within 4 px" in capsys.readouterr().out
