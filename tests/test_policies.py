"""SARNN model, training, checkpoints and the policy wrapper (tiny models, synthetic data)."""

from __future__ import annotations

import itertools
import math
import os
import pickle
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from dpl_aug_env.policies import (
    SARNN,
    CheckpointError,
    Episode,
    JointNormalizer,
    SARNNConfig,
    SARNNPolicy,
    TrainConfig,
    count_parameters,
    load_checkpoint,
    save_checkpoint,
    train_sarnn,
)
from dpl_aug_env.policies.augment import ImageAugmentation, augment_images
from dpl_aug_env.policies.sarnn import PointHeatmap, SpatialSoftmax, flush_denormals
from dpl_aug_env.policies.train import (
    FOREGROUND_SCALE,
    _episode_losses,
    _prepare,
    config_around_encoder,
    foreground_weights,
    fresh_model_config,
    loss_plot_path,
    median_frame,
    point_loss_weight,
    split_episodes,
)
from dpl_aug_env.policies.visualize import attention_frame, draw_points

TINY = SARNNConfig(joint_dim=3, k_dim=3, rec_dim=8, image_size=(16, 16), channels=(4, 6))
FAST = TrainConfig(epochs=2, batch_size=2, threads=1, image_augmentation=None, val_fraction=0.25)


@pytest.fixture(autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def synthetic_episodes(n: int = 4, length: int = 12, size: int = 16, seed: int = 0):
    """Episodes where a bright square moves across the frame and 3 joints follow it."""
    rng = np.random.default_rng(seed)
    episodes = []
    for i in range(n):
        start = rng.uniform(0.1, 0.4)
        t = np.linspace(0, 1, length)
        pos = start + 0.4 * t
        images = np.full((length, size, size, 3), 40, dtype=np.uint8)
        for k, p in enumerate(pos):
            c = int(p * (size - 4))
            images[k, c : c + 4, c : c + 4] = (250, 200, 30)
        joints = np.stack([pos, np.sin(3 * t + i), 0.05 * t], axis=1).astype(np.float32)
        targets = joints[1:] + 0.01
        episodes.append(Episode(images, joints, targets, name=f"synthetic-{i}"))
    return episodes


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    torch.manual_seed(3)
    model = SARNN(TINY)
    normalizer = JointNormalizer.fit([ep.joints for ep in synthetic_episodes()])
    save_checkpoint(path, model, normalizer, {"note": "tiny"})
    return path


def obs_of(episode: Episode, t: int) -> dict[str, np.ndarray]:
    return {"pixels": episode.images[t], "agent_pos": episode.joints[t]}


# ---------------------------------------------------------------------------- model
def test_default_model_has_the_reference_size_and_shapes():
    model = SARNN()
    cfg = model.config
    assert (cfg.joint_dim, cfg.k_dim, cfg.rec_dim, cfg.image_size) == (9, 5, 50, (64, 64))
    # Two encoders 6533 each, LSTM (19 -> 50) 14200, heads 459 + 510, decoder 6531.
    assert count_parameters(model) == 34_766
    with torch.no_grad():
        y_image, y_joint, enc, dec, (h, c) = model(torch.rand(2, 3, 64, 64), torch.rand(2, 9))
    assert y_image.shape == (2, 3, 64, 64)
    assert y_joint.shape == (2, 9)
    assert enc.shape == dec.shape == (2, 5, 2)
    assert h.shape == c.shape == (2, 50)
    assert cfg.feature_size == (58, 58)


def test_spatial_softmax_points_lie_in_the_unit_square_and_find_the_peak():
    torch.manual_seed(0)
    softmax = SpatialSoftmax(10, 12, temperature=1e-4)
    points = softmax(100 * torch.randn(8, 5, 10, 12))
    assert torch.all((points >= 0) & (points <= 1))
    features = torch.zeros(1, 1, 10, 12)
    features[0, 0, 7, 3] = 1.0  # row 7, column 3
    x, y = softmax(features)[0, 0].tolist()
    assert x == pytest.approx(3 / 11) and y == pytest.approx(7 / 9)
    model = SARNN(TINY)
    enc = model.encode_points(torch.rand(4, 3, 16, 16))
    assert torch.all((enc >= 0) & (enc <= 1))


def test_the_spatial_softmax_gradient_holds_no_subnormal_numbers():
    tiny = torch.finfo(torch.float32).tiny
    gradient = torch.tensor([1e-3, -2e-39, 5e-40, -1e-20, 0.0])
    flushed = flush_denormals(gradient)
    assert torch.equal(flushed, torch.tensor([1e-3, 0.0, 0.0, -1e-20, 0.0]))
    # Features spread over a range: at temperature 1e-2 the far tail of the softmax is below
    # float32's normal range, and so would be its gradient.
    torch.manual_seed(0)
    features = (torch.randn(2, 5, 58, 58) * 0.3).requires_grad_()
    softmax = SpatialSoftmax(58, 58, temperature=1e-2)
    softmax(features).square().sum().backward()
    grad = features.grad
    assert not torch.any((grad != 0) & (grad.abs() < tiny))
    assert torch.count_nonzero(grad) > 0.2 * grad.numel()
    plain = features.detach().clone().requires_grad_()
    attention = torch.softmax(plain.reshape(2, 5, -1) * 100.0, dim=-1).reshape(2, 5, 58, 58)
    x = (attention.sum(dim=2) * torch.linspace(0, 1, 58)).sum(dim=-1)
    y = (attention.sum(dim=3) * torch.linspace(0, 1, 58)).sum(dim=-1)
    torch.stack((x, y), dim=-1).square().sum().backward()
    assert torch.any((plain.grad != 0) & (plain.grad.abs() < tiny))  # what the flush removes
    torch.testing.assert_close(grad, plain.grad, rtol=1e-5, atol=tiny)


def test_heatmap_peaks_at_the_point_with_value_one():
    heat = PointHeatmap(11, 11, size=0.1)(torch.tensor([[[0.3, 0.8]]]))
    assert heat.shape == (1, 1, 11, 11)
    row, col = divmod(int(heat.flatten().argmax()), 11)
    assert (row, col) == (8, 3)
    assert float(heat.max()) == pytest.approx(1.0)


def test_sequence_pass_equals_step_by_step_unrolling():
    torch.manual_seed(1)
    model = SARNN(TINY)
    images, joints = torch.rand(2, 5, 3, 16, 16), torch.rand(2, 5, 3)
    y_image, y_joint, enc, dec, state = model.forward_sequence(images, joints)
    step_state = None
    for t in range(5):
        yi, yj, e, d, step_state = model(images[:, t], joints[:, t], step_state)
        torch.testing.assert_close(yi, y_image[:, t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(yj, y_joint[:, t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(e, enc[:, t])
        torch.testing.assert_close(d, dec[:, t], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(step_state[0], state[0], rtol=1e-5, atol=1e-5)


def test_the_fused_recurrent_pass_has_the_cell_loop_s_values_and_gradients():
    torch.manual_seed(4)
    model = SARNN(TINY)
    keys = list(model.state_dict())
    points, joints = torch.rand(2, 7, 3, 2), torch.rand(2, 7, 3)
    torch.manual_seed(9)
    y_joint, dec_pts, (h, c) = model.recurrent_sequence(points, joints)
    drawn = torch.rand(3)
    torch.manual_seed(9)
    assert torch.equal(drawn, torch.rand(3))  # the pass did not move the global random stream
    (y_joint.square().sum() + dec_pts.sum()).backward()
    fused = {k: v.grad.clone() for k, v in model.named_parameters() if v.grad is not None}
    model.zero_grad()
    state, outs, pts = None, [], []
    for t in range(7):
        yj, dp, state = model.recurrent_step(points[:, t], joints[:, t], state)
        outs.append(yj)
        pts.append(dp)
    torch.testing.assert_close(torch.stack(outs, 1), y_joint, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(state[0], h, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(state[1], c, rtol=1e-5, atol=1e-6)
    (torch.stack(outs, 1).square().sum() + torch.stack(pts, 1).sum()).backward()
    for name, grad in fused.items():
        torch.testing.assert_close(grad, dict(model.named_parameters())[name].grad,
                                   rtol=1e-4, atol=1e-6)  # fmt: skip
    assert {n.split(".")[0] for n in fused} == {"rec", "joint_decoder", "point_decoder"}
    assert list(model.state_dict()) == keys


def test_sequence_pass_can_decode_a_subset_of_steps():
    torch.manual_seed(2)
    model = SARNN(TINY)
    images, joints = torch.rand(1, 6, 3, 16, 16), torch.rand(1, 6, 3)
    full = model.forward_sequence(images, joints)[0]
    steps = torch.tensor([1, 4])
    subset = model.forward_sequence(images, joints, decode_images=steps)[0]
    assert subset.shape == (1, 2, 3, 16, 16)
    torch.testing.assert_close(subset, full[:, steps], rtol=1e-5, atol=1e-6)
    assert model.forward_sequence(images, joints, decode_images=False)[0] is None


def test_image_decoder_is_the_reference_transposed_convolution():
    conv = SARNN(TINY).im_decoder[0]
    x = torch.rand(2, 3, 10, 10)
    transposed = F.conv_transpose2d(x, conv.weight.transpose(0, 1).flip(-1, -2), conv.bias)
    torch.testing.assert_close(conv(x), transposed, rtol=1e-5, atol=1e-5)


def test_config_validation():
    with pytest.raises(ValueError, match="kernel_size"):
        SARNNConfig(kernel_size=4)
    with pytest.raises(ValueError, match="too small"):
        SARNNConfig(image_size=(6, 6))
    with pytest.raises(ValueError, match="unknown SARNN config"):
        SARNNConfig.from_dict({"joint_dim": 9, "bogus": 1})
    assert SARNNConfig.from_dict(TINY.to_dict()) == TINY


# ---------------------------------------------------------------------------- data pieces
def test_normalizer_round_trip_and_constant_joints():
    joints = [np.array([[0.0, 1.0, 5.0], [2.0, 3.0, 5.0]])]
    norm = JointNormalizer.fit(joints, margin=0.0)
    np.testing.assert_allclose(norm.normalize(joints[0])[:, :2], [[0, 0], [1, 1]])
    assert norm.high[2] - norm.low[2] == pytest.approx(1e-3)  # no division by zero
    np.testing.assert_allclose(norm.denormalize(norm.normalize(joints[0])), joints[0], atol=1e-6)
    again = JointNormalizer.from_dict(norm.to_dict())
    np.testing.assert_array_equal(again.low, norm.low)
    np.testing.assert_array_equal(again.high, norm.high)
    with pytest.raises(ValueError, match="NaN"):
        JointNormalizer.fit([np.array([[np.nan, 0.0]])])


def test_episode_validation():
    images = np.zeros((5, 16, 16, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        Episode(images.astype(np.float32), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="T = 5"):
        Episode(images, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="targets"):
        Episode(images, np.zeros((5, 3)), targets=np.zeros((5, 3)))


def test_augmentation_is_reproducible_and_keeps_the_range():
    images = torch.rand(6, 3, 16, 16)
    a = augment_images(images, torch.Generator().manual_seed(5))
    b = augment_images(images, torch.Generator().manual_seed(5))
    c = augment_images(images, torch.Generator().manual_seed(6))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c)
    assert a.shape == images.shape
    assert float(a.min()) > -0.2 and float(a.max()) < 1.2  # clamped, then small noise
    assert not torch.equal(images, a)


def test_the_random_shift_moves_the_whole_sequence_by_one_offset_within_its_bound():
    from dataclasses import replace as with_

    images = torch.rand(4, 3, 16, 16)
    shift_only = with_(IDENTITY_AUGMENTATION, shift=3)
    seen = set()
    for seed in range(40):
        out = augment_images(images, torch.Generator().manual_seed(seed), shift_only)
        padded = F.pad(images, (3, 3, 3, 3), mode="replicate")
        crops = {(dy, dx): padded[..., dy : dy + 16, dx : dx + 16]
                 for dy in range(7) for dx in range(7)}  # fmt: skip
        offsets = [key for key, crop in crops.items() if torch.allclose(crop, out, atol=1e-6)]
        assert offsets, "the output is not one shifted crop of the padded sequence"
        seen.add(offsets[0])
    assert len(seen) > 10  # the offsets vary with the seed
    unshifted = augment_images(images, torch.Generator(), IDENTITY_AUGMENTATION)
    torch.testing.assert_close(unshifted, images, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match=r"shift must be an integer in \[0, 16\] px"):
        ImageAugmentation(shift=-1)


def test_point_loss_ramp_is_an_s_curve():
    weights = [point_loss_weight(e, 10, 0.1) for e in range(12)]
    assert weights[0] == 0.0
    assert weights[10] == weights[11] == 0.1
    assert all(b >= a for a, b in itertools.pairwise(weights))
    assert weights[5] == pytest.approx(0.05)
    assert point_loss_weight(0, 0, 0.1) == 0.1


def test_split_is_by_episode_and_seeded():
    eps = synthetic_episodes(5)
    train, val = split_episodes(eps, 0.2, seed=0)
    assert len(train) == 4 and len(val) == 1
    assert {e.name for e in train} | {e.name for e in val} == {e.name for e in eps}
    assert [e.name for e in split_episodes(eps, 0.2, seed=0)[1]] == [e.name for e in val]


# ---------------------------------------------------------------------------- training
def test_training_reduces_the_loss_on_a_tiny_dataset(tmp_path):
    eps = synthetic_episodes(4)
    config = TrainConfig(
        epochs=25, batch_size=2, lr=1e-2, lr_final=3e-3, threads=1, joint_noise=0.0,
        image_augmentation=None, val_fraction=0.0,
    )  # fmt: skip
    result = train_sarnn(eps, config, model_config=TINY, out=tmp_path / "m.pt", progress=False)
    losses = result.history["train_loss"]
    joint = result.history["train_joint"]
    assert losses[-1] < 0.5 * losses[0]
    assert joint[-1] < 0.5 * joint[0]
    assert loss_plot_path(tmp_path / "m.pt").is_file()
    ckpt = load_checkpoint(tmp_path / "m.pt")
    assert ckpt.metadata["targets"] == "targets"
    assert ckpt.metadata["best_epoch"] == result.best_epoch
    assert len(ckpt.metadata["history"]["train_loss"]) == 25


def test_training_with_a_subsampled_image_loss_reduces_the_loss():
    eps = synthetic_episodes(4)
    config = TrainConfig(
        epochs=20, batch_size=2, lr=1e-2, lr_final=3e-3, threads=1, joint_noise=0.0,
        image_augmentation=None, val_fraction=0.0, image_loss_fraction=0.3,
    )  # fmt: skip
    result = train_sarnn(eps, config, model_config=TINY, progress=False, plot=False)
    assert result.history["train_loss"][-1] < 0.5 * result.history["train_loss"][0]
    with pytest.raises(ValueError, match="image_loss_fraction"):
        TrainConfig(image_loss_fraction=0.0)


def test_bfloat16_convolutions_track_the_float32_pass_and_its_gradient():
    torch.manual_seed(0)
    model = SARNN(TINY)
    eps = synthetic_episodes(1, length=10)
    images = torch.from_numpy(eps[0].images).permute(0, 3, 1, 2)[None].float() / 255
    joints = torch.from_numpy(eps[0].joints)[None]
    results = {}
    for precision in ("float32", "bfloat16"):
        model.set_conv_precision(precision)
        model.zero_grad()
        y_image, y_joint, enc_pts, dec_pts, _ = model.forward_sequence(images, joints)
        assert {t.dtype for t in (y_image, y_joint, enc_pts, dec_pts)} == {torch.float32}
        (y_image.square().mean() + y_joint.square().mean() + dec_pts.sum()).backward()
        grad = torch.cat([p.grad.flatten() for p in model.parameters()])
        results[precision] = (y_image, enc_pts, grad)
    (img32, pts32, g32), (img16, pts16, g16) = results["float32"], results["bfloat16"]
    assert not torch.equal(img32, img16)
    assert (img32 - img16).abs().max() < 0.05 * img32.abs().max()
    assert (pts32 - pts16).abs().max() < 0.1
    assert F.cosine_similarity(g32, g16, dim=0) > 0.98
    assert all(p.dtype == torch.float32 for p in model.parameters())
    with pytest.raises(ValueError, match="float32"):
        model.set_conv_precision("float16")


def test_training_with_bfloat16_convolutions_reduces_the_loss_and_returns_float32():
    eps = synthetic_episodes(4)
    config = TrainConfig(
        epochs=20, batch_size=2, lr=1e-2, lr_final=3e-3, threads=1, joint_noise=0.0,
        image_augmentation=None, val_fraction=0.0, conv_precision="bfloat16",
    )  # fmt: skip
    from contextlib import nullcontext

    from dpl_aug_env.policies.sarnn import native_bfloat16

    emulated = pytest.warns(UserWarning, match="without native bf16 kernels")
    with nullcontext() if native_bfloat16() else emulated:
        result = train_sarnn(eps, config, model_config=TINY, progress=False, plot=False)
    assert result.history["train_loss"][-1] < 0.5 * result.history["train_loss"][0]
    assert result.model.conv_precision == "float32"
    with pytest.raises(ValueError, match="conv_precision"):
        TrainConfig(conv_precision="fp16")


def test_median_frame_is_the_static_scene_under_a_moving_object():
    scene = np.random.default_rng(0).integers(0, 200, (16, 16, 3), dtype=np.uint8)
    eps = []
    for i in range(3):
        images = np.repeat(scene[None], 5, axis=0)
        for t in range(5):  # a square never twice in the same place
            images[t, 3 * t : 3 * t + 3, 4 * i : 4 * i + 3] = 255
        eps.append(Episode(images, np.zeros((5, 2), np.float32), name=f"scene-{i}"))
    background = median_frame(eps)
    assert background.dtype == np.uint8 and background.shape == scene.shape
    assert np.array_equal(background, scene)
    assert np.array_equal(median_frame(eps, max_frames=5), background)
    with pytest.raises(ValueError, match="no frames"):
        median_frame([])


def test_a_fresh_model_config_is_sized_on_the_episodes():
    config = fresh_model_config(synthetic_episodes(1, size=16), heatmap_size=0.02, k_dim=3)
    assert (config.joint_dim, config.image_size) == (3, (16, 16))
    assert (config.heatmap_size, config.k_dim) == (0.02, 3)
    with pytest.raises(ValueError, match="no episodes"):
        fresh_model_config([])


def test_foreground_weights_rise_with_the_distance_from_the_background():
    background = torch.full((3, 2, 2), 0.5)
    frames = background.repeat(1, 1, 1, 1).clone()
    frames[0, 0, 0, 0] = 0.5 + FOREGROUND_SCALE / 2  # one channel halfway
    frames[0, :, 1, 1] = 0.5 - 3 * FOREGROUND_SCALE  # all channels far
    weights = foreground_weights(frames, background, 8.0)
    assert weights.shape == (1, 1, 2, 2)
    expected = torch.tensor([[[[5.0, 1.0], [1.0, 9.0]]]])
    torch.testing.assert_close(weights, expected)


def test_the_foreground_weight_changes_the_objective_not_the_reported_mse():
    eps = synthetic_episodes(1, length=10)
    data = _prepare(eps, JointNormalizer.fit([eps[0].joints]), True)[0]
    background = torch.from_numpy(median_frame(eps)).permute(2, 0, 1) / 255.0
    torch.manual_seed(0)
    model = SARNN(TINY)
    with torch.no_grad():
        plain = _episode_losses(model, data, 0.0, None, None)
        weighted = _episode_losses(model, data, 0.0, None, None, 1.0, background, 4.0)
    assert torch.equal(plain["image"], weighted["image"])
    assert torch.equal(plain["image_objective"], plain["image"])
    target = data.images[1:].float() / 255.0
    mask = (target - background).abs().amax(dim=1) >= FOREGROUND_SCALE
    assert 0 < mask.float().mean() < 0.5
    assert weighted["image_objective"] > plain["image"]
    assert weighted["image_objective"] < 5.0 * plain["image"]


def test_training_with_a_foreground_weight_reduces_the_loss():
    eps = synthetic_episodes(4)
    config = TrainConfig(
        epochs=20, batch_size=2, lr=1e-2, lr_final=3e-3, threads=1, joint_noise=0.0,
        image_augmentation=None, val_fraction=0.0, foreground_weight=10.0,
    )  # fmt: skip
    result = train_sarnn(eps, config, model_config=TINY, progress=False, plot=False)
    assert result.history["train_loss"][-1] < 0.5 * result.history["train_loss"][0]
    plain = train_sarnn(
        eps, replace(config, foreground_weight=0.0), model_config=TINY, progress=False,
        plot=False,
    )  # fmt: skip
    weights, plain_weights = result.model.state_dict(), plain.model.state_dict()
    assert not all(torch.equal(weights[k], plain_weights[k]) for k in weights)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="foreground_weight"):
            TrainConfig(foreground_weight=bad)


def test_training_is_bit_identical_under_a_seed():
    eps = synthetic_episodes(4)
    config = TrainConfig(epochs=2, batch_size=2, threads=1, val_fraction=0.25, seed=7)
    runs = [
        train_sarnn(eps, config, model_config=TINY, progress=False, plot=False) for _ in range(2)
    ]
    for key, value in runs[0].model.state_dict().items():
        assert torch.equal(value, runs[1].model.state_dict()[key]), key
    assert runs[0].history["train_loss"] == runs[1].history["train_loss"]
    other = train_sarnn(
        eps, TrainConfig(epochs=2, batch_size=2, threads=1, val_fraction=0.25, seed=8),
        model_config=TINY, progress=False, plot=False,
    )  # fmt: skip
    assert other.history["train_loss"] != runs[0].history["train_loss"]


def test_a_stopped_run_resumes_bit_identical_to_an_uninterrupted_one(tmp_path, monkeypatch):
    import dpl_aug_env.policies.train.trainer as train_module  # where the run looks it up
    from dpl_aug_env.policies.train import resume_state_path

    eps = synthetic_episodes(4)
    config = TrainConfig(epochs=4, batch_size=1, threads=1, val_fraction=0.25, seed=3)
    whole = train_sarnn(eps, config, model_config=TINY, out=tmp_path / "whole.pt",
                        progress=False, plot=False)  # fmt: skip
    assert not resume_state_path(tmp_path / "whole.pt").exists()  # removed when done
    calls = []
    monkeypatch.setattr(train_module, "_out_of_time", lambda *a: calls.append(1) or len(calls) == 2)
    out = tmp_path / "parts.pt"
    first = train_sarnn(eps, config, model_config=TINY, out=out, progress=False, plot=False)
    assert len(first.history["epoch"]) == 2 and resume_state_path(out).is_file()
    monkeypatch.setattr(train_module, "_out_of_time", lambda *a: False)
    with pytest.raises(ValueError, match=r"another run \(seed: 3 there, 4 now"):
        train_sarnn(eps, TrainConfig(**{**config.to_dict(), "seed": 4}), model_config=TINY,
                    out=out, progress=False, plot=False, resume=True)  # fmt: skip
    with pytest.raises(ValueError, match="other train episodes"):
        train_sarnn(eps[:3] + synthetic_episodes(1, seed=9), config, model_config=TINY, out=out,
                    val_episodes=[], progress=False, plot=False, resume=True)  # fmt: skip
    rest = train_sarnn(eps, config, model_config=TINY, out=out, progress=False, plot=False,
                       resume=True)  # fmt: skip
    assert rest.metadata["resumed_at_epoch"] == 2 and not resume_state_path(out).exists()
    with pytest.raises(ValueError, match="nothing to resume"):
        train_sarnn(eps, config, model_config=TINY, out=out, progress=False, plot=False,
                    resume=True)  # fmt: skip
    for key, value in whole.model.state_dict().items():
        assert torch.equal(value, rest.model.state_dict()[key]), key
    for key in ("train_loss", "val_loss", "lr", "point_weight"):
        assert rest.history[key] == whole.history[key], key
    assert (rest.best_epoch, rest.best_loss) == (whole.best_epoch, whole.best_loss)
    resume_state_path(out).write_bytes(b"not a state")
    with pytest.raises(ValueError, match="not a readable training state"):
        train_sarnn(eps, config, model_config=TINY, out=out, progress=False, plot=False,
                    resume=True)  # fmt: skip
    with pytest.raises(ValueError, match="needs out"):
        train_sarnn(eps, config, model_config=TINY, progress=False, plot=False, resume=True)


def test_fine_tuning_starts_from_the_init_checkpoint(tmp_path, tiny_checkpoint):
    eps = synthetic_episodes(3, seed=1)
    config = TrainConfig(epochs=1, batch_size=3, threads=1, val_fraction=0.0, lr=1e-12)
    result = train_sarnn(eps, config, init=tiny_checkpoint, progress=False, plot=False)
    init = load_checkpoint(tiny_checkpoint)
    assert result.model.config == init.model_config
    np.testing.assert_array_equal(result.normalizer.low, init.normalizer.low)
    for key, value in init.state_dict.items():  # a vanishing step leaves the weights in place
        torch.testing.assert_close(result.model.state_dict()[key], value, rtol=1e-6, atol=1e-6)
    assert result.metadata["point_ramp_epochs"] == 0
    with pytest.raises(ValueError, match="model_config cannot"):
        train_sarnn(eps, config, init=tiny_checkpoint, model_config=TINY, progress=False)


def test_a_frozen_attention_keeps_the_init_s_position_encoder_and_trains_the_rest(tiny_checkpoint):
    eps = synthetic_episodes(3, seed=2)
    config = TrainConfig(epochs=2, batch_size=1, threads=1, val_fraction=0.0, lr=1e-2,
                         freeze_attention=True, image_augmentation=None)  # fmt: skip
    result = train_sarnn(eps, config, init=tiny_checkpoint, progress=False, plot=False)
    init = load_checkpoint(tiny_checkpoint).state_dict
    trained = result.model.state_dict()
    for key, value in init.items():
        if key.startswith("pos_encoder."):
            assert torch.equal(trained[key], value), key
    moved = [k for k, v in init.items() if not k.startswith("pos_encoder.")
             and v.is_floating_point() and not torch.equal(trained[k], v)]  # fmt: skip
    assert any(k.startswith("rec.") for k in moved) and any(k.startswith("im_") for k in moved)
    assert result.metadata["train_config"]["freeze_attention"] is True
    with pytest.raises(ValueError, match="freeze_attention keeps a position encoder"):
        train_sarnn(eps, config, progress=False, plot=False)


IDENTITY_AUGMENTATION = ImageAugmentation(
    erase_p=0.0, brightness=(1.0, 1.0), contrast=(1.0, 1.0), hue=(0.0, 0.0),
    saturation=(1.0, 1.0), noise_std=0.0,
)  # fmt: skip


def test_points_computed_once_train_the_weights_that_points_encoded_every_pass_train(
    tiny_checkpoint,
):
    eps = synthetic_episodes(4, seed=5)
    base = dict(epochs=3, batch_size=2, threads=1, val_fraction=0.25, lr=1e-2,
                freeze_attention=True, image_weight=0.0, joint_noise=0.0)  # fmt: skip
    cached = train_sarnn(eps, TrainConfig(**base, image_augmentation=None),
                         init=tiny_checkpoint, progress=False, plot=False)  # fmt: skip
    # An augmentation that changes no pixel keeps the points encoded at every pass.
    encoded = train_sarnn(eps, TrainConfig(**base, image_augmentation=IDENTITY_AUGMENTATION),
                          init=tiny_checkpoint, progress=False, plot=False)  # fmt: skip
    assert cached.metadata["points_computed_once"] is True
    assert encoded.metadata["points_computed_once"] is False
    for key, value in encoded.model.state_dict().items():
        torch.testing.assert_close(cached.model.state_dict()[key], value, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(cached.history["val_joint"], encoded.history["val_joint"],
                               rtol=1e-5)  # fmt: skip


def test_a_zero_image_weight_leaves_the_image_branch_untrained_and_reports_no_image_loss(
    tiny_checkpoint,
):
    eps = synthetic_episodes(4, seed=6)
    config = TrainConfig(epochs=2, batch_size=2, threads=1, val_fraction=0.25, lr=1e-2,
                         image_weight=0.0, image_augmentation=None)  # fmt: skip
    result = train_sarnn(eps, config, init=tiny_checkpoint, progress=False, plot=False)
    init = load_checkpoint(tiny_checkpoint).state_dict
    trained = result.model.state_dict()
    for key, value in init.items():
        if key.startswith(("im_encoder.", "im_decoder.")):
            assert torch.equal(trained[key], value), key
    assert not torch.equal(trained["rec.weight_ih"], init["rec.weight_ih"])
    assert all(math.isnan(v) for v in result.history["val_image"] + result.history["train_image"])
    assert math.isfinite(result.best_loss) and all(
        math.isfinite(v) for v in result.history["val_loss"]
    )


def test_point_noise_changes_training_reproducibly_and_bad_weights_are_refused(tiny_checkpoint):
    eps = synthetic_episodes(3, seed=7)
    base = dict(epochs=2, batch_size=1, threads=1, val_fraction=0.0, lr=1e-2,
                freeze_attention=True, image_weight=0.0, image_augmentation=None)  # fmt: skip

    def weights(noise):
        result = train_sarnn(eps, TrainConfig(**base, point_noise=noise), init=tiny_checkpoint,
                             progress=False, plot=False)  # fmt: skip
        return result.model.state_dict()["rec.weight_ih"]

    noisy = weights(0.05)
    assert torch.equal(noisy, weights(0.05))
    assert not torch.equal(noisy, weights(0.0))
    for name, value in (("point_noise", -0.1), ("image_weight", math.nan), ("joint_weight", -1)):
        with pytest.raises(ValueError, match=f"{name} must be a finite number >= 0"):
            TrainConfig(**{name: value})


def test_an_attention_init_takes_only_the_position_encoder(tmp_path, tiny_checkpoint):
    eps = synthetic_episodes(3, seed=8)
    config = TrainConfig(epochs=1, batch_size=3, threads=1, val_fraction=0.0, lr=1e-2, seed=4,
                         freeze_attention=True, image_weight=0.0,
                         image_augmentation=None)  # fmt: skip
    result = train_sarnn(eps, config, attention_init=tiny_checkpoint, progress=False, plot=False)
    source = load_checkpoint(tiny_checkpoint)
    trained = result.model.state_dict()
    assert result.model.config == source.model_config
    torch.manual_seed(4)
    fresh = SARNN(source.model_config).state_dict()
    for key, value in source.state_dict.items():
        if key.startswith("pos_encoder."):
            assert torch.equal(trained[key], value), key
        elif key.startswith("im_") and value.is_floating_point():
            assert torch.equal(trained[key], fresh[key]), key  # untrained: as drawn
    assert not torch.equal(trained["rec.weight_ih"], source.state_dict["rec.weight_ih"])
    refit = JointNormalizer.fit([ep.joints for ep in eps] + [ep.targets for ep in eps],
                                margin=config.norm_margin)  # fmt: skip
    np.testing.assert_array_equal(result.normalizer.low, refit.low)
    assert result.metadata["attention_init"] == str(tiny_checkpoint)
    with pytest.raises(ValueError, match="cannot be combined with init"):
        train_sarnn(eps, config, init=tiny_checkpoint, attention_init=tiny_checkpoint,
                    progress=False)  # fmt: skip
    with pytest.raises(ValueError, match="differs from the attention checkpoint's in k_dim"):
        train_sarnn(eps, config, model_config=replace(TINY, k_dim=2),
                    attention_init=tiny_checkpoint, progress=False)  # fmt: skip


def test_a_larger_lstm_around_an_attention_init_keeps_its_encoder(tiny_checkpoint):
    eps = synthetic_episodes(3, seed=8)
    config = TrainConfig(epochs=1, batch_size=3, threads=1, val_fraction=0.0, lr=1e-2, seed=4,
                         freeze_attention=True, image_weight=0.0,
                         image_augmentation=None)  # fmt: skip
    source = load_checkpoint(tiny_checkpoint)
    wider = config_around_encoder(source.model_config, rec_dim=24)
    assert wider == replace(source.model_config, rec_dim=24)
    result = train_sarnn(eps, config, model_config=wider, attention_init=tiny_checkpoint,
                         progress=False, plot=False)  # fmt: skip
    trained = result.model.state_dict()
    assert trained["rec.weight_hh"].shape == (4 * 24, 24)
    assert trained["joint_decoder.weight"].shape == (TINY.joint_dim, 24)
    for key, value in source.state_dict.items():
        if key.startswith("pos_encoder."):
            assert torch.equal(trained[key], value), key
    for field_name, value in (("k_dim", 2), ("temperature", 0.5), ("channels", (4, 4))):
        with pytest.raises(ValueError, match=f"{field_name} shape the position encoder"):
            config_around_encoder(source.model_config, **{field_name: value})


def test_training_rejects_data_that_do_not_fit_the_model():
    eps = synthetic_episodes(2)
    with pytest.raises(ValueError, match="the model expects"):
        train_sarnn(eps, FAST, model_config=SARNNConfig(joint_dim=3), progress=False)
    with pytest.raises(ValueError, match="no training episodes"):
        train_sarnn([], FAST)


# ---------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = SARNN(TINY)
    norm = JointNormalizer(np.zeros(3), np.array([1.0, 2.0, 0.1]))
    path = save_checkpoint(tmp_path / "sub" / "c.pt", model, norm, {"a": [1, 2], "b": np.ones(2)})
    ckpt = load_checkpoint(path)
    assert ckpt.model_config == TINY
    np.testing.assert_array_equal(ckpt.normalizer.high, norm.high)
    assert ckpt.metadata == {"a": [1, 2], "b": [1.0, 1.0]}
    rebuilt = ckpt.build_model()
    x, j = torch.rand(1, 3, 16, 16), torch.rand(1, 3)
    with torch.no_grad():
        for a, b in zip(model(x, j)[:4], rebuilt(x, j)[:4], strict=True):
            assert torch.equal(a, b)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_bad_checkpoints_get_clear_errors(tmp_path, tiny_checkpoint):
    with pytest.raises(FileNotFoundError, match="no SARNN checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="not a readable SARNN checkpoint"):
        load_checkpoint(garbage)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(tiny_checkpoint.read_bytes()[:500])
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(truncated)
    bare = tmp_path / "bare.pt"
    torch.save(SARNN(TINY).state_dict(), bare)
    with pytest.raises(CheckpointError, match="bare state_dict"):
        load_checkpoint(bare)
    code = tmp_path / "code.pt"
    with open(code, "wb") as f:  # a pickle that would run code: weights_only refuses it
        pickle.dump(Episode, f)
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(code)
    payload = torch.load(tiny_checkpoint, weights_only=True)
    payload["model_config"]["rec_dim"] = 9  # weights no longer fit the config
    wrong = tmp_path / "wrong.pt"
    torch.save(payload, wrong)
    with pytest.raises(CheckpointError, match=r"wrong shapes: .*rec\.weight_hh"):
        load_checkpoint(wrong)
    payload = torch.load(tiny_checkpoint, weights_only=True)
    payload["state_dict"]["rec.bias_ih"][0] = float("nan")
    torch.save(payload, wrong)
    with pytest.raises(CheckpointError, match="NaN"):
        load_checkpoint(wrong)
    payload = torch.load(tiny_checkpoint, weights_only=True)
    payload["version"] = 99
    torch.save(payload, wrong)
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(wrong)
    with pytest.raises(CheckpointError, match="not a readable SARNN checkpoint"):
        SARNNPolicy(garbage)


# ---------------------------------------------------------------------------- policy
def test_act_is_the_model_step_and_skips_the_image_path(tiny_checkpoint):
    policy = SARNNPolicy(tiny_checkpoint, threads=None)
    ckpt = load_checkpoint(tiny_checkpoint)
    model = ckpt.build_model()
    low, scale = ckpt.normalizer.torch_scale()
    ep = synthetic_episodes(1)[0]
    policy.reset()
    state = None
    for t in range(4):
        action = policy.act(obs_of(ep, t))
        image = torch.from_numpy(ep.images[t]).permute(2, 0, 1)[None].float() / 255
        joints = (torch.from_numpy(ep.joints[t])[None] - low) / scale
        with torch.no_grad():
            _, y_joint, _, dec, state = model(image, joints, state)
        expected = (y_joint.clamp(0, 1) * scale + low)[0].numpy()
        np.testing.assert_allclose(action, expected, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(policy.last_dec_points, dec[0].numpy(), rtol=1e-5, atol=1e-6)
        assert action.dtype == np.float32 and action.shape == (3,)
    assert policy.last_image is None  # image decoder skipped
    assert np.all((policy.last_enc_points >= 0) & (policy.last_enc_points <= 1))


def test_reference_in_image_mode_equals_repeated_act_on_its_own_predictions(tiny_checkpoint):
    ep = synthetic_episodes(1)[0]
    options = {"joint_mix": 0.6, "image_mix": 0.5, "threads": None}
    ref_policy = SARNNPolicy(tiny_checkpoint, **options)
    act_policy = SARNNPolicy(tiny_checkpoint, **options)
    for policy in (ref_policy, act_policy):  # some history, so the carried state matters
        for t in range(3):
            policy.act(obs_of(ep, t))
    reference = ref_policy.reference(obs_of(ep, 3), 5, mode="image")
    obs = obs_of(ep, 3)
    for i in range(5):
        target = act_policy.act(obs)
        np.testing.assert_allclose(reference[i], target, rtol=1e-4, atol=1e-5)
        obs = {"pixels": act_policy.last_image, "agent_pos": target}


def test_reference_leaves_the_state_alone_unless_advanced(tiny_checkpoint):
    ep = synthetic_episodes(1)[0]
    a, b = SARNNPolicy(tiny_checkpoint), SARNNPolicy(tiny_checkpoint)
    a.act(obs_of(ep, 0))
    b.act(obs_of(ep, 0))
    for mode in ("points", "image"):
        ref = a.reference(obs_of(ep, 1), 4, mode=mode)
        assert ref.shape == (4, 3) and ref.dtype == np.float32
        assert np.all(np.isfinite(ref))
    advanced = a.reference(obs_of(ep, 1), 3, advance=True)
    step = b.act(obs_of(ep, 1))
    np.testing.assert_allclose(advanced[0], step, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(a.act(obs_of(ep, 2)), b.act(obs_of(ep, 2)), rtol=1e-6, atol=1e-7)


def test_points_reference_recurses_on_predicted_points(tiny_checkpoint):
    ep = synthetic_episodes(1)[0]
    policy = SARNNPolicy(tiny_checkpoint)
    ref = policy.reference(obs_of(ep, 0), 4, mode="points")
    model, norm = policy.model, policy.normalizer
    image = torch.from_numpy(ep.images[0]).permute(2, 0, 1)[None].float() / 255
    joints = torch.from_numpy(norm.normalize(ep.joints[0]))[None]
    with torch.no_grad():
        y, dec, state = model.recurrent_step(model.encode_points(image), joints, None)
        expected = [y.clamp(0, 1)]
        for _ in range(3):
            y, dec, state = model.recurrent_step(dec, expected[-1], state)
            expected.append(y.clamp(0, 1))
    expected_np = norm.denormalize(torch.cat(expected).numpy())
    np.testing.assert_allclose(ref, expected_np, rtol=1e-5, atol=1e-6)


def test_predict_is_sb3_style_and_matches_act(tiny_checkpoint):
    eps = synthetic_episodes(2)
    policy = SARNNPolicy(tiny_checkpoint, joint_mix=0.7)
    actor = SARNNPolicy(tiny_checkpoint, joint_mix=0.7)
    state = None
    for t in range(3):
        batch = {
            "pixels": np.stack([eps[0].images[t], eps[1].images[t]]),
            "agent_pos": np.stack([eps[0].joints[t], eps[1].joints[t]]),
        }
        actions, state = policy.predict(batch, state, episode_start=np.array([t == 0] * 2))
        assert actions.shape == (2, 3)
        np.testing.assert_allclose(actions[0], actor.act(obs_of(eps[0], t)), rtol=1e-5, atol=1e-6)
    single, _ = policy.predict(obs_of(eps[0], 0))
    actor.reset()
    np.testing.assert_allclose(single, actor.act(obs_of(eps[0], 0)), rtol=1e-5, atol=1e-6)
    restarted, _ = policy.predict(obs_of(eps[0], 0), state=tuple(s[:1] for s in state),
                                  episode_start=np.array([True]))  # fmt: skip
    np.testing.assert_allclose(restarted, single, rtol=1e-6, atol=1e-7)


def test_policy_rejects_bad_observations_and_options(tiny_checkpoint):
    policy = SARNNPolicy(tiny_checkpoint)
    good = obs_of(synthetic_episodes(1)[0], 0)
    with pytest.raises(ValueError, match=r"\(16, 16, 3\)"):
        policy.act({**good, "pixels": np.zeros((64, 64, 3), np.uint8)})
    with pytest.raises(ValueError, match="agent_pos must have 3"):
        policy.act({**good, "agent_pos": np.zeros(9)})
    with pytest.raises(ValueError, match="obs_mode"):
        policy.act({"agent_pos": good["agent_pos"]})
    with pytest.raises(ValueError, match="horizon"):
        policy.reference(good, 0)
    with pytest.raises(ValueError, match="joint_mix"):
        SARNNPolicy(tiny_checkpoint, joint_mix=1.5)


def test_attention_points_are_drawn_where_they_are():
    image = np.zeros((16, 16, 3), dtype=np.uint8)
    drawn = draw_points(image, np.array([[0.0, 1.0]]), radius=2)
    ys, xs = np.nonzero(drawn.any(axis=-1))
    assert xs.min() == 0 and ys.max() == 15  # x along columns, y along rows
    frame = attention_frame(image, np.array([[0.5, 0.5]]), np.array([[0.5, 0.5]]), scale=4,
                            feature_size=(10, 10))  # fmt: skip
    assert frame.shape == (64, 64, 3)
    ys, xs = np.nonzero(frame.any(axis=-1))
    assert abs(ys.mean() - 31.5) < 1.0 and abs(xs.mean() - 31.5) < 1.0


def test_joint_targets_outside_an_episodes_mask_teach_nothing():
    eps = synthetic_episodes(3, length=12)
    mask = np.arange(11) >= 5  # the first 5 steps are another policy's: not labels
    config = TrainConfig(epochs=3, batch_size=2, lr=1e-2, threads=1, image_augmentation=None,
                         val_fraction=0.0, seed=3)  # fmt: skip

    def with_targets(first_steps: str, masked: bool) -> list[Episode]:
        out = []
        for ep in eps:
            targets = ep.targets.copy()
            if first_steps == "reversed":  # the same values (and normalisation), other labels
                targets[:5] = targets[:5][::-1]
            out.append(Episode(ep.images, ep.joints, targets, ep.name, mask if masked else None))
        return out

    def weights(episodes: list[Episode]) -> dict[str, torch.Tensor]:
        return train_sarnn(
            episodes, config, model_config=TINY, progress=False, plot=False
        ).model.state_dict()

    masked = weights(with_targets("original", masked=True))
    masked_reversed = weights(with_targets("reversed", masked=True))
    assert all(torch.equal(masked[k], masked_reversed[k]) for k in masked)
    plain, plain_reversed = (
        weights(with_targets(t, masked=False)) for t in ("original", "reversed")
    )
    assert not all(torch.equal(plain[k], plain_reversed[k]) for k in plain)
    assert not all(torch.equal(masked[k], plain[k]) for k in plain)
    with pytest.raises(ValueError, match=r"joint_mask must be \(T - 1,\) = \(11,\) bool"):
        Episode(eps[0].images, eps[0].joints, eps[0].targets, "x", np.ones(12, dtype=bool))
    with pytest.raises(ValueError, match="joint_mask must be"):
        Episode(eps[0].images, eps[0].joints, eps[0].targets, "x", np.ones(11))


def test_bfloat16_training_warns_on_a_cpu_without_native_bf16(monkeypatch):
    import warnings

    from dpl_aug_env.policies.train import trainer as train_module  # where the run looks it up

    eps = synthetic_episodes(2, length=6)
    config = replace(FAST, epochs=1, val_fraction=0.0, conv_precision="bfloat16")
    monkeypatch.setattr(train_module, "native_bfloat16", lambda: False)
    with pytest.warns(UserWarning, match="without native bf16 kernels"):
        train_sarnn(eps, config, model_config=TINY, progress=False, plot=False)
    monkeypatch.setattr(train_module, "native_bfloat16", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        train_sarnn(eps, config, model_config=TINY, progress=False, plot=False)


def _onednn_has_native_bf16(flags: set[str], max_isa: str | None) -> bool:
    """Read off the CPU flags: oneDNN's bf16 kernels need AVX-512 (F, BW, VL, DQ) or better.

    ``ONEDNN_MAX_CPU_ISA`` below ``AVX512_CORE`` withholds them whatever the CPU has.
    """
    below = {"SSE41", "AVX", "AVX2", "AVX2_VNNI"}
    if max_isa is not None and max_isa.upper() in below:
        return False
    return {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= flags


@pytest.mark.parametrize("max_isa", ["AVX2", None])
def test_the_bf16_detector_agrees_with_the_cpu_flags(max_isa):
    import platform
    import subprocess
    import sys
    from pathlib import Path

    cpuinfo = Path("/proc/cpuinfo")
    if platform.machine() != "x86_64" or not cpuinfo.exists():
        pytest.skip("reads the x86 CPU flags from /proc/cpuinfo")
    line = next(x for x in cpuinfo.read_text().splitlines() if x.startswith("flags"))
    flags = set(line.split(":", 1)[1].split())
    env = {k: v for k, v in os.environ.items() if k != "ONEDNN_MAX_CPU_ISA"}
    if max_isa is not None:
        env["ONEDNN_MAX_CPU_ISA"] = max_isa
    code = "from dpl_aug_env.policies.sarnn import native_bfloat16; print(native_bfloat16())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(_onednn_has_native_bf16(flags, max_isa))
