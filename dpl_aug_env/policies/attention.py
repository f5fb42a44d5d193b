"""Where a policy's attention points lie in its image against the garment and the gripper.

SARNN's spatial softmax gives k points per frame, (x, y) in [0, 1] of its feature map. This
module puts them on the policy's image in pixels (as :func:`~dpl_aug_env.policies.visualize.
draw_points` draws them), projects the garment's centroid and the gripper's pinch point into the
same image through the head camera's pose and field of view (privileged state), and measures,
frame by frame, how far the nearest point is from each. The garment counts until the first
grasp (afterwards it moves with the hand); the gripper and the basket floor's centre (where the
garment must go: it moves with every reset on v1) count on every frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from dpl_aug_env.rollout import EpisodeObserver, Transition

ATTENTION_RADIUS_PX = 4.0
"""A point this close to a target (in pixels of the policy's 64 x 64 image) is on it."""


def project_to_image(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: str,
    points: np.ndarray,
    image_size: tuple[int, int],
) -> np.ndarray:
    """Project world points into a camera's image.

    Parameters
    ----------
    model, data : MuJoCo model and data (``data`` after ``mj_forward`` or a step).
    camera : str
        Camera name.
    points : numpy.ndarray
        (n, 3) world positions [m].
    image_size : tuple of int
        (height, width) of the image [px].

    Returns
    -------
    numpy.ndarray
        (n, 2) positions (column, row) [px] from the image's top-left corner (a pixel's centre
        is at +0.5); points behind the camera give NaN.
    """
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam < 0:
        raise ValueError(f"no camera named {camera!r} in the model")
    height, width = image_size
    focal = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    rotation = data.cam_xmat[cam].reshape(3, 3)
    local = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - data.cam_xpos[cam]) @ rotation
    depth = -local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        column = 0.5 * width + focal * local[:, 0] / depth
        row = 0.5 * height - focal * local[:, 1] / depth
    pixels = np.column_stack([column, row])
    pixels[depth <= 0] = np.nan
    return pixels


def attention_pixels(
    points: np.ndarray,
    image_size: tuple[int, int],
    feature_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Put attention points (k, 2), (x, y) in [0, 1], on the image in pixels (column, row).

    With ``feature_size`` (the model's feature map, e.g. 58 x 58 for a 64 x 64 input) a point
    lands on the centre of the image pixel its feature cell is centred on, as
    :func:`~dpl_aug_env.policies.visualize.draw_points` draws it; without, the points span
    the image from the first pixel's centre to the last's.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    height, width = image_size
    if feature_size is None:
        return np.column_stack([pts[:, 0] * (width - 1) + 0.5, pts[:, 1] * (height - 1) + 0.5])
    fh, fw = feature_size
    column = (width - fw) / 2 + pts[:, 0] * (fw - 1) + 0.5
    row = (height - fh) / 2 + pts[:, 1] * (fh - 1) + 0.5
    return np.column_stack([column, row])


@dataclass
class AttentionRecord:
    """Distances of one episode's frames (n frames, k points) [px]."""

    to_garment: list[np.ndarray] = field(default_factory=list)
    to_gripper: list[np.ndarray] = field(default_factory=list)
    before_grasp: list[bool] = field(default_factory=list)
    to_basket: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``to_garment`` (n, k), ``to_gripper`` (n, k) and ``before_grasp`` (n,)."""
        if not self.to_garment:
            return np.empty((0, 0)), np.empty((0, 0)), np.zeros(0, dtype=bool)
        return (
            np.array(self.to_garment),
            np.array(self.to_gripper),
            np.array(self.before_grasp, dtype=bool),
        )

    def basket_distances(self) -> np.ndarray:
        """``to_basket`` (n, k)."""
        return np.array(self.to_basket) if self.to_basket else np.empty((0, 0))


class AttentionMeter(EpisodeObserver):
    """Pair each step's attention points with the targets in the frame the policy saw.

    Parameters
    ----------
    policy
        Anything with ``last_enc_points`` ((k, 2) in [0, 1], or None) refreshed by ``act``, and
        optionally ``config.feature_size`` (as :class:`~dpl_aug_env.policies.SARNNPolicy`).
    image_size : tuple of int
        (height, width) of the policy's image [px] (its points are measured in it).
    camera : str
        The env's camera that makes the policy's image.
    """

    def __init__(
        self, policy: Any, image_size: tuple[int, int] = (64, 64), camera: str = "head_camera"
    ) -> None:
        self.policy = policy
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.camera = camera
        config = getattr(policy, "config", None)
        self.feature_size = getattr(config, "feature_size", None)
        self.record = AttentionRecord()
        self._targets: np.ndarray | None = None
        self._grasped = False

    def _project_targets(self, env: gym.Env) -> np.ndarray:
        base = env.unwrapped
        garment = base.garment_vertices().mean(axis=0)
        pinch = base.data.site_xpos[base._pinch_site]
        world = np.vstack([garment, pinch, base.basket_centre])
        return project_to_image(base.model, base.data, self.camera, world, self.image_size)

    def on_reset(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        """Start an episode: the targets of the first frame."""
        self.record = AttentionRecord()
        self._grasped = bool(info.get("is_grasped", False))
        self._targets = self._project_targets(env)

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Measure the points the step's action came from against that frame's targets."""
        points = getattr(self.policy, "last_enc_points", None)
        if points is not None and self._targets is not None:
            pixels = attention_pixels(points, self.image_size, self.feature_size)
            garment, gripper, basket = self._targets
            self.record.to_garment.append(np.linalg.norm(pixels - garment, axis=1))
            self.record.to_gripper.append(np.linalg.norm(pixels - gripper, axis=1))
            self.record.to_basket.append(np.linalg.norm(pixels - basket, axis=1))
            self.record.before_grasp.append(not self._grasped)
        self._grasped = self._grasped or bool(transition.info.get("is_grasped", False))
        self._targets = self._project_targets(env)


def summarise_attention(
    records: Sequence[AttentionRecord], radius: float = ATTENTION_RADIUS_PX
) -> dict[str, Any]:
    """Pool episodes' distances into the fractions of frames with a point on each target.

    Returns
    -------
    dict
        JSON-ready: for ``garment`` (frames before the first grasp), ``gripper`` and ``basket``
        (all frames): ``frames``, ``fraction_with_a_point_within`` (some point within
        ``radius``), ``per_point_fraction_within`` and ``per_point_median_px`` (k each);
        ``radius_px``.
    """
    garment, gripper, basket, before = [], [], [], []
    for record in records:
        g, h, b = record.arrays()
        if len(b):
            garment.append(g)
            gripper.append(h)
            basket.append(record.basket_distances())
            before.append(b)
    summary: dict[str, Any] = {"radius_px": float(radius)}
    if not garment:
        for name in ("garment", "gripper", "basket"):
            summary[name] = {"frames": 0}
        return summary
    mask = np.concatenate(before)
    for name, distances in (
        ("garment", np.concatenate(garment)[mask]),
        ("gripper", np.concatenate(gripper)),
        ("basket", np.concatenate(basket)),
    ):
        entry: dict[str, Any] = {"frames": len(distances)}
        if len(distances):
            within = distances <= radius
            entry["fraction_with_a_point_within"] = float(within.any(axis=1).mean())
            entry["per_point_fraction_within"] = within.mean(axis=0).tolist()
            entry["per_point_median_px"] = np.nanmedian(distances, axis=0).tolist()
        summary[name] = entry
    return summary


def measure_attention(
    checkpoint: str | None = None,
    seeds: Sequence[int] = range(10),
    env_id: str | None = None,
    pixels: str = "live",
    max_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    radius: float = ATTENTION_RADIUS_PX,
) -> dict[str, Any]:
    """Run a SARNN checkpoint on ``seeds`` and measure where its attention points lie.

    Parameters
    ----------
    checkpoint : str, optional
        SARNN weights (default: the packaged checkpoint).
    seeds : sequence of int
        One episode per seed.
    env_id : str, optional
        Registered env id (default: the package's default env).
    pixels : {"live", "frozen", "shuffled"}
        What the policy sees (:func:`~dpl_aug_env.rollout.run_episode`); the targets are
        always projected from the live state.
    max_steps : int, optional
        Step limit per episode (default: the env's).
    env_kwargs : dict, optional
        Passed to ``gym.make``.
    radius : float
        Distance [px] within which a point is on its target.

    Returns
    -------
    dict
        :func:`summarise_attention`'s figures, ``per_episode`` (seed, success, frames, frames
        before the grasp, the two fractions), ``env_id``, ``checkpoint``, ``seeds``, ``pixels``.
    """
    from dpl_aug_env._registration import DEFAULT_ENV_ID
    from dpl_aug_env.policies.factory import default_checkpoint_for
    from dpl_aug_env.policies.identity import checkpoint_identity, resolve_checkpoint
    from dpl_aug_env.policies.policy import SARNNPolicy
    from dpl_aug_env.rollout import run_episode

    env_id = env_id or DEFAULT_ENV_ID
    path = resolve_checkpoint(checkpoint) or default_checkpoint_for(env_id)
    policy = SARNNPolicy(path)
    policy.checkpoint.check_env_id(env_id)
    env = gym.make(env_id, **{**(env_kwargs or {}), "obs_mode": "pixels"})
    image_size = tuple(env.observation_space["pixels"].shape[:2])
    meter = AttentionMeter(policy, image_size)
    records, episodes = [], []
    try:
        for seed in seeds:
            outcome = run_episode(
                env, policy, int(seed), observers=[meter], max_steps=max_steps, pixels=pixels
            )
            records.append(meter.record)
            one = summarise_attention([meter.record], radius)
            episodes.append(
                {
                    "seed": int(seed),
                    "success": bool(outcome.success),
                    "frames": one["gripper"]["frames"],
                    "frames_before_grasp": one["garment"]["frames"],
                    "garment_fraction": one["garment"].get("fraction_with_a_point_within"),
                    "gripper_fraction": one["gripper"].get("fraction_with_a_point_within"),
                    "basket_fraction": one["basket"].get("fraction_with_a_point_within"),
                }
            )
    finally:
        env.close()
    return {
        **summarise_attention(records, radius),
        "env_id": env_id,
        **checkpoint_identity(path),
        "seeds": [int(s) for s in seeds],
        "pixels": pixels,
        "per_episode": episodes,
    }


__all__ = [
    "ATTENTION_RADIUS_PX",
    "AttentionMeter",
    "AttentionRecord",
    "attention_pixels",
    "measure_attention",
    "project_to_image",
    "summarise_attention",
]
