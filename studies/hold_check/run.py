"""The v1 demonstrator with and without its hold check, paired on the same seeds.

On ``GarmentPickPlace-v1``, from the simulator's state. Usage::

    python studies/hold_check/run.py --min-hold-mm 1.5 --seeds 100 --first-seed 4000 \
        --workers 2 --json PATH

Each seed is played by :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1` (``human``
style, seeded like ``dpl-aug evaluate --policy expert``) twice: as it records the
demonstrations (no hold check), and as :class:`HoldCheck` with ``min_hold_height`` set, so that
a garment lifted inside the drum with the cloth lower than that above either pad's tip (the
mean of the pad's contacts,
:meth:`~dpl_aug_env.envs.garment_pick_place.GarmentPickPlaceEnv.garment_hold_heights`) is laid
down, let go and grasped again (the demonstrator's lift check,
:meth:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1.lift_holds`). Per episode: success,
stage, task time [s], grasps tried and the demonstrator's failed checks (``events``). The
summary gives each arm's success (Wilson 95 %), mean task time of its successes, grasps per
episode, the episodes in which the hold check fired, and the exact McNemar test of the two arms
on the same seeds.

``--reuse-plain PATH`` takes the plain arm from an earlier run's JSON on the same seeds instead
of playing it again (the plain demonstrator does not depend on the hold check's settings).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs.expert_v1 import ExpertV1Params, ScriptedDemonstratorV1

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "_shared"))

from paired_arms import DemonstratorTask, add_seed_arguments, seeds_of

from dpl_aug_env.rollout import run_episodes
from dpl_aug_env.stats import format_count as rate
from dpl_aug_env.stats import paired_success_test


def check_min_hold_height(value: float | None) -> float | None:
    """Return the hold check's height [m] as a float (None: no check), or raise ValueError.

    The height is above the pads' tips, in [-0.01, 0.03] m (the pads are 0.052 m long).
    """
    if value is None:
        return None
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if not (number and -0.01 <= value <= 0.03):
        raise ValueError(
            "min_hold_height must be None or a height above the pads' tips in "
            f"[-0.01, 0.03] m (the pads are 0.052 m long), got {value!r}"
        )
    return float(value)


class HoldCheck(ScriptedDemonstratorV1):
    """The v1 demonstrator that lets go of a garment lifted by the pads' very tips.

    Once the garment is lifted inside the drum, it checks that the cloth sits at least
    ``min_hold_height`` [m] above both pads' tips (the mean of each pad's contacts), as a
    person would who feels the cloth held by the very tips of the fingers; otherwise it lays
    the garment back down where it pinched it, lets go, backs off, waits and grasps again from
    where the cloth then lies (one of the ``max_attempts`` grasps). Takes the arguments of
    :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1` and ``min_hold_height``.
    """

    def __init__(self, env, min_hold_height: float, **kwargs) -> None:
        params = kwargs.pop("params", None) or ExpertV1Params()
        super().__init__(env, params=replace(params, lift_check=True), **kwargs)
        height = check_min_hold_height(min_hold_height)
        if height is None:
            raise ValueError("min_hold_height must be a height [m], got None")
        self.min_hold_height = height

    def lift_holds(self) -> bool:
        """Whether both pads hold cloth, at least ``min_hold_height`` above their tips."""
        if not super().lift_holds():
            return False
        left, right = self.env.garment_hold_heights()
        return min(float(left.mean()), float(right.mean())) >= self.min_hold_height


@dataclass(frozen=True)
class HoldCheckTask(DemonstratorTask):
    """One episode per seed of the demonstrator with ``min_hold_height`` [m] (picklable)."""

    min_hold_height: float | None = None

    def demonstrator(self, env: gym.Env, seed: int) -> ScriptedDemonstratorV1:
        """Build the episode's demonstrator (:class:`HoldCheck` when a height is set)."""
        if self.min_hold_height is None:
            return super().demonstrator(env, seed)
        return HoldCheck(env, self.min_hold_height, style="human", seed=seed)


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
        plain = run_episodes(HoldCheckTask(), seeds, workers=args.workers)
    checked = run_episodes(HoldCheckTask(min_hold_height=height), seeds, workers=args.workers)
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
