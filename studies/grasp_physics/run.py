"""The v1 demonstrator under changes of the grasp's physics, against the holds that let go.

On ``GarmentPickPlace-v1``, from the simulator's state. Usage::

    python studies/grasp_physics/run.py --arms v1,grip20 --seeds 100 --first-seed 4000 \
        --workers 2 --json PATH
    python studies/grasp_physics/run.py --arms friction2 --reuse PATH --seeds 100 \
        --first-seed 4000 --workers 2 --json PATH

``studies/grasp_variants`` changes the demonstrator's motion and leaves the physics; this
script leaves the motion (the plain demonstrator, which records the hold after each lift inside
the drum: ``HoldRecorder`` in ``studies/_shared/paired_arms.py``) and changes one property of the
compiled model in place after ``gym.make`` (:data:`ARMS`): the gripper's force limit, the
finger pads' friction or width, or the cloth's contact radius (its half thickness; set through
the env's ``config``). None of these is a registered env: the figures say what a task version
with that physics would give the demonstrator. Per arm: success (Wilson 95 %), the first lift's
holds lower than 0.5 mm above a pad's tip, the median first hold, the failures, and the exact
McNemar test against ``v1`` on the same seeds when both ran. ``--reuse PATH`` keeps the arms of
an earlier JSON of this script on the same seeds and runs only the ones it lacks.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import gymnasium as gym

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs.garment_pick_place_v1 import V1_CONFIG

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "_shared"))

from pads import set_pad_half_width
from paired_arms import (
    DemonstratorTask,
    add_seed_arguments,
    play_arms,
    report_arms,
    summarise_holds,
)

V1_GRIP_FORCE = 8.0
"""v1's gripper force limit (``robot.xml``, the ``gripper`` actuator's ``forcerange``) [N]."""
V1_PAD_FRICTION = 1.2
"""v1's sliding friction of the finger pads (``robot.xml``, class ``finger_pad``)."""
V1_PAD_HALF_WIDTH = 0.012
"""v1's half width of a finger pad across the fingers (``robot.xml``, the pads' x size) [m]."""


@dataclass(frozen=True)
class Physics:
    """One arm's grasp physics.

    Attributes
    ----------
    grip_force : float
        Largest force the gripper's position actuator applies [N].
    pad_friction : float
        Sliding friction coefficient of both finger pads (a contact takes the larger of its two
        geoms' coefficients: the cloth's is 0.3).
    cloth_radius : float
        Contact radius of the cloth's vertices, its half thickness [m].
    pad_half_width : float
        Half width of each finger pad across the fingers, along the hand's x axis [m] (the
        pads' depth and length, and so the pinch point, stay v1's).
    cloth_resolution : int
        Vertices per side of the cloth (v1: 9, 27.5 mm apart on the 22 cm garment).
    pad_rolling : float or None
        Rolling friction of the finger pads [m], with ``condim`` 6 on them; None: v1's ``condim``
        4 (sliding and torsional friction only).
    """

    grip_force: float = V1_GRIP_FORCE
    pad_friction: float = V1_PAD_FRICTION
    cloth_radius: float = V1_CONFIG.garment.radius
    pad_half_width: float = V1_PAD_HALF_WIDTH
    cloth_resolution: int = V1_CONFIG.garment.resolution
    pad_rolling: float | None = None


ARMS = {
    "v1": ("v1's physics", Physics()),
    "grip20": ("the gripper squeezes with up to 20 N (not 8)", Physics(grip_force=20.0)),
    "grip40": ("the gripper squeezes with up to 40 N (not 8)", Physics(grip_force=40.0)),
    "friction2": ("finger pads' friction 2.0 (not 1.2)", Physics(pad_friction=2.0)),
    "radius4": ("the cloth 8 mm thick in contact (vertex radius 4 mm, not 6.5)",
                Physics(cloth_radius=0.004)),
    "wide40": ("finger pads 40 mm wide across the fingers (not 24)",
               Physics(pad_half_width=0.020)),
    "roll": ("finger pads that resist rolling too: condim 6, rolling friction 0.01 m (v1: "
             "condim 4, none)", Physics(pad_rolling=0.01)),
    "fine13": ("a finer cloth: 13 x 13 vertices 18 mm apart (not 9 x 9, 27.5 mm), 9 mm thick "
               "in contact (not 13)", Physics(cloth_resolution=13, cloth_radius=0.0045)),
}  # fmt: skip
"""Each arm's description and physics, by name."""


@dataclass(frozen=True)
class PhysicsTask(DemonstratorTask):
    """One episode per seed of the plain demonstrator in v1 with ``physics`` (picklable)."""

    physics: Physics = Physics()

    def make_env(self) -> gym.Env:
        """Build the v1 env without the camera, its grasp physics changed in place."""
        garment = replace(V1_CONFIG.garment, radius=self.physics.cloth_radius,
                          resolution=self.physics.cloth_resolution)  # fmt: skip
        config = replace(V1_CONFIG, garment=garment)
        env = gym.make(V1_ENV_ID, obs_mode="state", config=config)
        base = env.unwrapped
        for pad in base.finger_pad_geoms:
            base.model.geom_friction[pad, 0] = self.physics.pad_friction
            if self.physics.pad_rolling is not None:
                base.model.geom_condim[pad] = 6
                base.model.geom_friction[pad, 2] = self.physics.pad_rolling
        set_pad_half_width(env, self.physics.pad_half_width)
        actuator = base.model.actuator("gripper").id
        base.model.actuator_forcerange[actuator] = (-self.physics.grip_force,
                                                    self.physics.grip_force)  # fmt: skip
        return env

    def env_key(self) -> str:
        """Identify the env and its physics."""
        return f"{V1_ENV_ID} state {self.physics}"


def main() -> None:
    """Run the arms, print the summary and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--arms", default="v1,grip20", help=f"comma-separated, of {', '.join(ARMS)}"
    )
    add_seed_arguments(parser, 4000, "episodes per arm")
    parser.add_argument("--reuse", metavar="PATH", help="keep the arms of this earlier JSON")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    start = time.perf_counter()
    arms = play_arms(
        parser,
        args,
        "arms",
        ARMS,
        lambda name: PhysicsTask(record_holds=True, physics=ARMS[name][1]),
    )
    v1 = arms.get("v1")
    summary = {
        name: {
            "change": ARMS[name][0],
            "physics": vars(ARMS[name][1]),
            **summarise_holds(episodes, None if name == "v1" else v1),
        }
        for name, episodes in arms.items()
    }
    report_arms(args, start, summary, arms)


if __name__ == "__main__":
    main()
