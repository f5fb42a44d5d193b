"""How fast the v1 demonstrator's planned paths could go, with and without a person's jitter.

For each seed the v1 demonstrator plans its episode from the reset state (the plan before any
re-grasp), once in the ``human`` style (hesitations and a slow jitter of the targets) and once in
the ``clean`` style, and :func:`dpl_aug_env.retime.time_optimal_timing` times each plan's arm
path under the arm's velocity and acceleration limits. The speed-up over the plan's own duration
says how far a uniform speed-up of that path can go before a limit binds; the two styles show how
much of the bound is set by the jitter rather than by the task's motion.

Run from the repository's root (a few seconds per seed)::

    python studies/time_optimal_styles/run.py \
        --json studies/time_optimal_styles/results/time_optimal_styles.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import dpl_aug_env  # noqa: F401  (registers the envs; sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1
from dpl_aug_env.retime import time_optimal_timing
from dpl_aug_env.robot import N_ARM_JOINTS, arm_limits


def measure(seeds: list[int]) -> dict:
    """Speed-up bound per seed and style, with the styles' medians."""
    env = gym.make(V1_ENV_ID, obs_mode="state")
    limits = arm_limits()
    period = env.unwrapped.config.policy_period
    rows = []
    for seed in seeds:
        row: dict = {"seed": seed}
        for style in ("human", "clean"):
            env.reset(seed=seed)
            demonstrator = ScriptedDemonstratorV1(env, style=style, seed=seed)
            demonstrator.reset(seed=seed)
            timing = time_optimal_timing(
                demonstrator.plan[:, :N_ARM_JOINTS],
                period,
                limits.velocity_max,
                limits.acceleration_max,
            )
            row[style] = {
                "plan_s": timing.original_duration,
                "time_optimal_s": timing.duration,
                "speedup": timing.speedup,
            }
        rows.append(row)
    env.close()
    return {
        "env_id": V1_ENV_ID,
        "seeds": seeds,
        "per_seed": rows,
        "median_speedup": {
            style: float(np.median([row[style]["speedup"] for row in rows]))
            for style in ("human", "clean")
        },
    }


def main() -> None:
    """Parse the options, measure, print the medians and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=1000, help="first seed (demos: 1000)")
    parser.add_argument("--seeds", type=int, default=20, help="number of seeds")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    result = measure(list(range(args.first_seed, args.first_seed + args.seeds)))
    medians = result["median_speedup"]
    print(
        f"time-optimal speed-up of the planned arm path, median over {args.seeds} seeds: "
        f"human {medians['human']:.2f}x, clean {medians['clean']:.2f}x"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
