"""Record a rollout as an mp4: the scene camera beside the head camera the policy sees.

Any policy of :func:`dpl_aug_env.evaluation.make_policy` at any speed and smoother: with
``speed != 1`` or a smoother the episode runs through
:class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`. For SARNN the head-camera panel carries the
attention points of each step (crosses: extracted from the frame; rings: predicted for the next).
One video frame per policy step, played at ``speed / 0.1 s`` frames per second: real time.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.evaluation import round_time
from dpl_aug_env.playback import Playback
from dpl_aug_env.policies.factory import NamedPolicy, default_checkpoint_for, make_policy
from dpl_aug_env.policies.identity import resolve_checkpoint
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode

HOLD_FRAMES = 10
"""Frames the last picture is held at the end of the video (1 s at 1x)."""


def side_by_side(scene: np.ndarray, head: np.ndarray) -> np.ndarray:
    """Put ``head`` beside ``scene`` (top-aligned, black below if it is shorter).

    Parameters
    ----------
    scene : numpy.ndarray
        (H, W, 3) uint8.
    head : numpy.ndarray
        (h, w, 3) uint8 with h <= H.
    """
    canvas = np.zeros((scene.shape[0], scene.shape[1] + head.shape[1], 3), dtype=np.uint8)
    canvas[:, : scene.shape[1]] = scene
    canvas[: head.shape[0], scene.shape[1] :] = head[: scene.shape[0]]
    return canvas


def _head_panel(pixels: np.ndarray, policy: Any, factor: int) -> np.ndarray:
    from dpl_aug_env.policies.visualize import attention_frame, upscale

    enc = getattr(policy, "last_enc_points", None)
    if enc is None:
        return upscale(pixels, factor)
    config = getattr(policy, "config", None)
    return attention_frame(
        pixels,
        enc,
        getattr(policy, "last_dec_points", None),
        scale=factor,
        feature_size=getattr(config, "feature_size", None),
    )


def label_frame(
    frame: np.ndarray,
    text: str,
    scene_width: int,
    head_height: int,
    legend: bool = False,
    line: int = 0,
) -> None:
    """Write ``text`` on the scene view (top left) and, if ``legend``, the point legend.

    Parameters
    ----------
    frame : numpy.ndarray
        (H, W, 3) uint8 from :func:`side_by_side`, changed in place.
    text : str
        One line (policy, speed, smoother, time).
    scene_width : int
        Width of the scene view [px]; the head panel starts there.
    head_height : int
        Height of the head panel [px]; the legend goes below it.
    legend : bool
        Explain the attention markers (crosses: extracted; rings: predicted).
    line : int
        Line of the text (0: top).
    """
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    y = 4 + 14 * line
    box = draw.textbbox((6, y), text)
    draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(0, 0, 0))
    draw.text((6, y), text, fill=(255, 255, 255))
    if legend and frame.shape[0] - head_height >= 14:
        draw.text(
            (scene_width + 4, head_height + 2),
            "x extracted point, o predicted",
            fill=(230, 230, 230),
        )
    frame[:] = np.asarray(image)


class _Recorder(EpisodeObserver):
    """Keeps the scene after the reset and after each step, and the head camera each step saw."""

    def __init__(self, policy: Any, height: int) -> None:
        self.policy = policy
        self.height = height
        self.factor = 1
        self.scenes: list[np.ndarray] = []
        self.heads: list[np.ndarray] = []
        self.last_pixels: np.ndarray | None = None

    def on_reset(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        self.factor = max(1, self.height // obs["pixels"].shape[0])
        self.scenes.append(env.render())
        self.last_pixels = obs["pixels"]

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        self.heads.append(_head_panel(transition.obs["pixels"], self.policy, self.factor))
        self.scenes.append(env.render())
        self.last_pixels = transition.next_obs["pixels"]

    def finish(self) -> None:
        """Add the last frame's head panel (no step has seen it, so no points)."""
        self.heads.append(_head_panel(self.last_pixels, None, self.factor))


def record_rollout(
    path: str | Path,
    policy: str = "expert",
    seed: int = 0,
    *,
    playback: Playback | None = None,
    checkpoint: str | None = None,
    fast: bool = False,
    max_steps: int | None = None,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one episode and write it as an mp4 in real time.

    Parameters
    ----------
    path : str or pathlib.Path
        Output file (``.mp4``); parent folders are created; written atomically.
    policy : str
        A name :func:`dpl_aug_env.evaluation.make_policy` knows.
    seed : int
        Seed of the episode.
    playback : Playback, optional
        Speed, smoother, preview and smoother options of the wrapper
        (:meth:`Playback.resolve <dpl_aug_env.playback.Playback.resolve>`); None: the bare env
        at 1x.
    checkpoint : str, optional
        SARNN weights for ``policy="sarnn"`` (default: the packaged checkpoint).
    fast : bool
        Smaller frames (240 x 320 scene view), for quick checks.
    max_steps : int, optional
        Policy steps at most (default: the env's time limit).
    env_id : str
        Registered env id.
    env_kwargs : dict, optional
        Passed to ``gym.make`` (for example ``{"appearance": "heldout"}``).

    Returns
    -------
    dict
        ``success``, ``task_time_s`` [s] (of the first success; NaN without), ``steps``,
        ``seed``, ``policy``, ``speed``, ``smoother``, ``preview``, ``smoother_options``,
        ``frames``, ``fps``, ``video`` (the path written).
    """
    import imageio.v2 as imageio

    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"the video must be an .mp4 file, got {path.name!r}")
    checkpoint = NamedPolicy(policy, resolve_checkpoint(checkpoint)).validate(env_id).checkpoint
    smoothing = playback
    speed = 1.0 if smoothing is None else smoothing.speed
    smoother = None if smoothing is None else smoothing.smoother
    preview = 1 if smoothing is None else smoothing.preview
    size = (240, 320) if fast else (480, 640)
    kwargs = {**(env_kwargs or {}), "render_mode": "rgb_array", "obs_mode": "pixels"}
    env = gym.make(env_id, **kwargs, render_size=size)  # the env's own physics settings
    policy_period = env.unwrapped.config.policy_period
    try:
        runner = env if smoothing is None else smoothing.wrap(env)
        agent = make_policy(policy, env, seed=seed, checkpoint=checkpoint)
        recorder = _Recorder(agent, size[0])
        outcome = run_episode(
            runner, agent, seed, preview=preview, max_steps=max_steps, observers=[recorder]
        )
        recorder.finish()
    finally:
        env.close()
    scenes, heads = recorder.scenes, recorder.heads
    success, task_time, steps = outcome.success, outcome.task_time_s, outcome.steps
    frames = [side_by_side(scene, head) for scene, head in zip(scenes, heads, strict=True)]
    what = f"{policy} | {speed:g}x | {smoother or 'env (linear)'}"
    period = policy_period / speed
    has_points = getattr(agent, "last_enc_points", None) is not None
    for i, frame in enumerate(frames):
        label_frame(frame, f"{what} | t = {i * period:.1f} s", scene_width=scenes[0].shape[1],
                    head_height=heads[0].shape[0], legend=has_points)  # fmt: skip
    last = frames[-1].copy()
    label_frame(last, "success" if success else "failure", scene_width=scenes[0].shape[1],
                head_height=heads[0].shape[0], legend=False, line=1)  # fmt: skip
    frames += [last] * HOLD_FRAMES
    fps = speed / policy_period
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    imageio.mimsave(tmp, frames, fps=fps, macro_block_size=1)
    tmp.replace(path)
    return {
        "success": success,
        "task_time_s": round_time(task_time),
        "steps": steps,
        "seed": seed,
        "policy": policy,
        "speed": speed,
        "smoother": smoother,
        "preview": preview,
        "smoother_options": {} if smoothing is None else dict(smoothing.options),
        "frames": len(frames),
        "fps": fps,
        "video": str(path),
    }


class _AttentionFrames(EpisodeObserver):
    """Draws the points each step extracted and predicted on the frame the step saw."""

    def __init__(self, policy: Any) -> None:
        from dpl_aug_env.policies.visualize import attention_frame

        self.policy = policy
        self.draw = attention_frame
        self.frames: list[np.ndarray] = []

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        self.frames.append(
            self.draw(
                transition.obs["pixels"],
                self.policy.last_enc_points,
                self.policy.last_dec_points,
                feature_size=self.policy.config.feature_size,
            )
        )


def record_attention(
    path: str | Path,
    checkpoint: str | None = None,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    env_id: str = DEFAULT_ENV_ID,
) -> dict[str, Any]:
    """Run the SARNN policy for one episode and write its attention frames.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.mp4`` (10 fps) or ``.png`` (a contact sheet of every 5th frame).
    checkpoint : str, optional
        Checkpoint (default: the packaged one).
    seed : int
        Seed of the episode.
    env_kwargs : dict, optional
        Passed to ``gym.make``.
    env_id : str
        Registered env id.

    Returns
    -------
    dict
        ``success``, ``steps``, ``seed``, ``out``, ``checkpoint``.
    """
    from dpl_aug_env.policies.policy import SARNNPolicy
    from dpl_aug_env.policies.visualize import write_frames

    policy = SARNNPolicy(resolve_checkpoint(checkpoint) or default_checkpoint_for(env_id))
    policy.checkpoint.check_env_id(env_id)
    frames = _AttentionFrames(policy)
    env = gym.make(env_id, **{"obs_mode": "pixels", **(env_kwargs or {})})
    try:
        outcome = run_episode(env, policy, seed, observers=[frames])
    finally:
        env.close()
    out = write_frames(path, frames.frames)
    return {
        "success": outcome.success,
        "steps": outcome.steps,
        "seed": seed,
        "out": str(out),
        "checkpoint": str(policy.checkpoint.path),
    }


def room_sheet(
    seeds: Sequence[int],
    appearances: Sequence[str] = ("default", "train", "heldout"),
    size: int = 128,
    env_id: str = DEFAULT_ENV_ID,
) -> np.ndarray:
    """Return the head camera's first frame per seed (columns) and appearance (rows).

    Parameters
    ----------
    seeds : sequence of int
        Reset seeds, one column each.
    appearances : sequence of str
        Rooms (:data:`dpl_aug_env.envs.appearance.APPEARANCES`), one row each.
    size : int
        Side of each frame [px] (the policy sees 64).
    env_id : str
        An env with an appearance option.

    Returns
    -------
    numpy.ndarray
        uint8 of shape ``(len(appearances) * size, len(seeds) * size, 3)``.
    """
    rows = []
    for name in appearances:
        kwargs = {} if name == "default" else {"appearance": name}
        env = gym.make(env_id, obs_mode="pixels", image_size=(size, size), **kwargs)
        try:
            rows.append(np.concatenate([env.reset(seed=s)[0]["pixels"] for s in seeds], axis=1))
        finally:
            env.close()
    return np.concatenate(rows, axis=0)
