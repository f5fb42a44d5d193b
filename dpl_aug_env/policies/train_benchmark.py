"""Benchmark of one SARNN training step per convolution precision, in one run.

A training step here is :func:`~dpl_aug_env.policies.train.train_sarnn`'s unit of work: the
whole-episode forward pass (augmentation, both encoders, the LSTM, the decoder on a random
``image_loss_fraction`` of the steps), the backward pass and an Adam update, on one synthetic
episode of the default 64 x 64 model. Each precision gets its own copy of the same weights;
rounds alternate between precisions so that load from other processes falls on all of them,
and ratios are of medians measured in this one run.
"""

from __future__ import annotations

import copy
import os
import statistics
import time
from typing import Any

import torch

from dpl_aug_env.policies.augment import ImageAugmentation
from dpl_aug_env.policies.sarnn import CONV_PRECISIONS, SARNN, SARNNConfig, native_bfloat16
from dpl_aug_env.policies.train import _episode_losses, _Prepared, torch_threads


def _synthetic_episode(config: SARNNConfig, frames: int) -> _Prepared:
    """Return an episode of ``frames`` random images and joints (under the torch seed)."""
    height, width = config.image_size
    return _Prepared(
        images=torch.randint(0, 256, (frames, 3, height, width), dtype=torch.uint8),
        joints=torch.rand(frames, config.joint_dim),
        targets=torch.rand(frames - 1, config.joint_dim),
    )


def _timed_step(
    model: SARNN,
    optimizer: torch.optim.Optimizer,
    generator: torch.Generator,
    episode: _Prepared,
    augmentation: ImageAugmentation,
    image_loss_fraction: float,
) -> float:
    """Return the wall time [s] of one training step on ``episode``."""
    tic = time.perf_counter()
    optimizer.zero_grad(set_to_none=True)
    losses = _episode_losses(model, episode, 0.1, augmentation, generator, image_loss_fraction)
    (losses["image"] + losses["joint"] + losses["point"]).backward()
    optimizer.step()
    return time.perf_counter() - tic


def run_training_benchmark(
    frames: int = 300,
    repeats: int = 5,
    threads: int = 2,
    image_loss_fraction: float = 0.5,
    precisions: tuple[str, ...] = CONV_PRECISIONS,
    seed: int = 0,
) -> dict[str, Any]:
    """Time a training step on an episode of ``frames`` frames for each precision.

    Parameters
    ----------
    frames : int
        Frames of the synthetic episode (a v1 demonstration has about 300 at 10 Hz).
    repeats : int
        Timed steps per precision (after one untimed warm-up step each).
    threads : int
        Torch intra-op threads.
    image_loss_fraction : float
        Share of steps with the image loss, as in training.
    precisions : tuple of str
        Entries of :data:`~dpl_aug_env.policies.sarnn.CONV_PRECISIONS`; the first is the
        baseline of the ratios.
    seed : int
        Seed of the weights, the episode and the augmentation.

    Returns
    -------
    dict
        ``ms_per_frame`` {precision: median ms per frame}, ``speedup_vs_<first>``
        {precision: ratio}, ``frames``, ``repeats``, ``threads``, ``loadavg``, ``torch``,
        ``cpu_capability`` (PyTorch's: ``AVX2``, ``AVX512``, ...) and ``native_bfloat16``
        (:func:`~dpl_aug_env.policies.sarnn.native_bfloat16`).
    """
    if frames < 2 or repeats < 1 or threads < 1:
        raise ValueError(
            f"frames must be >= 2, repeats and threads >= 1; got {frames}, {repeats}, {threads}"
        )
    unknown = [p for p in precisions if p not in CONV_PRECISIONS]
    if unknown or not precisions:
        raise ValueError(f"precisions must be among {CONV_PRECISIONS}, got {precisions!r}")
    with torch_threads(threads), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        config = SARNNConfig()
        base = SARNN(config)
        episode = _synthetic_episode(config, frames)
        augmentation = ImageAugmentation()
        runs = {}
        for precision in precisions:
            model = copy.deepcopy(base).set_conv_precision(precision).train()
            optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
            runs[precision] = (model, optimizer, torch.Generator().manual_seed(seed))

        def step(precision: str) -> float:
            return _timed_step(*runs[precision], episode, augmentation, image_loss_fraction)

        for precision in precisions:
            step(precision)
        times: dict[str, list[float]] = {p: [] for p in precisions}
        for _ in range(repeats):
            for precision in precisions:
                times[precision].append(step(precision))
    ms = {p: 1e3 * statistics.median(t) / frames for p, t in times.items()}
    first = precisions[0]
    return {
        "ms_per_frame": ms,
        f"speedup_vs_{first}": {p: ms[first] / ms[p] for p in precisions},
        "frames": frames,
        "repeats": repeats,
        "threads": threads,
        "image_loss_fraction": image_loss_fraction,
        "loadavg": list(os.getloadavg()),
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "native_bfloat16": native_bfloat16(),
    }


def format_training_benchmark(result: dict[str, Any]) -> str:
    """Return the benchmark as lines of text."""
    first = next(iter(result["ms_per_frame"]))
    ratios = result[f"speedup_vs_{first}"]
    lines = [
        f"SARNN training step, {result['frames']} frames, {result['threads']} thread(s), "
        f"median of {result['repeats']}:"
    ]
    for precision, ms in result["ms_per_frame"].items():
        lines.append(f"  {precision}: {ms:.2f} ms per frame ({ratios[precision]:.2f}x {first})")
    return "\n".join(lines)


__all__ = ["format_training_benchmark", "run_training_benchmark"]
