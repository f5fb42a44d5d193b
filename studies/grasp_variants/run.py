"""Variants of the v1 demonstrator's grasp, against the tip holds that let the garment go.

On ``GarmentPickPlace-v1``, from the simulator's state. Usage::

    python studies/grasp_variants/run.py --variants plain,press,squeeze --seeds 50 \
        --first-seed 4000 --workers 2 --json PATH
    python studies/grasp_variants/run.py --variants pitch0 --reuse PATH --seeds 50 \
        --first-seed 4000 --workers 2 --json PATH

Each variant changes one thing of :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1`
(``human`` style, seeded like ``dpl-aug evaluate --policy expert``; :data:`VARIANTS`), through
its public :class:`~dpl_aug_env.envs.expert_v1.ExpertV1Params` (:data:`PARAMS`) or its pace;
``roll`` also reads the fold's ridge at every pinch (:class:`RidgeRoll`). Per episode: success,
stage, task time [s], grasps, failed checks, the largest inverse-kinematics error [m] and, every
time the garment has been lifted inside the drum, the hold height [mm]: the lower of the two
pads' mean contact heights above their tips
(:meth:`~dpl_aug_env.envs.garment_pick_place.GarmentPickPlaceEnv.garment_hold_heights`), None
when a pad does not touch the garment (``HoldRecorder``, ``studies/_shared/paired_arms.py``).
Nothing
is re-planned on it. The summary gives per variant the success (Wilson 95 %), the first lift's
holds lower than 0.5 mm (the holds at the tips that fail: every failure of the plain
demonstrator on seeds 4000-4049 that got as far lifted the garment at 3 mm or less) with their
Wilson interval, the median first hold, and the exact McNemar test against ``plain`` on the same
seeds when both ran.

``--reuse PATH`` keeps the variants of an earlier JSON of this script on the same seeds and runs
only the ones it lacks.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env.envs.expert_v1 import DemonstratorPace, ExpertV1Params

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "_shared"))

from paired_arms import (
    DemonstratorTask,
    HoldRecorder,
    add_seed_arguments,
    play_arms,
    report_arms,
    summarise_holds,
)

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

PARAMS = {
    "plain": ExpertV1Params(),
    "press": ExpertV1Params(pinch_depth=0.03, lowest_pinch=0.002),
    "squeeze": ExpertV1Params(squeeze_depth=0.008),
    "roll": ExpertV1Params(),
    "pitch3": ExpertV1Params(grasp_pitch=0.3),
    "pitch0": ExpertV1Params(grasp_pitch=0.0),
    "lift20": ExpertV1Params(lift_height=0.20),
    "slowclose": ExpertV1Params(),
    "light": ExpertV1Params(lowest_pinch=0.010),
    "hover": ExpertV1Params(lowest_pinch=0.014),
    "turn": ExpertV1Params(carry_roll=np.pi / 2),
}
"""Each variant's grasp parameters (``roll`` sets its ``grasp_roll`` per pinch)."""
PACES = {"slowclose": DemonstratorPace(gripper_time=1.6)}
"""The variants that change the pace: the fingers close (and open) in 1.6 s, not 0.8."""


def ridge_roll(vertices: np.ndarray, point: np.ndarray) -> float:
    """Wrist angle [rad] that puts the closing axis along the minor axis of the fold's top.

    Parameters
    ----------
    vertices : numpy.ndarray
        The garment's vertices (n, 3) [m].
    point : numpy.ndarray
        The pinch point (3,) [m].

    Returns
    -------
    float
        In [-0.9, 0.9]; 0 when the cloth's top within 5 cm of the pinch is not elongated.
    """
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


class RidgeRoll(HoldRecorder):
    """The hold-recording demonstrator that turns the wrist across the fold's ridge per pinch."""

    def pinch_point(self, vertices: np.ndarray) -> np.ndarray:
        """Choose the plain pinch point; set the grasp's roll from the ridge around it."""
        point = super().pinch_point(vertices)
        self.params = replace(self.params, grasp_roll=ridge_roll(vertices, point))
        return point


@dataclass(frozen=True)
class VariantTask(DemonstratorTask):
    """One episode per seed of the demonstrator with ``variant`` (picklable)."""

    variant: str = "plain"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}: use one of {', '.join(VARIANTS)}")

    def demonstrator(self, env: gym.Env, seed: int) -> HoldRecorder:
        """Build the episode's demonstrator with the variant's parameters and pace."""
        kind = RidgeRoll if self.variant == "roll" else HoldRecorder
        return kind(env, style="human", seed=seed, params=PARAMS[self.variant],
                    pace=PACES.get(self.variant))  # fmt: skip


def task_of(name: str) -> VariantTask:
    """Build the episode task of the variant ``name``."""
    return VariantTask(record_holds=True, variant=name)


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
    arms = play_arms(parser, args, "variants", VARIANTS, task_of)
    plain = arms.get("plain")
    summary = {
        name: {
            "change": VARIANTS[name],
            **summarise_holds(episodes, None if name == "plain" else plain),
        }
        for name, episodes in arms.items()
    }
    report_arms(args, start, summary, arms)


if __name__ == "__main__":
    main()
