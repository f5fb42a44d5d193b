"""Print one episode of a policy step by step: where the pinch point is, and what the pads hold.

Usage::

    python studies/trace_grasp/run.py --env dpl_aug_env/GarmentPickPlace-v1 --policy sarnn \
        --seed 5 --every 10

Every ``--every`` policy steps (100 ms each): simulated time [s], the pinch point (x, y, z) [m],
the measured gripper opening and its target [mm], whether the left and right pads touch the
garment, and the fraction of the cloth's vertices out of the drum. With ``--contacts``, each
pad's contacts with the garment that carry force, in the pad's frame: where across the pad
(``x``, from its centre) and how high above its tip (``h``) [mm], how far the contact's normal
is turned from the closing axis (``n``, the cosine; 1: square to the pad's face), and its normal
and friction forces [N]. Reads the simulator's state only; the policy runs as ``dpl-aug
evaluate`` runs it (``make_policy``, ``run_episode``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._registration import DEFAULT_ENV_ID

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "_shared"))

from pads import set_pad_half_width

from dpl_aug_env.policies.factory import make_policy
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode

LEAST_FORCE = 0.05
"""Contacts with a smaller normal force [N] are left out of ``--contacts`` rows."""


def pad_contacts(env: gym.Env, pad: int) -> list[str]:
    """Describe ``pad``'s contacts with the garment that carry force, in the pad's frame."""
    import mujoco  # after dpl_aug_env, which sets MUJOCO_GL

    base = env.unwrapped
    m, d = base.model, base.data
    rotation = d.geom_xmat[pad].reshape(3, 3)
    force = np.zeros(6)
    described = set()
    for i in range(d.ncon):
        contact = d.contact[i]
        if pad not in contact.geom or base._garment_flex not in contact.flex:
            continue
        mujoco.mj_contactForce(m, d, i, force)
        if force[0] < LEAST_FORCE:
            continue
        local = (contact.pos - d.geom_xpos[pad]) @ rotation
        alignment = abs(float(contact.frame[:3] @ rotation[:, 1]))
        described.add(
            f"(x {1000 * local[0]:+.0f} h {1000 * (local[2] + m.geom_size[pad, 2]):+.1f} "
            f"n {alignment:.2f} N {force[0]:.1f} T {np.hypot(force[1], force[2]):.1f})"
        )
    return sorted(described)


class GraspTrace(EpisodeObserver):
    """Keep one row of the pinch point, the gripper and the pads' contacts per step."""

    def __init__(self, contacts: bool = False) -> None:
        self.rows: list[str] = []
        self.contacts = contacts

    def on_reset(self, env: gym.Env, obs, info) -> None:
        """Start a new trace."""
        self.rows = []

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Record this step's row."""
        base = env.unwrapped
        x, y, z = base.gripper_position()
        left, right = base.garment_contacts()
        row = (
            f"t={base.sim_time:5.1f} s  pinch=({x:.3f}, {y:.3f}, {z:.3f}) m  "
            f"opening={1000 * base.gripper_opening:5.1f} mm "
            f"(target {1000 * base.gripper_target:5.1f})  pads={int(left)}{int(right)}  "
            f"out_of_drum={transition.info['garment_out_of_drum']:.2f}"
        )
        if self.contacts:
            for side, pad in zip(("left", "right"), base.finger_pad_geoms, strict=True):
                row += f"\n    {side}: " + " ".join(pad_contacts(env, pad))
        self.rows.append(row)


def main() -> None:
    """Run the episode and print every ``--every``-th row."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=DEFAULT_ENV_ID, metavar="ID")
    parser.add_argument("--policy", default="sarnn", choices=("sarnn", "expert", "expert-clean"))
    parser.add_argument("--checkpoint", help="SARNN checkpoint (default: the env's packaged one)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=10, help="print every N-th step")
    parser.add_argument(
        "--contacts", action="store_true", help="also each pad's contacts with the garment"
    )
    parser.add_argument(
        "--pad-half-width",
        type=float,
        metavar="M",
        help="finger pads this half width across the fingers [m], changed in place as "
        "studies/grasp_physics' pad arms change them (v0's and v1's: 0.012)",
    )
    args = parser.parse_args()
    if args.every < 1:
        parser.error("--every must be >= 1")
    if args.checkpoint and args.policy != "sarnn":
        parser.error("--checkpoint is for --policy sarnn")
    if args.pad_half_width is not None and not 0.005 <= args.pad_half_width <= 0.05:
        parser.error("--pad-half-width must be in [0.005, 0.05] m")
    env = gym.make(args.env, obs_mode="pixels" if args.policy == "sarnn" else "state")
    if args.pad_half_width is not None:
        set_pad_half_width(env, args.pad_half_width)
    try:
        policy = make_policy(args.policy, env, seed=args.seed, checkpoint=args.checkpoint)
        trace = GraspTrace(contacts=args.contacts)
        outcome = run_episode(env, policy, args.seed, observers=[trace])
    finally:
        env.close()
    for row in trace.rows[:: args.every]:
        print(row)
    print(f"seed {args.seed}: {'success' if outcome.success else 'failure'}")


if __name__ == "__main__":
    main()
