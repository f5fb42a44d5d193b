"""Benchmark of SARNN inference: the fast policy path against plain eager PyTorch, in one run.

*Plain eager* is the network as the reference implementation runs it at test time: the full
step (both encoders, the LSTM, the joint and point heads, and the transposed-convolution image
decoder, contiguous NCHW tensors) under ``torch.no_grad``, with the observation converted and
normalised in torch; its reference is the paper's Algorithm 1 read literally (the predicted
image and joints fed back through the full step). *Fast* is :class:`SARNNPolicy`:
:meth:`~SARNNPolicy.act` and the points-mode :meth:`~SARNNPolicy.reference`. Both run the same
weights on the same thread count; rounds alternate between them so that load from other
processes affects both alike. Speed-ups are ratios of medians measured in this one run.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from dpl_aug_env.policies.checkpoint import Checkpoint, default_checkpoint_path, load_checkpoint
from dpl_aug_env.policies.identity import checkpoint_identity
from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.policy import SARNNPolicy
from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig


class PlainEagerSARNN:
    """The reference-style eager step built from a :class:`SARNN`'s weights (for comparison).

    The encoders run on contiguous tensors, the image decoder as transposed convolutions (the
    reference's layers; :class:`SARNN` stores them as the equivalent fully padded convolutions).
    """

    def __init__(self, model: SARNN, normalizer: JointNormalizer) -> None:
        self.model = model
        self.config = model.config
        self.slope = model.config.negative_slope
        self.low, self.scale = normalizer.torch_scale()

        def contiguous(seq: torch.nn.Sequential) -> list[tuple[torch.Tensor, torch.Tensor]]:
            return [
                (m.weight.detach().contiguous(), m.bias.detach().contiguous())
                for m in seq
                if isinstance(m, torch.nn.Conv2d)
            ]

        self.pos = contiguous(model.pos_encoder)
        self.im = contiguous(model.im_encoder)
        self.dec = [
            (w.transpose(0, 1).flip(-1, -2).contiguous(), b)
            for w, b in contiguous(model.im_decoder)
        ]

    def _encoder(self, layers: list[tuple[torch.Tensor, torch.Tensor]], x: torch.Tensor) -> Any:
        for w, b in layers:
            x = F.leaky_relu(F.conv2d(x, w, b), self.slope)
        return x

    def step(
        self, image: torch.Tensor, joints: torch.Tensor, state: Any
    ) -> tuple[torch.Tensor, torch.Tensor, Any]:
        """Full step on normalised inputs: next image, next joints, new state."""
        m = self.model
        enc = m.spatial_softmax(self._encoder(self.pos, image))
        features = self._encoder(self.im, image)
        h, c = m.rec(torch.cat((enc.flatten(1), joints), dim=-1), state)
        y_joint = m.joint_decoder(h)
        dec = m.point_decoder(h).view(enc.shape)
        x = features * m.heatmap(dec)
        for i, (w, b) in enumerate(self.dec):
            x = F.conv_transpose2d(x, w, b)
            if i < len(self.dec) - 1:
                x = F.leaky_relu(x, self.slope)
        return x, y_joint, (h, c)

    def act(self, obs: dict[str, np.ndarray], state: Any) -> tuple[np.ndarray, Any, torch.Tensor]:
        """Observation to physical joint targets, as a plain test script does it."""
        with torch.no_grad():
            image = torch.from_numpy(obs["pixels"]).permute(2, 0, 1)[None].float() / 255.0
            image = image.contiguous()
            joints = (torch.from_numpy(obs["agent_pos"])[None] - self.low) / self.scale
            y_image, y_joint, state = self.step(image, joints, state)
            return (y_joint * self.scale + self.low)[0].numpy(), state, y_image

    def reference(self, obs: dict[str, np.ndarray], state: Any, horizon: int) -> np.ndarray:
        """Algorithm 1 literally: ``horizon`` full steps, predictions fed back."""
        with torch.no_grad():
            image = torch.from_numpy(obs["pixels"]).permute(2, 0, 1)[None].float() / 255.0
            image = image.contiguous()
            joints = (torch.from_numpy(obs["agent_pos"])[None] - self.low) / self.scale
            out = []
            for _ in range(horizon):
                image, joints, state = self.step(image, joints, state)
                image, joints = image.clamp(0, 1), joints.clamp(0, 1)
                out.append(joints)
            return (torch.cat(out) * self.scale + self.low).numpy()


def _median_times(
    functions: dict[str, Callable[[], Any]], repeats: int, warmup: int
) -> dict[str, list[float]]:
    for _ in range(warmup):
        for f in functions.values():
            f()
    times: dict[str, list[float]] = {k: [] for k in functions}
    for _ in range(repeats):
        for name, f in functions.items():
            tic = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - tic)
    return times


def _observations(
    cfg: SARNNConfig, normalizer: JointNormalizer, n: int, seed: int
) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    h, w = cfg.image_size
    mid = 0.5 * (normalizer.low + normalizer.high)
    span = normalizer.high - normalizer.low
    return [
        {
            "pixels": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            "agent_pos": (mid + 0.3 * span * rng.uniform(-1, 1, cfg.joint_dim)).astype(np.float32),
        }
        for _ in range(n)
    ]


def reference_drift(
    policy: SARNNPolicy, episodes: Sequence[dict[str, np.ndarray]], horizon: int
) -> dict[str, Any]:
    """How far the points-mode reference drifts from the image-recursive one.

    Parameters
    ----------
    policy : SARNNPolicy
        Run closed-loop-free: each episode's observations are fed with :meth:`act` in order,
        and at every step both references are computed from the same state.
    episodes : sequence of dict
        Each ``{"pixels": (T, H, W, 3) uint8, "agent_pos": (T, J)}``.
    horizon : int
        Reference length.

    Returns
    -------
    dict
        Per horizon step (lists, arm joints [rad]): ``mean_abs_rad`` and ``max_abs_rad``
        between the two modes, ``points_error_rad`` and ``image_error_rad`` (mean absolute
        error of each mode against the recorded joints of the following steps);
        ``gripper_mean_abs_m`` between the modes; ``steps`` compared.
    """
    diffs, err_points, err_image = [], [], []
    for ep in episodes:
        policy.reset()
        joints = np.asarray(ep["agent_pos"], dtype=np.float64)
        for t in range(len(joints)):
            obs = {"pixels": ep["pixels"][t], "agent_pos": ep["agent_pos"][t]}
            points = policy.reference(obs, horizon, mode="points")
            image = policy.reference(obs, horizon, mode="image")
            diffs.append(np.abs(points - image))
            if t + horizon < len(joints):
                future = joints[t + 1 : t + 1 + horizon, :-1]
                err_points.append(np.abs(points[:, :-1] - future).mean(axis=1))
                err_image.append(np.abs(image[:, :-1] - future).mean(axis=1))
            policy.act(obs)
    d = np.stack(diffs)
    arm = d[..., :-1]
    return {
        "horizon": horizon,
        "steps": len(d),
        "mean_abs_rad": arm.mean(axis=(0, 2)).tolist(),
        "max_abs_rad": arm.max(axis=(0, 2)).tolist(),
        "points_error_rad": np.mean(err_points, axis=0).tolist() if err_points else None,
        "image_error_rad": np.mean(err_image, axis=0).tolist() if err_image else None,
        "gripper_mean_abs_m": d[..., -1].mean(axis=0).tolist(),
    }


def _benchmark_checkpoint(
    checkpoint: str | Path | None, seed: int
) -> tuple[Checkpoint, dict[str, Any]]:
    """Return the checkpoint to time and its identity for the result.

    The packaged one by default, or (if there is none) a default SARNN drawn under ``seed``.
    """
    path = Path(checkpoint) if checkpoint is not None else default_checkpoint_path()
    if checkpoint is None and not path.is_file():
        torch.manual_seed(seed)
        model = SARNN()
        norm = JointNormalizer(np.full(9, -1.0), np.full(9, 1.0))
        ckpt = Checkpoint(model.config, model.state_dict(), norm, {}, None)
        return ckpt, {"checkpoint": "random weights (no packaged checkpoint)"}
    return load_checkpoint(path), checkpoint_identity(path)


def _max_act_difference(
    policy: SARNNPolicy,
    plain: PlainEagerSARNN,
    observations: list[dict[str, np.ndarray]],
    normalizer: JointNormalizer,
) -> float:
    """Return the largest |fast - plain| action over one closed-loop sequence (physical units)."""
    policy.reset()
    state, worst = None, 0.0
    for obs in observations:
        fast = policy.act(obs)
        slow, state, _ = plain.act(obs, state)
        slow = np.clip(slow, normalizer.low, normalizer.high)
        worst = max(worst, float(np.max(np.abs(fast - slow))))
    return worst


def _timed_functions(
    policy: SARNNPolicy,
    plain: PlainEagerSARNN,
    observations: list[dict[str, np.ndarray]],
    horizon: int,
) -> dict[str, Callable[[], Any]]:
    """Return the calls to time, each on the next of the cycled ``observations``."""
    counter = {"i": 0}

    def next_obs() -> dict[str, np.ndarray]:
        counter["i"] = (counter["i"] + 1) % len(observations)
        return observations[counter["i"]]

    plain_state = [None]

    def plain_act() -> None:
        _, plain_state[0], _ = plain.act(next_obs(), plain_state[0])

    return {
        "act": lambda: policy.act(next_obs()),
        "reference": lambda: policy.reference(next_obs(), horizon),
        "reference_image": lambda: policy.reference(next_obs(), horizon, mode="image"),
        "plain_act": plain_act,
        "plain_reference": lambda: plain.reference(next_obs(), plain_state[0], horizon),
    }


def run_policy_benchmark(
    checkpoint: str | Path | None = None,
    *,
    horizon: int = 5,
    repeats: int = 300,
    warmup: int = 30,
    threads: int = 1,
    seed: int = 0,
    drift_episodes: Sequence[dict[str, np.ndarray]] | None = None,
) -> dict[str, Any]:
    """Time ``act`` and ``reference`` of :class:`SARNNPolicy` against plain eager PyTorch.

    Parameters
    ----------
    checkpoint : path, optional
        Checkpoint to time; default the packaged one, or (if there is none) a freshly
        initialised default SARNN (the timing does not depend on the weights).
    horizon : int
        Reference length (waypoints).
    repeats, warmup : int
        Timed and untimed rounds; each round calls every timed function once.
    threads : int
        Torch threads for both sides.
    seed : int
        Seed of the synthetic observations (and of the fresh weights).
    drift_episodes : sequence of dict, optional
        Real episodes (see :func:`reference_drift`) to measure the points-mode drift on.

    Returns
    -------
    dict
        ``act_median_s``, ``reference_median_s`` (fast path, points mode),
        ``reference_image_median_s`` (fast path, image mode), ``plain_act_median_s``,
        ``plain_reference_median_s`` (plain eager), ``act_speedup``, ``reference_speedup``,
        ``act_p90_s``, ``reference_p90_s``, ``max_abs_diff_act`` (fast vs plain outputs, physical
        units), ``threads``, ``horizon``, ``repeats``, ``checkpoint`` and ``checkpoint_sha256``
        (:func:`~dpl_aug_env.policies.identity.checkpoint_identity`), ``loadavg`` (1, 5, 15 min
        before the run), ``torch_version`` and, with ``drift_episodes``, ``drift``.
    """
    ckpt, source = _benchmark_checkpoint(checkpoint, seed)
    loadavg = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        policy = SARNNPolicy(ckpt, threads=threads)
        plain = PlainEagerSARNN(ckpt.build_model(), ckpt.normalizer)
        observations = _observations(ckpt.model_config, ckpt.normalizer, 8, seed)

        worst = _max_act_difference(policy, plain, observations, ckpt.normalizer)
        functions = _timed_functions(policy, plain, observations, horizon)
        times = _median_times(functions, repeats, warmup)
        drift = (
            reference_drift(policy, drift_episodes, horizon) if drift_episodes is not None else None
        )
    finally:
        torch.set_num_threads(previous)
    med = {k: statistics.median(v) for k, v in times.items()}
    p90 = {k: float(np.percentile(v, 90)) for k, v in times.items()}
    result: dict[str, Any] = {
        "act_median_s": med["act"],
        "reference_median_s": med["reference"],
        "reference_image_median_s": med["reference_image"],
        "plain_act_median_s": med["plain_act"],
        "plain_reference_median_s": med["plain_reference"],
        "act_speedup": med["plain_act"] / med["act"],
        "reference_speedup": med["plain_reference"] / med["reference"],
        "act_p90_s": p90["act"],
        "reference_p90_s": p90["reference"],
        "max_abs_diff_act": worst,
        "threads": threads,
        "horizon": horizon,
        "repeats": repeats,
        **source,
        "loadavg": loadavg,
        "torch_version": torch.__version__,
    }
    if drift is not None:
        result["drift"] = drift
    return result


def format_policy_benchmark(result: dict[str, Any]) -> str:
    """Format :func:`run_policy_benchmark`'s result as a few human-readable lines."""
    ms = 1e3
    lines = [
        f"SARNN inference, {result['threads']} thread(s), {result['repeats']} rounds "
        f"(load average {result['loadavg'][0]:.2f})"
        if result.get("loadavg")
        else f"SARNN inference, {result['threads']} thread(s), {result['repeats']} rounds",
        f"  act:       {result['act_median_s'] * ms:6.3f} ms  (plain eager "
        f"{result['plain_act_median_s'] * ms:6.3f} ms, {result['act_speedup']:.1f}x)",
        f"  reference: {result['reference_median_s'] * ms:6.3f} ms for {result['horizon']} "
        f"steps (plain eager {result['plain_reference_median_s'] * ms:6.3f} ms, "
        f"{result['reference_speedup']:.1f}x; image mode "
        f"{result['reference_image_median_s'] * ms:.3f} ms)",
        f"  fast vs plain outputs: max |diff| {result['max_abs_diff_act']:.2e}",
    ]
    drift = result.get("drift")
    if drift:
        lines.append(
            "  points- vs image-mode reference, mean |diff| per step [rad]: "
            + ", ".join(f"{v:.4f}" for v in drift["mean_abs_rad"])
        )
        if drift.get("points_error_rad"):
            lines.append(
                "  error against the recorded joints [rad]: points mode "
                + ", ".join(f"{v:.4f}" for v in drift["points_error_rad"])
                + "; image mode "
                + ", ".join(f"{v:.4f}" for v in drift["image_error_rad"])
            )
    return "\n".join(lines)
