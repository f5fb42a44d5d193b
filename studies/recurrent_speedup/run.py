"""SARNN's recurrent pass and training step: fused against looped, points once against per pass.

Two ratios, each timed in one process on the same weights and the same synthetic episode (a
v1-sized 64 x 64 episode, 330 frames by default), in alternating rounds:

1. the teacher-forced LSTM pass, forward and backward: :meth:`SARNN.recurrent_sequence` (the
   cell's weights in torch's fused LSTM kernel) against a Python loop over the cell;
2. one training step of a frozen-encoder SARNN (the loss, its backward, Adam): with the points
   computed once and no image loss (``image_weight=0``, the episode's ``points`` filled) against
   the step that encodes the augmented frames and decodes a quarter of them
   (``image_loss_fraction=0.25``, float32 convolutions).

Usage::

    python studies/recurrent_speedup/run.py --frames 330 --repeats 5 --threads 2 --json PATH
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from dpl_aug_env.policies.augment import ImageAugmentation
from dpl_aug_env.policies.sarnn import SARNN
from dpl_aug_env.policies.train import _cache_points, _episode_losses, _Prepared


def _looped(model: SARNN, points: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
    state, outputs = None, []
    for t in range(points.shape[1]):
        y_joint, _, state = model.recurrent_step(points[:, t], joints[:, t], state)
        outputs.append(y_joint)
    return torch.stack(outputs, dim=1)


def _fused(model: SARNN, points: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
    return model.recurrent_sequence(points, joints)[0]


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return 1e3 * float(np.median(times))


def main() -> None:
    """Time the four variants and print (and write) the two ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=330, help="frames of the episode")
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds per variant")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = SARNN(temperature=1e-2)
    model.pos_encoder.requires_grad_(False)
    generator = torch.Generator().manual_seed(1)
    t = args.frames
    images = torch.randint(0, 256, (t, 3, 64, 64), dtype=torch.uint8, generator=generator)
    joints = torch.rand(t, 9, generator=generator)
    episode = _Prepared(images, joints, torch.rand(t - 1, 9, generator=generator))
    cached = _Prepared(images, joints, episode.targets)
    _cache_points(model, [cached])
    points = cached.points[None].clone()
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-12)

    def recurrent(fn):
        def run() -> None:
            model.zero_grad(set_to_none=True)
            fn(model, points, joints[None]).square().sum().backward()

        return run

    def step(ep: _Prepared, decode: bool):
        augmentation = ImageAugmentation() if decode else None

        def run() -> None:
            optimizer.zero_grad(set_to_none=True)
            losses = _episode_losses(model, ep, 0.1, augmentation, generator, 0.25,
                                     decode_images=decode)  # fmt: skip
            total = losses["joint"] + 0.1 * losses["point"]
            if decode:
                total = total + 0.1 * losses["image"]
            total.backward()
            optimizer.step()

        return run

    variants = {
        "recurrent_looped": recurrent(_looped),
        "recurrent_fused": recurrent(_fused),
        "step_image_branch": step(episode, True),
        "step_points_once": step(cached, False),
    }
    for run in variants.values():
        run()  # warm-up
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, run in variants.items():
            times[name].append(_median_ms(run, 1))
    ms = {name: float(np.median(v)) for name, v in times.items()}
    result = {
        "frames": t,
        "repeats": args.repeats,
        "threads": args.threads,
        "loadavg": os.getloadavg()[0],
        "torch": torch.__version__,
        "ms": ms,
        "fused_speedup": ms["recurrent_looped"] / ms["recurrent_fused"],
        "points_once_speedup": ms["step_image_branch"] / ms["step_points_once"],
    }
    print(
        f"recurrent pass, {t} steps, forward + backward: looped {ms['recurrent_looped']:.1f} ms, "
        f"fused {ms['recurrent_fused']:.1f} ms ({result['fused_speedup']:.1f}x)\n"
        f"training step: image branch {ms['step_image_branch']:.0f} ms, points once "
        f"{ms['step_points_once']:.1f} ms ({result['points_once_speedup']:.0f}x)"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
