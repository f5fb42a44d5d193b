"""Where a policy holds the garment on the finger pads of ``GarmentPickPlace-v1``, and slips.

Usage::

    python studies/grasp_hold/run.py --policy expert --seeds 100 --first-seed 100 --json PATH
    python studies/grasp_hold/run.py --policy sarnn --seeds 20 --json PATH
    python studies/grasp_hold/run.py --policy sarnn --smoother mpc --seeds 50 --first-seed 100

Per episode, from the simulator's contacts on every policy step:

- ``hold_height_mm``: where the cloth touches the left pad while the garment is held inside the
  drum, as the height of the contact points above the pad's tip in the pad's frame [mm], averaged
  over those steps (negative: below the tip, the cloth hangs from the tip's edge; positive:
  between the pads' faces);
- ``lowest_hold_mm``: the lowest such height while the garment is held outside the drum;
- ``slips``: the steps on which the pads lose the garment while the gripper is commanded closed
  (a slip, not a release), each with the pinch point's position [m], whether it was outside the
  drum (``x`` below the drum's mouth) and whether over the basket's floor;
- ``success`` and ``stage`` (:data:`dpl_aug_env.evaluation.STAGES`).

The summary counts the episodes whose garment slipped outside the drum (and of those, over the
basket: from there it still lands in the basket at times, or drapes over its rim) and the
failures, split by the hold height inside the drum. ``--summarise PATH`` recomputes the summary
of an earlier JSON (e.g. at another ``--split-mm``) without running episodes. The scripted
demonstrator runs without the camera (``obs_mode="state"``), the SARNN with it. ``--smoother
NAME`` runs the episodes at 1x through :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`
(:meth:`dpl_aug_env.playback.Playback.resolve`: for ``mpc`` the policy's 5-step reference).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from scipy.stats import fisher_exact

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs import scene
from dpl_aug_env.envs.expert_v1 import HELD_OPENING
from dpl_aug_env.evaluation import StageObserver
from dpl_aug_env.playback import Playback
from dpl_aug_env.policies.factory import make_policy
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode
from dpl_aug_env.stats import format_count as rate

OUTSIDE_X = scene.DRUM_X_RANGE[0] - 0.03
"""Pinch points at smaller ``x`` are outside the drum [m] (its mouth is at 0.40 m)."""


class HoldObserver(EpisodeObserver):
    """Record the left pad's contacts with the garment, in the pad's frame, on every step."""

    def on_reset(self, env: gym.Env, obs, info) -> None:
        """Start empty."""
        self.inside: list[float] = []
        self.outside: list[float] = []
        self.slips: list[dict] = []
        self._held = False

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Record this step's hold height, or a slip if the hold was lost with the gripper shut."""
        base = env.unwrapped
        held = all(base.garment_contacts()) and base.gripper_opening > HELD_OPENING
        pinch = base.gripper_position()
        if held:
            heights = base.garment_hold_heights()[0] * 1000.0
            if heights.size:
                inside = pinch[0] >= OUTSIDE_X
                (self.inside if inside else self.outside).append(float(heights.mean()))
        elif self._held and base.gripper_target < HELD_OPENING:
            offset = np.abs(pinch[:2] - base.basket_centre[:2])
            self.slips.append(
                {
                    "step": transition.step,
                    "pinch_m": [round(float(v), 4) for v in pinch],
                    "outside_drum": bool(pinch[0] < OUTSIDE_X),
                    "over_basket": bool((offset < base.basket_inner_half_size[:2]).all()),
                }
            )
        self._held = held


def _episode(env: gym.Env, policy_name: str, checkpoint: str | None, seed: int) -> dict:
    policy = make_policy(policy_name, env, seed=seed, checkpoint=checkpoint)
    hold = HoldObserver()
    stage = StageObserver(env.unwrapped.config.success_fraction)
    outcome = run_episode(env, policy, seed, observers=[hold, stage])
    return {
        "seed": seed,
        "success": outcome.success,
        "stage": stage.stage(outcome.success),
        "hold_height_mm": round(float(np.mean(hold.inside)), 2) if hold.inside else None,
        "lowest_hold_mm": round(float(np.min(hold.outside)), 2) if hold.outside else None,
        "slips": hold.slips,
    }


def _slipped(episode: dict, over_basket: bool | None = None) -> bool:
    """Whether the garment slipped outside the drum (only over the basket, or only not, if set)."""
    return any(
        slip["outside_drum"] and (over_basket is None or slip["over_basket"] == over_basket)
        for slip in episode["slips"]
    )


def summarise(episodes: list[dict], split_mm: float) -> dict:
    """Count slips and failures, overall and by the hold height; Fisher's exact test of the split.

    ``failed_split_fisher_p`` is the two-sided p-value of failures below against above the split
    (None when one side is empty).
    """
    carried = [e for e in episodes if e["lowest_hold_mm"] is not None]
    measured = [e for e in carried if e["hold_height_mm"] is not None]
    low = [e for e in measured if e["hold_height_mm"] < split_mm]
    high = [e for e in measured if e["hold_height_mm"] >= split_mm]
    return {
        "episodes": len(episodes),
        "success": rate([e["success"] for e in episodes]),
        "carried_out_of_drum": len(carried),
        "slipped_outside_drum": rate([_slipped(e) for e in carried]),
        "slipped_over_basket": rate([_slipped(e, over_basket=True) for e in carried]),
        "slipped_before_basket": rate([_slipped(e, over_basket=False) for e in carried]),
        "split_mm": split_mm,
        "held_below_split": rate([True] * len(low) + [False] * len(high)),
        "slipped_held_below_split": rate([_slipped(e) for e in low]),
        "slipped_held_above_split": rate([_slipped(e) for e in high]),
        "failed_held_below_split": rate([not e["success"] for e in low]),
        "failed_held_above_split": rate([not e["success"] for e in high]),
        "failed_split_fisher_p": _fisher_p(low, high),
    }


def _fisher_p(low: list[dict], high: list[dict]) -> float | None:
    if not low or not high:
        return None
    table = [[sum(not e["success"] for e in side), sum(e["success"] for e in side)]
             for side in (low, high)]  # fmt: skip
    return float(fisher_exact(table).pvalue)


def main() -> None:
    """Run the episodes, print the summary and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", choices=("expert", "expert-clean", "sarnn"), default="expert")
    parser.add_argument("--checkpoint", help="SARNN weights (default: the packaged one)")
    parser.add_argument("--seeds", type=int, default=20, help="episodes")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument(
        "--split-mm", type=float, default=0.0, help="hold height splitting the summary [mm]"
    )
    parser.add_argument(
        "--smoother", help="run at 1x through SpeedSmoothingWrapper with this smoother"
    )
    parser.add_argument("--json", metavar="PATH")
    parser.add_argument("--summarise", metavar="PATH", help="rewrite the summary of this JSON")
    args = parser.parse_args()
    if args.summarise:
        path = Path(args.summarise)
        try:
            result = json.loads(path.read_text())
            episodes = result["per_episode"]
        except (OSError, ValueError, KeyError, TypeError) as error:
            parser.error(f"--summarise {path}: not a JSON written by this script ({error!r})")
        result["summary"] = summarise(episodes, args.split_mm)
        write_json(path, result)
        print(json.dumps(result["summary"], indent=2))
        return
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    obs_mode = "pixels" if args.policy == "sarnn" else "state"
    try:
        smoothing = Playback.resolve(1.0, args.smoother)
    except ValueError as error:
        parser.error(str(error))
    env = gym.make(V1_ENV_ID, obs_mode=obs_mode)
    if smoothing is not None:
        env = smoothing.wrap(env)
    start = time.perf_counter()
    episodes = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        episode = _episode(env, args.policy, args.checkpoint, seed)
        episodes.append(episode)
        print(
            f"seed {seed}: {'success' if episode['success'] else episode['stage']}, "
            f"hold {episode['hold_height_mm']} mm, lowest outside {episode['lowest_hold_mm']} mm, "
            f"{len(episode['slips'])} slip(s)",
            flush=True,
        )
    env.close()
    summary = summarise(episodes, args.split_mm)
    print(json.dumps(summary, indent=2))
    if args.json:
        write_json(args.json, payload(args, start, summary, episodes, smoother=args.smoother))


def payload(
    args: argparse.Namespace, start: float, summary: dict, episodes: list[dict], **settings
) -> dict:
    """Return the JSON of a run: env, policy, checkpoint, ``settings``, first seed, wall [s]."""
    return {
        "env_id": V1_ENV_ID,
        "policy": args.policy,
        "checkpoint": args.checkpoint,
        **settings,
        "first_seed": args.first_seed,
        "wall_s": round(time.perf_counter() - start, 1),
        "summary": summary,
        "per_episode": episodes,
    }


if __name__ == "__main__":
    main()
