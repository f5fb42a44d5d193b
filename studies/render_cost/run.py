"""What the head camera's 64 x 64 frame costs, and what a cheaper tessellation would change.

Renders v1's head-camera frame of seed 3's reset state with MuJoCo's tessellation settings
(``vis.quality``: slices and stacks of round geoms, quads per box face) as v1 compiles them and
lowered, and reports per setting the time per frame (best of five runs of 200 frames, one
process, nothing else running) and how many pixel values change against v1's frame::

    python studies/render_cost/run.py --json studies/render_cost/results/render_cost.json
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._jsonio import write_json

SETTINGS = {
    "v1 (slices 28, stacks 16, quads 4)": None,
    "slices 12, stacks 8": (12, 8, None),
    "quads 1": (None, None, 1),
    "slices 8, stacks 4, quads 1": (8, 4, 1),
}


def frame_time(model: mujoco.MjModel, data: mujoco.MjData, option, frames: int) -> tuple:
    """Return (best ms per frame of five runs, the frame) for a renderer made now."""
    renderer = mujoco.Renderer(model, 64, 64)  # the tessellation is built with the context
    try:
        times = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(frames):
                renderer.update_scene(data, camera="head_camera", scene_option=option)
                pixels = renderer.render()
            times.append((time.perf_counter() - start) / frames * 1e3)
        return min(times), pixels
    finally:
        renderer.close()


def main() -> None:
    """Time each setting and write the table (and the JSON with ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()
    env = gym.make("dpl_aug_env/GarmentPickPlace-v1").unwrapped
    env.reset(seed=args.seed)
    quality = env.model.vis.quality
    v1 = (quality.numslices, quality.numstacks, quality.numquads)
    rows, reference = [], None
    for name, setting in SETTINGS.items():
        pairs = zip(setting or v1, v1, strict=True)
        values = tuple(s if s is not None else o for s, o in pairs)
        quality.numslices, quality.numstacks, quality.numquads = values
        ms, pixels = frame_time(env.model, env.data, env._camera_option, args.frames)
        reference = pixels if reference is None else reference
        changed = pixels.astype(int) - reference
        rows.append({"setting": name, "ms_per_frame": ms,
                     "max_pixel_change": int(abs(changed).max()),
                     "share_of_values_changed": float(np.mean(changed != 0))})  # fmt: skip
        print(
            f"| {name} | {ms:.2f} | {rows[-1]['max_pixel_change']} | "
            f"{100 * rows[-1]['share_of_values_changed']:.1f} % |"
        )
    quality.numslices, quality.numstacks, quality.numquads = v1
    if args.json:
        payload = {"seed": args.seed, "frames": args.frames, "rows": rows}
        write_json(args.json, payload, env_id="dpl_aug_env/GarmentPickPlace-v1")


if __name__ == "__main__":
    main()
