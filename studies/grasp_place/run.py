"""Where a policy closes its fingers on the garment, against where the demonstrator would pinch.

On ``GarmentPickPlace-v1``, from the simulator's state. Usage::

    python studies/grasp_place/run.py --policy sarnn --seeds 50 --first-seed 100 --workers 2 \
        --json PATH
    python studies/grasp_place/run.py --policy expert --seeds 50 --first-seed 100 --workers 2

Per episode, on the first policy step on which the gripper's target closes below 20 mm with the
pinch point inside the drum (the first grasp):

- ``offset_mm``: horizontal distance from the pinch point to the point the demonstrator
  (:meth:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1.pinch_point`, a fresh one) chooses
  from the garment as it lies at that step [mm];
- ``cloth_height_mm``: the highest vertex centre within 20 mm (horizontally) of the pinch point,
  above the drum's floor under it [mm] (a single flat layer: about 6.5 mm, its vertices' radius;
  a fold: more);
- ``pad_tip_mm``: the lowest corner of the left pad's tip above the drum's floor [mm];
- ``success`` and ``stage``.

The summary gives the medians and splits the episodes at ``--flat-mm`` of cloth height under the
pinch (closing on flat cloth or on a fold), with the failures on each side and Fisher's exact
test of the split. The scripted demonstrator runs without the camera, the SARNN with it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from scipy.stats import fisher_exact

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs import scene
from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1
from dpl_aug_env.evaluation import StageObserver

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "_shared"))

from paired_arms import add_seed_arguments, seeds_of

from dpl_aug_env.policies.factory import make_policy
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode, run_episodes
from dpl_aug_env.stats import format_count as rate

CLOSING_TARGET = 0.02
"""A gripper target below this opening [m] starts the close."""
NEAR = 0.02
"""Horizontal radius around the pinch point in which the cloth's height is read [m]."""


class CloseObserver(EpisodeObserver):
    """Record the first close of the fingers inside the drum."""

    def on_reset(self, env: gym.Env, obs, info) -> None:
        """Start without a close; a fresh demonstrator to ask where it would pinch."""
        self.record: dict | None = None
        self._demonstrator = ScriptedDemonstratorV1(env, style="clean", seed=0)

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """On the first close inside the drum, measure the place of the fingers."""
        base = env.unwrapped
        pinch = base.gripper_position()
        inside = pinch[0] > scene.DRUM_X_RANGE[0]
        if self.record is not None or base.gripper_target >= CLOSING_TARGET or not inside:
            return
        vertices = base.garment_vertices()
        choice = self._demonstrator.pinch_point(vertices)
        near = np.linalg.norm(vertices[:, :2] - pinch[:2], axis=1) < NEAR
        heights = vertices[near, 2] - scene.drum_floor_height(vertices[near, 1])
        pad = base.finger_pad_geoms[0]
        rotation = base.data.geom_xmat[pad].reshape(3, 3)
        half = base.model.geom_size[pad]
        corners = [
            base.data.geom_xpos[pad] + rotation @ np.array([sx * half[0], 0.0, -half[2]])
            for sx in (-1.0, 1.0)
        ]
        tip = min(float(c[2] - scene.drum_floor_height(c[1])) for c in corners)
        self.record = {
            "step": transition.step,
            "offset_mm": round(float(np.linalg.norm(pinch[:2] - choice[:2])) * 1000, 1),
            "cloth_height_mm": round(float(heights.max()) * 1000, 1) if heights.size else None,
            "pad_tip_mm": round(tip * 1000, 1),
        }


@dataclass(frozen=True)
class PlaceTask:
    """One episode per seed (picklable, for worker processes)."""

    policy: str
    checkpoint: str | None = None

    def make_env(self) -> gym.Env:
        """Build the v1 env, with the camera for the SARNN."""
        return gym.make(V1_ENV_ID, obs_mode="pixels" if self.policy == "sarnn" else "state")

    def env_key(self) -> str:
        """Identify the env."""
        return f"{V1_ENV_ID} {self.policy}"

    def run(self, env: gym.Env, seed: int) -> dict:
        """Run the episode of ``seed``; return its first close and outcome."""
        policy = make_policy(self.policy, env, seed=seed, checkpoint=self.checkpoint)
        close = CloseObserver()
        stage = StageObserver(env.unwrapped.config.success_fraction)
        outcome = run_episode(env, policy, seed, observers=[close, stage])
        return {
            "seed": seed,
            "success": outcome.success,
            "stage": stage.stage(outcome.success),
            "close": close.record,
        }


def summarise(episodes: list[dict], flat_mm: float) -> dict:
    """Medians of the closes and the failures split at ``flat_mm`` of cloth under the pinch."""
    closed = [e for e in episodes if e["close"] and e["close"]["cloth_height_mm"] is not None]
    flat = [e for e in closed if e["close"]["cloth_height_mm"] < flat_mm]
    fold = [e for e in closed if e["close"]["cloth_height_mm"] >= flat_mm]

    def median(key: str, group: list[dict]) -> float | None:
        return round(float(np.median([e["close"][key] for e in group])), 1) if group else None

    table = [[sum(not e["success"] for e in side), sum(e["success"] for e in side)]
             for side in (flat, fold)]  # fmt: skip
    return {
        "episodes": len(episodes),
        "success": rate([e["success"] for e in episodes]),
        "closed_inside_the_drum": len(closed),
        "median_offset_mm": median("offset_mm", closed),
        "median_offset_mm_failed": median("offset_mm", [e for e in closed if not e["success"]]),
        "median_cloth_height_mm": median("cloth_height_mm", closed),
        "median_pad_tip_mm": median("pad_tip_mm", closed),
        "flat_mm": flat_mm,
        "closed_on_flat_cloth": rate([e in flat for e in closed]),
        "failed_on_flat_cloth": rate([not e["success"] for e in flat]),
        "failed_on_a_fold": rate([not e["success"] for e in fold]),
        "flat_split_fisher_p": float(fisher_exact(table).pvalue) if flat and fold else None,
    }


def main() -> None:
    """Run the episodes, print the summary and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", choices=("expert", "expert-clean", "sarnn"), default="sarnn")
    parser.add_argument("--checkpoint", help="SARNN weights (default: the packaged one)")
    add_seed_arguments(parser, 0, "episodes")
    parser.add_argument(
        "--flat-mm", type=float, default=13.0,
        help="cloth height under the pinch below which it counts as flat [mm] (13: two radii)",
    )  # fmt: skip
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    seeds = seeds_of(parser, args)
    start = time.perf_counter()
    episodes = run_episodes(PlaceTask(args.policy, args.checkpoint), seeds, workers=args.workers)
    for e in episodes:
        print(f"seed {e['seed']}: {'success' if e['success'] else e['stage']}, {e['close']}")
    summary = summarise(episodes, args.flat_mm)
    print(json.dumps(summary, indent=2))
    if args.json:
        write_json(
            args.json,
            {
                "env_id": V1_ENV_ID,
                "policy": args.policy,
                "checkpoint": args.checkpoint,
                "first_seed": args.first_seed,
                "wall_s": round(time.perf_counter() - start, 1),
                "summary": summary,
                "per_episode": episodes,
            },
        )


if __name__ == "__main__":
    main()
