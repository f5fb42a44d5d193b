"""Record a rollout as an mp4: the scene camera beside the (upscaled) head camera."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env.evaluation import ENV_ID, make_policy, run_episode


def _side_by_side(scene: np.ndarray, head: np.ndarray) -> np.ndarray:
    """Put the head-camera image, scaled by an integer factor to the scene's height, beside it."""
    factor = max(1, scene.shape[0] // head.shape[0])
    big = np.repeat(np.repeat(head, factor, axis=0), factor, axis=1)
    canvas = np.zeros((scene.shape[0], scene.shape[1] + big.shape[1], 3), dtype=np.uint8)
    canvas[:, : scene.shape[1]] = scene
    canvas[: big.shape[0], scene.shape[1] :] = big[: scene.shape[0]]
    return canvas


def record_rollout(
    path: str | Path,
    policy: str = "expert",
    seed: int = 0,
    fast: bool = False,
) -> dict[str, Any]:
    """Run one episode and write it as an mp4 at the policy rate (10 fps, real time).

    Parameters
    ----------
    path : str or pathlib.Path
        Output file (``.mp4``); parent folders are created.
    policy : str
        A name :func:`dpl_aug_env.evaluation.make_policy` knows.
    seed : int
        Seed of the episode.
    fast : bool
        Smaller frames (240 x 320 scene view), for quick checks.

    Returns
    -------
    dict
        ``success``, ``task_time_s``, ``steps``, ``seed``, ``video`` (the path written).
    """
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceConfig

    size = (240, 320) if fast else (480, 640)
    env = gym.make(ENV_ID, render_mode="rgb_array", config=GarmentPickPlaceConfig(render_size=size))
    frames: list[np.ndarray] = []

    def capture(env_: gym.Env, obs: dict, info: dict) -> None:
        frames.append(_side_by_side(env_.render(), obs["pixels"]))

    try:
        agent = make_policy(policy, env, seed=seed)
        result = run_episode(env, agent, seed, on_step=capture)
    finally:
        env.close()
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    imageio.mimsave(tmp, frames, fps=round(1 / 0.1), macro_block_size=1)
    tmp.replace(path)
    return {
        "success": result.success,
        "task_time_s": result.task_time_s,
        "steps": result.steps,
        "seed": seed,
        "video": str(path),
    }
