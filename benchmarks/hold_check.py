"""The v1 demonstrator with and without its hold check, paired on the same seeds.

On ``GarmentPickPlace-v1``, from the simulator's state. Usage::

    python benchmarks/hold_check.py --min-hold-mm 1.5 --seeds 100 --first-seed 4000 \
        --workers 2 --json PATH

Each seed is played by :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1` (``human``
style, seeded like ``dpl-aug evaluate --policy expert``) twice: as it records the
demonstrations (no hold check), and with ``min_hold_height`` set, so that a garment lifted
inside the drum with the cloth lower than that above either pad's tip (the mean of the pad's
contacts, :meth:`~dpl_aug_env.envs.garment_pick_place.GarmentPickPlaceEnv.garment_hold_heights`)
is let go and grasped again. Per episode: success, stage, task time [s], grasps tried and the
demonstrator's failed checks (``events``). The summary gives each arm's success (Wilson 95 %),
mean task time of its successes, grasps per episode, the episodes in which the hold check
fired, and the exact McNemar test of the two arms on the same seeds.

``--reuse-plain PATH`` takes the plain arm from an earlier run's JSON on the same seeds instead
of playing it again (the plain demonstrator does not depend on the hold check's settings).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from grasp_hold import add_seed_arguments, rate, seeds_of

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1, check_min_hold_height
from dpl_aug_env.evaluation import StageObserver
from dpl_aug_env.rollout import run_episode, run_episodes
from dpl_aug_env.stats import paired_success_test


@dataclass(frozen=True)
class DemonstratorTask:
    """One episode per seed of the demonstrator with ``min_hold_height`` [m] (picklable)."""

    min_hold_height: float | None = None

    def make_env(self) -> gym.Env:
        """Build the v1 env without the camera (the demonstrator does not look)."""
        return gym.make(V1_ENV_ID, obs_mode="state")

    def env_key(self) -> str:
        """Identify the env."""
        return f"{V1_ENV_ID} state"

    def demonstrator(self, env: gym.Env, seed: int) -> ScriptedDemonstratorV1:
        """Build the episode's demonstrator (``human`` style, seeded with the episode)."""
        return ScriptedDemonstratorV1(
            env, style="human", seed=seed, min_hold_height=self.min_hold_height
        )

    def details(self, demonstrator: ScriptedDemonstratorV1) -> dict:
        """Return what else to record of an episode, from its demonstrator (nothing here)."""
        return {}

    def run(self, env: gym.Env, seed: int) -> dict:
        """Run the episode of ``seed``; return its outcome and the demonstrator's checks."""
        demonstrator = self.demonstrator(env, seed)
        stage = StageObserver(env.unwrapped.config.success_fraction)
        outcome = run_episode(env, demonstrator, seed, observers=[stage])
        return {
            "seed": seed,
            "success": outcome.success,
            "stage": stage.stage(outcome.success),
            "task_time_s": round(outcome.task_time_s, 2) if outcome.success else None,
            "attempts": demonstrator.attempts,
            "events": [name for _, name in demonstrator.events],
            **self.details(demonstrator),
        }


def summarise(episodes: list[dict]) -> dict:
    """Success, task time, grasps and hold-check firings of one arm."""
    times = [e["task_time_s"] for e in episodes if e["success"]]
    return {
        "episodes": len(episodes),
        "success": rate([e["success"] for e in episodes]),
        "mean_task_time_s": round(float(np.mean(times)), 2) if times else None,
        "grasps_per_episode": round(float(np.mean([e["attempts"] for e in episodes])), 2),
        "hold_check_fired": rate(["hold failed" in e["events"] for e in episodes]),
        "stages_of_failures": sorted({e["stage"] for e in episodes if not e["success"]}),
    }


def main() -> None:
    """Run both arms, print the summary and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--min-hold-mm", type=float, default=1.5,
        help="the hold check's least cloth height above the pads' tips [mm]",
    )  # fmt: skip
    add_seed_arguments(parser, 4000, "episodes per arm")
    parser.add_argument(
        "--reuse-plain", metavar="PATH", help="the plain arm from this earlier run's JSON"
    )
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    seeds = seeds_of(parser, args)
    try:
        height = check_min_hold_height(args.min_hold_mm / 1000.0)
    except ValueError as error:
        parser.error(f"--min-hold-mm: {error}")
    start = time.perf_counter()
    if args.reuse_plain:
        try:
            with open(args.reuse_plain) as file:
                plain = json.load(file)["per_episode"]["plain"]
            reused = [e["seed"] for e in plain]
        except (OSError, ValueError, KeyError, TypeError) as error:
            parser.error(f"--reuse-plain {args.reuse_plain}: not a JSON of this script ({error!r})")
        if reused != list(seeds):
            parser.error(f"--reuse-plain {args.reuse_plain} holds other seeds than {seeds}")
    else:
        plain = run_episodes(DemonstratorTask(None), seeds, workers=args.workers)
    checked = run_episodes(DemonstratorTask(height), seeds, workers=args.workers)
    for a, b in zip(plain, checked, strict=True):
        print(f"seed {a['seed']}: plain {a['stage']} {a['events']}; checked {b['stage']} "
              f"{b['events']}")  # fmt: skip
    paired = paired_success_test([e["success"] for e in plain], [e["success"] for e in checked])
    summary = {
        "min_hold_mm": args.min_hold_mm,
        "plain": summarise(plain),
        "hold_checked": summarise(checked),
        "paired": paired,
    }
    print(json.dumps(summary, indent=2))
    if args.json:
        write_json(
            args.json,
            {
                "env_id": V1_ENV_ID,
                "policy": "expert",
                "min_hold_mm": args.min_hold_mm,
                "first_seed": args.first_seed,
                "plain_reused_from": args.reuse_plain,
                "wall_s": round(time.perf_counter() - start, 1),
                "summary": summary,
                "per_episode": {"plain": plain, "hold_checked": checked},
            },
        )


if __name__ == "__main__":
    main()
