"""Record a rollout as an mp4: the scene camera beside the head camera the policy sees.

Any policy of :func:`dpl_aug_env.evaluation.make_policy` at any speed and smoother: with
``speed != 1`` or a smoother the episode runs through
:class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`. For SARNN the head-camera panel carries the
attention points of each step (crosses: extracted from the frame; rings: predicted for the next).
One video frame per policy step, played at ``speed / 0.1 s`` frames per second: real time.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env.evaluation import ENV_ID, make_policy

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


def record_rollout(
    path: str | Path,
    policy: str = "expert",
    seed: int = 0,
    *,
    speed: float = 1.0,
    smoother: str | None = None,
    preview: int | None = None,
    checkpoint: str | None = None,
    fast: bool = False,
    max_steps: int | None = None,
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
    speed : float
        Speed multiplier (the wrapper's range).
    smoother : str, optional
        Smoother of the wrapper; default ``"linear"`` when ``speed != 1``, else the bare env.
    preview : int, optional
        Waypoints per step for the smoother; default 5 for ``mpc``, else 1.
    checkpoint : str, optional
        SARNN weights for ``policy="sarnn"`` (default: the packaged checkpoint).
    fast : bool
        Smaller frames (240 x 320 scene view), for quick checks.
    max_steps : int, optional
        Policy steps at most (default: the env's time limit).

    Returns
    -------
    dict
        ``success``, ``task_time_s`` [s] (of the first success; NaN without), ``steps``,
        ``seed``, ``policy``, ``speed``, ``smoother``, ``preview``, ``frames``, ``fps``,
        ``video`` (the path written).
    """
    import imageio.v2 as imageio

    from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceConfig
    from dpl_aug_env.wrappers import SpeedSmoothingWrapper

    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"the video must be an .mp4 file, got {path.name!r}")
    if smoother is None and speed != 1.0:
        smoother = "linear"
    if preview is None:
        preview = 5 if smoother == "mpc" else 1
    size = (240, 320) if fast else (480, 640)
    config = GarmentPickPlaceConfig(render_size=size)
    env = gym.make(ENV_ID, render_mode="rgb_array", obs_mode="pixels", config=config)
    scenes: list[np.ndarray] = []  # the scene after reset and after each step
    heads: list[np.ndarray] = []  # the head camera each step saw, with the step's points
    success, task_time, steps = False, float("nan"), 0
    try:
        runner: gym.Env = env
        if smoother is not None:
            runner = SpeedSmoothingWrapper(env, speed=speed, smoother=smoother, preview=preview)
        agent = make_policy(policy, env, seed=seed, checkpoint=checkpoint)
        obs, _ = runner.reset(seed=seed)
        if "seed" in inspect.signature(agent.reset).parameters:
            agent.reset(seed=seed)
        else:
            agent.reset()
        factor = max(1, size[0] // obs["pixels"].shape[0])
        scenes.append(runner.render())
        limit = max_steps or (env.spec.max_episode_steps if env.spec else None) or 400
        while steps < limit:
            steps += 1
            if preview > 1:
                action = agent.reference(obs, preview, advance=True)
            else:
                action = agent.act(obs)
            heads.append(_head_panel(obs["pixels"], agent, factor))
            obs, _, terminated, truncated, info = runner.step(action)
            scenes.append(runner.render())
            if info["is_success"] and not success:
                success, task_time = True, float(info["task_time"])
            if terminated or truncated:
                break
        heads.append(_head_panel(obs["pixels"], None, factor))  # no step has seen the last one
    finally:
        env.close()
    frames = [side_by_side(scene, head) for scene, head in zip(scenes, heads, strict=True)]
    frames += [frames[-1]] * HOLD_FRAMES
    fps = speed / config.policy_period
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    imageio.mimsave(tmp, frames, fps=fps, macro_block_size=1)
    tmp.replace(path)
    return {
        "success": success,
        "task_time_s": task_time,
        "steps": steps,
        "seed": seed,
        "policy": policy,
        "speed": speed,
        "smoother": smoother,
        "preview": preview,
        "frames": len(frames),
        "fps": fps,
        "video": str(path),
    }
