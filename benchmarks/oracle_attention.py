"""What perfect attention would buy: SARNN's recurrent half fed the true image points.

SARNN's LSTM sees the image only through its k attention points. This study replaces them by
the points a perfect attention would find, projected from the simulator's privileged state into
the policy's 64 x 64 head-camera image: the garment's centroid, four of its vertices (the
corners of the flat cloth), the gripper's pinch point and the basket's centre, (x, y) in
[0, 1] like SARNN's points; ``--targets ... fold`` adds where the v1 demonstrator would pinch
the garment as it lies in each frame.
The recurrent half is SARNN's (an LSTM cell of 50 units over the points and the 9 joints, a
linear joint head), trained on the same demonstrations, split, targets and joint noise as the
shipped v1 model, then run closed loop on unseen seeds with

- ``live`` points, recomputed from the state at every step (perfect attention);
- ``frozen`` points, those of the reset for the whole episode (perfect attention on a frozen
  camera: the garment is located once, the hand is never seen).

If ``live`` succeeds where the learned SARNN does not, the v1 policy's gap is its attention;
if ``live`` fails too, no attention recipe closes it, and the gap is in the data or the task.

Phases (each resumable; the states are cached per episode, the model as one file):

1. ``states``: rerun the demonstrator on every demonstration's seed (bit-exact: the rerun's
   joints are checked against the recorded ones) and keep, per frame, the garment's vertices
   and the pinch point [m, world frame].
2. ``train``: fit the recurrent half on the training split.
3. ``evaluate``: closed loop on seeds 0..N-1 for each points mode, Wilson 95 % intervals.

``--json`` writes the out-dir's report (its training and evaluations) with the data's ids.

Run from the repository's root (measured on 2 cores: the states of 80 demonstrations in 9 min,
the training in 1.5 min for 64 of them and 3 min for 128, a 50-seed evaluation in 3-6 min live
and 1 min frozen)::

    .venv/bin/python benchmarks/oracle_attention.py --json results/oracle_attention.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.envs.expert_v1 import choose_pinch_point
from dpl_aug_env.policies.attention import project_to_image

IMAGE_SIZE = (64, 64)
CORNERS = (0, 8, 72, 80)
"""Vertex indices of the flat 9 x 9 cloth's corners."""
POINT_MODES = ("live", "frozen")
TARGETS = ("garment", "pinch", "basket", "fold")
DEFAULT_TARGETS = ("garment", "pinch", "basket")


def garment_and_pinch(base: Any) -> tuple[np.ndarray, np.ndarray]:
    """Return the garment's vertices (n, 3) and the pinch point (3,) [m, world]."""
    return base.garment_vertices().copy(), base.data.site_xpos[base._pinch_site].copy()


def image_points(
    base: Any, vertices: np.ndarray, pinch: np.ndarray, targets: tuple[str, ...] = DEFAULT_TARGETS
) -> np.ndarray:
    """Return the oracle's points in [0, 1], (x right, y down), for one frame or many.

    Parameters
    ----------
    base : GarmentPickPlaceEnv
        After the episode's reset (the basket and the camera are where they are then).
    vertices : numpy.ndarray
        (n, 3) or (T, n, 3) garment vertices [m, world].
    pinch : numpy.ndarray
        (3,) or (T, 3) pinch point [m, world].
    targets : tuple of str
        Which of :data:`TARGETS`, in that order: ``garment`` the centroid and the four corners
        (5 points), ``pinch`` the pinch point, ``basket`` the basket floor's centre, ``fold``
        where a fresh v1 demonstrator would pinch the garment as it lies in that frame
        (:func:`~dpl_aug_env.envs.expert_v1.choose_pinch_point`: below the top of its highest
        reachable fold).

    Returns
    -------
    numpy.ndarray
        (m, 2) or (T, m, 2).
    """
    vertices = np.asarray(vertices, dtype=float)
    single = vertices.ndim == 2
    vertices = vertices.reshape(-1, *vertices.shape[-2:])
    pinch = np.asarray(pinch, dtype=float).reshape(-1, 1, 3)
    parts = []
    for target in targets:
        if target == "garment":
            parts += [vertices.mean(axis=1, keepdims=True), vertices[:, list(CORNERS)]]
        elif target == "pinch":
            parts.append(pinch)
        elif target == "basket":
            parts.append(np.broadcast_to(base.basket_centre, (len(vertices), 1, 3)))
        elif target == "fold":
            parts.append(np.stack([choose_pinch_point(v) for v in vertices])[:, None])
        else:
            raise ValueError(f"unknown target {target!r}; choose from {TARGETS}")
    world = np.concatenate(parts, axis=1)
    frames, m = world.shape[:2]
    pixels = project_to_image(base.model, base.data, "head_camera", world.reshape(-1, 3),
                              IMAGE_SIZE).reshape(frames, m, 2)  # fmt: skip
    points = np.nan_to_num(pixels / np.array(IMAGE_SIZE[::-1], dtype=float), nan=0.5)
    return points[0] if single else points


# ------------------------------------------------------------------------------- states
def replay_states(env_id: str, seed: int, steps: int, joints: np.ndarray) -> dict:
    """Rerun one demonstration; return its per-frame garment vertices and pinch point.

    The demonstrator is rerun on its seed rather than its recorded actions: the dataset's
    actions are the servo's setpoints, which differ from the commands where the env's limits
    bind, and their replay drifts from the recording. The rerun's joints are checked against
    the recorded ones, bit for bit.
    """
    import gymnasium as gym

    from dpl_aug_env.policies.factory import make_demonstrator

    env = gym.make(env_id, obs_mode="state")
    try:
        obs, _ = env.reset(seed=seed)
        demonstrator = make_demonstrator(env)
        demonstrator.reset(seed=seed)
        base = env.unwrapped
        vertices, pinches = [], []

        def keep(obs: dict, frame: int) -> None:
            if not np.array_equal(obs["agent_pos"], joints[frame]):
                raise RuntimeError(
                    f"seed {seed}: rerun joints differ from the recorded ones at frame {frame}"
                )
            v, p = garment_and_pinch(base)
            vertices.append(v.astype(np.float32))
            pinches.append(p.astype(np.float32))

        keep(obs, 0)
        for t in range(steps):
            obs, *_ = env.step(demonstrator.act(obs))
            keep(obs, t + 1)
    finally:
        env.close()
    return {"vertices": np.array(vertices), "pinch": np.array(pinches)}


def _replay_job(job: tuple[str, int, int, np.ndarray, str]) -> str:
    env_id, seed, steps, joints, path = job
    states = replay_states(env_id, seed, steps, joints)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(path).with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **states)
    tmp.replace(path)
    return path


def state_path(cache: Path, sequence: Any) -> Path:
    """Where one demonstration's rerun states are cached."""
    return cache / sequence.dataset_id.replace("/", "__") / f"episode_{sequence.episode_id}.npz"


def collect_states(sequences: list, env_id: str, cache: Path, workers: int) -> None:
    """Cache each sequence's rerun states at :func:`state_path` (skips those cached)."""
    from multiprocessing import get_context

    jobs = [
        (env_id, int(s.seed), len(s.joints) - 1, s.joints, str(path))
        for s in sequences
        if not (path := state_path(cache, s)).exists()
    ]
    print(f"states: {len(sequences) - len(jobs)} cached, {len(jobs)} to replay", flush=True)
    start = time.perf_counter()
    with get_context("spawn").Pool(workers) as pool:
        for n, path in enumerate(pool.imap_unordered(_replay_job, jobs), 1):
            print(f"  {n}/{len(jobs)} {Path(path).name} {time.perf_counter() - start:.0f} s",
                  flush=True)  # fmt: skip


# -------------------------------------------------------------------------------- model
def _torch():
    import torch

    return torch


def build_model(points: int, joints: int, hidden: int = 50) -> Any:
    """SARNN's recurrent half: an LSTM over [points, joints], a linear head to the joints."""
    torch = _torch()

    class RecurrentHalf(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.rec = torch.nn.LSTM(2 * points + joints, hidden, batch_first=True)
            self.joint_decoder = torch.nn.Linear(hidden, joints)
            for name, weight in self.rec.named_parameters():
                if name.startswith("weight_ih"):
                    torch.nn.init.xavier_uniform_(weight)
                elif name.startswith("weight_hh"):
                    torch.nn.init.orthogonal_(weight)
                else:
                    torch.nn.init.zeros_(weight)
            torch.nn.init.xavier_uniform_(self.joint_decoder.weight)
            torch.nn.init.zeros_(self.joint_decoder.bias)

        def forward(self, points: Any, joints: Any, state: Any = None) -> tuple[Any, Any]:
            hidden_seq, state = self.rec(torch.cat([points.flatten(2), joints], -1), state)
            return self.joint_decoder(hidden_seq), state

    return RecurrentHalf()


@dataclass(frozen=True)
class TrainSettings:
    """As the shipped v1 SARNN's training where they apply (``TrainConfig``'s defaults)."""

    epochs: int = 300
    lr: float = 3e-3
    lr_final: float = 1e-4
    joint_noise: float = 0.1
    point_noise: float = 0.0
    grad_clip: float = 1.0
    seed: int = 0


def _episode_tensors(seq: Any, points: np.ndarray, normalizer: Any) -> tuple[Any, Any, Any]:
    torch = _torch()
    points = torch.from_numpy(points[None].astype(np.float32))
    joints = torch.from_numpy(normalizer.normalize(seq.joints)[None].astype(np.float32))
    targets = torch.from_numpy(normalizer.normalize(seq.actions)[None].astype(np.float32))
    return points, joints, targets


def train(
    data: Any, env_id: str, cache: Path, path: Path, settings: TrainSettings, point_targets: tuple
) -> dict:
    """Fit the recurrent half on the training split; keep the epoch of least held-out loss."""
    from dpl_aug_env.policies.normalization import JointNormalizer
    from dpl_aug_env.policies.train import cosine_lr

    torch = _torch()
    torch.manual_seed(settings.seed)
    generator = torch.Generator().manual_seed(settings.seed)
    normalizer = JointNormalizer.fit([s.joints for s in data.train])

    import gymnasium as gym

    env = gym.make(env_id, obs_mode="state")

    def tensors(sequences: list) -> list:
        out = []
        for s in sequences:
            env.reset(seed=int(s.seed))
            states = np.load(state_path(cache, s))
            points = image_points(env.unwrapped, states["vertices"], states["pinch"], point_targets)
            out.append(_episode_tensors(s, points, normalizer))
        return out

    try:
        train_set, val_set = tensors(data.train), tensors(data.validation)
    finally:
        env.close()
    points_dim = train_set[0][0].shape[2]
    model = build_model(points_dim, train_set[0][1].shape[2])
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.lr, eps=1e-7)
    best, history, start = math.inf, [], time.perf_counter()
    for epoch in range(settings.epochs):
        for group in optimiser.param_groups:
            group["lr"] = cosine_lr(epoch, settings.epochs, settings.lr, settings.lr_final)
        model.train()
        order = torch.randperm(len(train_set), generator=generator).tolist()
        train_loss = 0.0
        for i in order:
            points, joints, targets = train_set[i]
            noisy_joints = joints + settings.joint_noise * torch.randn(
                joints.shape, generator=generator
            )
            noisy_points = points + settings.point_noise * torch.randn(
                points.shape, generator=generator
            )
            prediction, _ = model(noisy_points[:, :-1], noisy_joints[:, :-1])
            loss = torch.nn.functional.mse_loss(prediction, targets)
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), settings.grad_clip)
            optimiser.step()
            train_loss += loss.item() / len(train_set)
        model.eval()
        with torch.no_grad():
            val_loss = sum(
                float(torch.nn.functional.mse_loss(model(p[:, :-1], j[:, :-1])[0], t))
                for p, j, t in val_set
            ) / len(val_set)
        history.append({"epoch": epoch + 1, "train": train_loss, "validation": val_loss})
        if val_loss < best:
            best = val_loss
            torch.save({"state": model.state_dict(), "normalizer": normalizer.to_dict(),
                        "points": points_dim, "targets": list(point_targets), "epoch": epoch + 1},
                       path)  # fmt: skip
        if epoch % 25 == 0 or epoch + 1 == settings.epochs:
            print(f"  epoch {epoch + 1}: train {train_loss:.5f} validation {val_loss:.5f}",
                  flush=True)  # fmt: skip
    saved = torch.load(path)
    return {
        "settings": settings.__dict__,
        "targets": list(point_targets),
        "train_episodes": len(train_set),
        "validation_episodes": len(val_set),
        "best_epoch": saved["epoch"],
        "best_validation_loss": best,
        "wall_time_s": time.perf_counter() - start,
        "history": history,
    }


# --------------------------------------------------------------------------- evaluation
class OraclePolicy:
    """The trained recurrent half, its points taken from the env's state (or the reset's)."""

    def __init__(self, path: str, env: Any, points: str) -> None:
        from dpl_aug_env.policies.normalization import JointNormalizer

        torch = _torch()
        saved = torch.load(path)
        self.normalizer = JointNormalizer.from_dict(saved["normalizer"])
        self.model = build_model(saved["points"], self.normalizer.dim)
        self.model.load_state_dict(saved["state"])
        self.model.eval()
        self.base = env.unwrapped
        self.targets = tuple(saved["targets"])
        self.points = points
        self._state = None
        self._frozen: np.ndarray | None = None

    def _current_points(self) -> np.ndarray:
        return image_points(self.base, *garment_and_pinch(self.base), self.targets)

    def reset(self) -> None:
        """Forget the episode; the reset's points for ``frozen``."""
        self._state = None
        self._frozen = self._current_points()

    def act(self, obs: dict) -> np.ndarray:
        """Return the next joint targets (9,) [rad, m]."""
        torch = _torch()
        points = self._frozen if self.points == "frozen" else self._current_points()
        joints = self.normalizer.normalize(np.asarray(obs["agent_pos"], np.float32)[None])
        with torch.inference_mode():
            prediction, self._state = self.model(
                torch.from_numpy(points[None, None].astype(np.float32)),
                torch.from_numpy(joints[None].astype(np.float32)),
                self._state,
            )
        normalised = np.clip(prediction[0, 0].numpy(), 0.0, 1.0)
        return self.normalizer.denormalize(normalised).astype(np.float32)


@dataclass(frozen=True)
class OracleTask:
    """One closed-loop episode per seed (picklable for the workers)."""

    env_id: str
    model_path: str
    points: str

    def make_env(self) -> Any:
        """Build the env, without its camera (the points come from the state)."""
        import gymnasium as gym

        return gym.make(self.env_id, obs_mode="state")

    def env_key(self) -> str:
        """Identify the env."""
        return self.env_id

    def run(self, env: Any, seed: int) -> dict:
        """Run the episode of ``seed``."""
        from dpl_aug_env.rollout import EpisodeObserver, run_episode

        class Progress(EpisodeObserver):
            grasped = False
            lifted = 0.0

            def on_step(self, env: Any, transition: Any) -> None:
                info = transition.info
                self.grasped = self.grasped or bool(info["is_grasped"])
                self.lifted = max(self.lifted, float(info["garment_out_of_drum"]))

        progress = Progress()
        policy = OraclePolicy(self.model_path, env, self.points)
        outcome = run_episode(env, policy, seed, observers=[progress])
        return {
            "seed": seed,
            "success": bool(outcome.success),
            "steps": outcome.steps,
            "task_time_s": outcome.task_time_s,
            "ever_grasped": progress.grasped,
            "most_out_of_drum": progress.lifted,
            "final_in_basket": float(outcome.final_info["garment_in_basket"]),
        }


def evaluate(env_id: str, path: Path, points: str, seeds: int, workers: int) -> dict:
    """Run closed loop on seeds 0..seeds-1; return success with its Wilson interval."""
    from dpl_aug_env.rollout import run_episodes
    from dpl_aug_env.stats import success_summary

    start = time.perf_counter()
    episodes = run_episodes(OracleTask(env_id, str(path), points), range(seeds), workers)
    return {
        "points": points,
        "seeds": [0, seeds - 1],
        **success_summary([e["success"] for e in episodes]),
        "wall_time_s": time.perf_counter() - start,
        "per_seed": episodes,
    }


def main() -> None:
    """Run the phases asked for and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", nargs="+", default=["states", "train", "evaluate"],
                        choices=["states", "train", "evaluate", "report"],
                        help="report: only write --json from the out-dir's report")  # fmt: skip
    parser.add_argument("--data", nargs="+", default=["dpl_aug_env/demos-v1"])
    parser.add_argument("--root", default="out/data")
    parser.add_argument("--targets", nargs="+", default=list(DEFAULT_TARGETS), choices=TARGETS)
    parser.add_argument("--max-episodes", type=int, help="only the dataset's first N")
    parser.add_argument("--states-dir", default="runs/oracle/states",
                        help="cache of the rerun states, per dataset")  # fmt: skip
    parser.add_argument("--out-dir", default="runs/oracle", help="model and report")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--epochs", type=int, default=TrainSettings.epochs)
    parser.add_argument("--seeds", type=int, default=50, help="evaluation seeds 0..N-1")
    parser.add_argument("--seed", type=int, default=0, help="seed of the training")
    parser.add_argument("--points", nargs="+", default=list(POINT_MODES), choices=POINT_MODES)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    data = load_sequences(args.data, args.root, validation_fraction=0.2, seed=0,
                          max_episodes=args.max_episodes)  # fmt: skip
    (env_id,) = set(data.summary()["env_ids"])
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    states = Path(args.states_dir)
    if "states" in args.phases:
        collect_states(list(data.train) + list(data.validation), env_id, states,
                       args.workers)  # fmt: skip
    report_path = out / "report.json"
    report = json.loads(report_path.read_text()) if report_path.exists() else {}
    model_path = out / "recurrent_half.pt"
    if "train" in args.phases:
        report["training"] = train(data, env_id, states, model_path,
                                   TrainSettings(epochs=args.epochs, seed=args.seed),
                                   tuple(args.targets))  # fmt: skip
        report["evaluations"] = {}
        report_path.write_text(json.dumps(report, indent=1))
    if "evaluate" in args.phases:
        report.setdefault("evaluations", {})
        for mode in args.points:
            result = evaluate(env_id, model_path, mode, args.seeds, args.workers)
            report["evaluations"][mode] = result
            report_path.write_text(json.dumps(report, indent=1))
            print(f"{mode}: {result['success_rate']:.0%} {result['success_ci95']} over "
                  f"{result['episodes']} seeds", flush=True)  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps({"env_id": env_id, "data": args.data, **report},
                                              indent=1) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
