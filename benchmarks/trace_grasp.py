"""Print one episode of a policy step by step: where the pinch point is, and what the pads hold.

Usage::

    python benchmarks/trace_grasp.py --env dpl_aug_env/GarmentPickPlace-v1 --policy sarnn \
        --seed 5 --every 10

Every ``--every`` policy steps (100 ms each): simulated time [s], the pinch point (x, y, z) [m],
the measured gripper opening and its target [mm], whether the left and right pads touch the
garment, and the fraction of the cloth's vertices out of the drum. Reads the simulator's state
only; the policy runs as ``dpl-aug evaluate`` runs it (``make_policy``, ``run_episode``).
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.rollout import EpisodeObserver, Transition, make_policy, run_episode


class GraspTrace(EpisodeObserver):
    """Keep one row of the pinch point, the gripper and the pads' contacts per step."""

    def __init__(self) -> None:
        self.rows: list[str] = []

    def on_reset(self, env: gym.Env, obs, info) -> None:
        """Start a new trace."""
        self.rows = []

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        """Record this step's row."""
        base = env.unwrapped
        x, y, z = base.gripper_position()
        left, right = base.garment_contacts()
        self.rows.append(
            f"t={base.sim_time:5.1f} s  pinch=({x:.3f}, {y:.3f}, {z:.3f}) m  "
            f"opening={1000 * base.gripper_opening:5.1f} mm "
            f"(target {1000 * base.gripper_target:5.1f})  pads={int(left)}{int(right)}  "
            f"out_of_drum={transition.info['garment_out_of_drum']:.2f}"
        )


def main() -> None:
    """Run the episode and print every ``--every``-th row."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=DEFAULT_ENV_ID, metavar="ID")
    parser.add_argument("--policy", default="sarnn", choices=("sarnn", "expert", "expert-clean"))
    parser.add_argument("--checkpoint", help="SARNN checkpoint (default: the env's packaged one)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=10, help="print every N-th step")
    args = parser.parse_args()
    if args.every < 1:
        parser.error("--every must be >= 1")
    if args.checkpoint and args.policy != "sarnn":
        parser.error("--checkpoint is for --policy sarnn")
    env = gym.make(args.env, obs_mode="pixels" if args.policy == "sarnn" else "state")
    try:
        policy = make_policy(args.policy, env, seed=args.seed, checkpoint=args.checkpoint)
        trace = GraspTrace()
        outcome = run_episode(env, policy, args.seed, observers=[trace])
    finally:
        env.close()
    for row in trace.rows[:: args.every]:
        print(row)
    print(f"seed {args.seed}: {'success' if outcome.success else 'failure'}")


if __name__ == "__main__":
    main()
