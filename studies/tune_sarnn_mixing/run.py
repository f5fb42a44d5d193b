"""Sweep SARNN's closed-loop joint input mixing on tuning seeds disjoint from the evaluation's.

``SARNNPolicy(joint_mix=m)`` feeds the model ``m * observed + (1 - m) * previous prediction``
(normalised joints). Each value runs the env's packaged checkpoint (v0's by default, the
20-demonstration model) at 1x on seeds 100-129 (the evaluation uses 0-49, the demonstrations
1000+), and the success rate and mean task time are reported per value.

Run from the repository's root::

    python studies/tune_sarnn_mixing/run.py \
        --json studies/tune_sarnn_mixing/results/tune_sarnn_mixing.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._registration import V0_ENV_ID
from dpl_aug_env.policies import SARNNPolicy
from dpl_aug_env.policies.factory import default_checkpoint_for
from dpl_aug_env.rollout import run_episode


def main() -> None:
    """Run the sweep and print one line per value."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mix", type=float, nargs="+", default=[1.0, 0.8, 0.5])
    parser.add_argument("--first-seed", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--env", default=V0_ENV_ID, help="registered env id (default: v0's)")
    parser.add_argument("--checkpoint", help="default: the env's packaged checkpoint")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    checkpoint = args.checkpoint or default_checkpoint_for(args.env)
    env = gym.make(args.env, obs_mode="pixels")
    rows = []
    try:
        for mix in args.mix:
            policy = SARNNPolicy(checkpoint, joint_mix=mix)
            results = [run_episode(env, policy, seed) for seed in seeds]
            times = [r.final_time_s for r in results if r.success]
            row = {
                "joint_mix": mix,
                "success_rate": float(np.mean([r.success for r in results])),
                "mean_task_time_s": float(np.mean(times)) if times else math.nan,
                "failed_seeds": [r.seed for r in results if not r.success],
            }
            rows.append(row)
            print(
                f"joint_mix {mix:g}: success {row['success_rate']:.0%}, task time "
                f"{row['mean_task_time_s']:.2f} s, failed {row['failed_seeds']}",
                flush=True,
            )
    finally:
        env.close()
    if args.json:
        out = {"seeds": seeds, "checkpoint": args.checkpoint, "rows": rows}
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
