"""Variants of the v1 demonstrator's grasp, against the tip holds that let the garment go.

On ``GarmentPickPlace-v1``, from the simulator's state. Usage::

    python benchmarks/grasp_variants.py --variants plain,press,squeeze --seeds 50 \
        --first-seed 4000 --workers 2 --json PATH
    python benchmarks/grasp_variants.py --variants pitch0 --reuse PATH --seeds 50 \
        --first-seed 4000 --workers 2 --json PATH

Each variant changes one thing of :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1`
(``human`` style, seeded like ``dpl-aug evaluate --policy expert``; :data:`VARIANTS`). Per
episode: success, stage, task time [s], grasps, failed checks, the largest inverse-kinematics
error [m] and, every time the garment has been lifted inside the drum (the pose where the hold
check of ``min_hold_height`` would read it), the hold height [mm]: the lower of the two pads'
mean contact heights above their tips
(:meth:`~dpl_aug_env.envs.garment_pick_place.GarmentPickPlaceEnv.garment_hold_heights`), None
when a pad does not touch the garment. Nothing is re-planned on it. The summary gives per
variant the success (Wilson 95 %), the first lift's holds lower than 0.5 mm (the holds at the
tips that fail: every failure of the plain demonstrator on seeds 4000-4049 that got as far
lifted the garment at 3 mm or less) with their Wilson interval, the median first hold, and the
exact McNemar test against ``plain`` on the same seeds when both ran.

``--reuse PATH`` keeps the variants of an earlier JSON of this script on the same seeds and runs
only the ones it lacks.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
from grasp_hold import add_seed_arguments, rate, seeds_of
from hold_check import DemonstratorTask

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs import expert_v1, scene
from dpl_aug_env.envs.expert import _pitch
from dpl_aug_env.envs.expert_v1 import GRASP_ROTATION, PINCH_CLEARANCE, ScriptedDemonstratorV1
from dpl_aug_env.envs.path_ik import PoseTarget
from dpl_aug_env.rollout import run_episodes
from dpl_aug_env.stats import paired_success_test

VARIANTS = {
    "plain": "the demonstrator as it records the demonstrations",
    "press": "the pinch point 30 mm below the fold's top (not 20), down to 2 mm above the drum's "
    "floor (not 6): the pads pressed harder into the cloth",
    "squeeze": "the hand goes 8 mm further down while the fingers close",
    "roll": "the wrist turns the closing axis across the ridge of the fold (when the cloth's top "
    "within 5 cm of the pinch is elongated, at most 0.9 rad)",
    "pitch3": "fingers 0.3 rad forward at the garment (not 0.5)",
    "pitch0": "fingers straight down at the garment",
    "lift20": "the garment lifted 20 cm inside the drum before it is carried out (not 14)",
    "slowclose": "the fingers close in 1.6 s (not 0.8)",
    "light": "the pinch point no lower than 10 mm above the drum's floor (not 6): on a lying "
    "layer the pads press less into the cloth",
    "hover": "the pinch point no lower than 14 mm above the drum's floor (not 6): on a lying "
    "layer the fingertips close at about its top",
    "turn": "out of the door and up over its rim the hand is turned a quarter turn about the "
    "fingers: the closing axis tilts 52 degrees from the horizontal, so the lower pad bears "
    "most of the garment's weight instead of the pads' friction",
}
"""What each variant changes, by name."""
QUARTER_TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""A quarter turn about the pinch site's z axis (the fingers)."""
OUT_OF_DOOR_ROTATION = _pitch(-0.9)
"""The plain demonstrator's orientation of the pinch site out of the door and over its rim."""
LOWEST_PINCH = {"light": 0.010, "hover": 0.014}
"""Lowest pinch point above the drum's floor of the variants that press less [m] (plain: 6 mm)."""
TIP_HOLD_MM = 0.5
"""A first hold lower than this above either pad's tip counts as a hold at the tips [mm]."""


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _with_target(move: expert_v1._Move, target: PoseTarget) -> expert_v1._Move:
    return replace(move, target=target)


class VariantDemonstrator(ScriptedDemonstratorV1):
    """The v1 demonstrator with one grasp variant; records the hold after each lift."""

    def __init__(self, env, variant: str, **kwargs) -> None:
        super().__init__(env, **kwargs)
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}: use one of {', '.join(VARIANTS)}")
        self.variant = variant
        self.holds: list[float | None] = []
        self._roll = 0.0
        if variant == "slowclose":
            self.pace = replace(self.pace, gripper_time=1.6)

    def pinch_point(self, vertices: np.ndarray) -> np.ndarray:
        """Choose the plain pinch point (lower for ``press``); for ``roll``, read the ridge."""
        point = super().pinch_point(vertices)
        if self.variant == "press":
            floor = float(scene.drum_floor_height(point[1]))
            top = point[2] + expert_v1.PINCH_DEPTH
            point[2] = max(floor + 0.002, top - 0.03)
        elif self.variant in LOWEST_PINCH:
            floor = float(scene.drum_floor_height(point[1]))
            point[2] = max(point[2], floor + LOWEST_PINCH[self.variant])
        self._roll = self._ridge_roll(vertices, point) if self.variant == "roll" else 0.0
        return point

    @staticmethod
    def _ridge_roll(vertices: np.ndarray, point: np.ndarray) -> float:
        """Wrist angle [rad] that puts the closing axis along the minor axis of the fold's top."""
        near = vertices[np.linalg.norm(vertices[:, :2] - point[:2], axis=1) < 0.05]
        top = near[near[:, 2] > near[:, 2].max() - 0.012]
        if len(top) < 4:
            return 0.0
        xy = top[:, :2] - top[:, :2].mean(axis=0)
        spread, axes = np.linalg.eigh(xy.T @ xy)
        if spread[1] <= 2.0 * spread[0]:
            return 0.0
        minor = axes[:, 0]
        # The hand's y axis (the closing axis) in the world's xy plane after a turn t about the
        # fingers (pitched 0.5 rad): (-cos(0.5) sin t, cos t).
        angle = np.arctan2(-minor[0] / 0.88, minor[1])
        angle = (angle + np.pi / 2) % np.pi - np.pi / 2
        return float(np.clip(angle, -0.9, 0.9))

    def _moves(self, pinch: np.ndarray, from_outside: bool) -> list[expert_v1._Move]:
        moves = super()._moves(pinch, from_outside)
        rotation = None
        if self.variant in ("pitch3", "pitch0"):
            rotation = _pitch(-0.3 if self.variant == "pitch3" else 0.0)
        elif self._roll:
            rotation = GRASP_ROTATION @ _yaw(self._roll)
        out = []
        for move in moves:
            target = move.target
            at_garment = (
                target is not None
                and target.rotation is not None
                and np.allclose(target.rotation, GRASP_ROTATION)
            )
            if rotation is not None and at_garment:
                move = _with_target(move, PoseTarget(target.position, rotation=rotation))
            out_of_door = (
                target is not None
                and target.rotation is not None
                and np.allclose(target.rotation, OUT_OF_DOOR_ROTATION)
            )
            if self.variant == "turn" and out_of_door:
                turned = PoseTarget(target.position, rotation=OUT_OF_DOOR_ROTATION @ QUARTER_TURN,
                                    orientation_cost=target.orientation_cost)  # fmt: skip
                move = _with_target(move, turned)
            if self.variant == "squeeze" and move.target is None and move.check == "grasp":
                above = out[-1].target
                x, y, z = above.position
                low = PoseTarget((x, y, z - 0.008), rotation=above.rotation)
                move = replace(move, target=low, careful=True, clearance=PINCH_CLEARANCE)
            out.append(move)
        lift = next(i for i, m in enumerate(out) if m.carry and m.check is None and m.target)
        move = out[lift]
        if self.variant == "lift20":
            x, y, z = move.target.position
            move = _with_target(move, PoseTarget((x, y, z + 0.06), rotation=move.target.rotation))
        out[lift] = replace(move, check="hold")
        return out

    def _check(self, name: str) -> None:
        if name != "hold":
            super()._check(name)
            return
        left, right = self.env.garment_hold_heights()
        if len(left) and len(right):
            self.holds.append(round(1000 * min(float(left.mean()), float(right.mean())), 2))
        else:
            self.holds.append(None)


@dataclass(frozen=True)
class VariantTask(DemonstratorTask):
    """One episode per seed of the demonstrator with ``variant`` (picklable)."""

    variant: str = "plain"

    def demonstrator(self, env: gym.Env, seed: int) -> VariantDemonstrator:
        """Build the episode's demonstrator with the variant."""
        return VariantDemonstrator(env, self.variant, style="human", seed=seed)

    def details(self, demonstrator: VariantDemonstrator) -> dict:
        """Record the holds after each lift [mm] and the largest inverse-kinematics error [m]."""
        errors = demonstrator.ik_errors
        return {
            "holds_mm": demonstrator.holds,
            "ik_error_max_m": round(max(errors), 4) if errors else None,
        }


def summarise(episodes: list[dict], plain: list[dict] | None) -> dict:
    """Success, tip holds at the first lift, median first hold; McNemar against ``plain``."""
    first = [e["holds_mm"][0] for e in episodes if e["holds_mm"] and e["holds_mm"][0] is not None]
    summary = {
        "episodes": len(episodes),
        "success": rate([e["success"] for e in episodes]),
        "first_holds_below_tip_mm": rate([h < TIP_HOLD_MM for h in first]),
        "median_first_hold_mm": round(float(np.median(first)), 2) if first else None,
        "failures": [
            (e["seed"], e["stage"], e["holds_mm"][:1]) for e in episodes if not e["success"]
        ],
    }
    if plain is not None:
        summary["against_plain"] = paired_success_test(
            [e["success"] for e in plain], [e["success"] for e in episodes]
        )
    return summary


def play_arms(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    names_option: str,
    known: Mapping[str, Any],
    task_of: Callable[[str], Any],
) -> dict[str, list[dict]]:
    """Run the arms named by ``names_option`` (``--variants``, ``--arms``) that ``--reuse`` lacks.

    ``known`` holds the valid names; ``task_of(name)`` builds an arm's picklable episode task.
    Returns every arm's episodes by name (those reused first), in the order of ``args.seeds``.
    """
    seeds = seeds_of(parser, args)
    flag = "--" + names_option
    names = [name for name in getattr(args, names_option).split(",") if name]
    unknown = [name for name in names if name not in known]
    if unknown or not names:
        parser.error(f"{flag}: unknown {unknown}; use some of {', '.join(known)}")
    arms: dict[str, list[dict]] = {}
    if args.reuse:
        try:
            with open(args.reuse) as file:
                arms = json.load(file)["per_episode"]
        except (OSError, ValueError, KeyError, TypeError) as error:
            parser.error(f"--reuse {args.reuse}: not a JSON of this script ({error!r})")
        for name, episodes in arms.items():
            if name not in known or [e["seed"] for e in episodes] != list(seeds):
                parser.error(f"--reuse {args.reuse}: {name!r} is not one of {flag} on {seeds}")
    for name in names:
        if name not in arms:
            arms[name] = run_episodes(task_of(name), seeds, workers=args.workers)
            print(f"{name}: {rate([e['success'] for e in arms[name]])}", flush=True)
    return arms


def report_arms(
    args: argparse.Namespace, start: float, summary: dict, arms: dict[str, list[dict]]
) -> None:
    """Print ``summary``; with ``--json``, write it, every arm's episodes and the wall time."""
    print(json.dumps(summary, indent=2))
    if args.json:
        write_json(
            args.json,
            {
                "env_id": V1_ENV_ID,
                "policy": "expert",
                "first_seed": args.first_seed,
                "reused_from": args.reuse,
                "wall_s": round(time.perf_counter() - start, 1),
                "summary": summary,
                "per_episode": arms,
            },
        )


def main() -> None:
    """Run the variants, print the summary and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants", default="plain,press,squeeze",
        help=f"comma-separated, of {', '.join(VARIANTS)}",
    )  # fmt: skip
    add_seed_arguments(parser, 4000, "episodes per variant")
    parser.add_argument("--reuse", metavar="PATH", help="keep the variants of this earlier JSON")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    start = time.perf_counter()
    arms = play_arms(parser, args, "variants", VARIANTS, lambda name: VariantTask(variant=name))
    plain = arms.get("plain")
    summary = {
        name: {"change": VARIANTS[name], **summarise(episodes, None if name == "plain" else plain)}
        for name, episodes in arms.items()
    }
    report_arms(args, start, summary, arms)


if __name__ == "__main__":
    main()
