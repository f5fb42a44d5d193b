"""Measure each physics setting of ``GarmentPickPlace-v1``: its speed-up over v0, its task.

Usage::

    python studies/physics_levers/run.py --seeds 20 --workers 2 \
        --json studies/physics_levers/results/physics_levers.json

For every setting: ``run_env_benchmark`` times v1 with that setting against v0 in the same
process on one control stream, v0's demonstrator's (``speedup_vs_v0``; every setting gets the
same stream), then the v1 demonstrator runs on seeds ``0 .. seeds-1`` with it (success with
its Wilson interval, episodes without arm-washer contact, and simulated seconds per wall second
of those episodes, whose ratio to the first setting's is the speed-up on the task itself). The
JSON is written after every setting; a rerun skips the settings it holds. The first setting,
v0's physics, is the reference of the ratios.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path

from dpl_aug_env._registration import V0_ENV_ID, V1_ENV_ID
from dpl_aug_env.envs.benchmark import run_env_benchmark
from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceConfig
from dpl_aug_env.envs.garment_pick_place_v1 import V1_CONFIG
from dpl_aug_env.evaluation import evaluate
from dpl_aug_env.stats import format_rate

SETTINGS = {
    "v0's physics (2.5 ms, noslip every step, no sleep)": GarmentPickPlaceConfig(),
    "noslip only in grasp": GarmentPickPlaceConfig(noslip_only_in_grasp=True),
    "noslip only in grasp + sleep at rest (v1)": V1_CONFIG,
    "v1 with a 5 ms step": replace(V1_CONFIG, physics_timestep=0.005),
}


RESULT = Path(__file__).parent / "results" / "physics_levers.json"
"""Where the measurements go (and are resumed from) by default."""


def main() -> None:
    """Measure the settings not yet in the JSON, then print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=40, help="demonstrator episodes per setting")
    parser.add_argument("--workers", type=int, default=2, help="processes running episodes")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats per env")
    parser.add_argument("--json", type=Path, default=RESULT)
    args = parser.parse_args()
    results = json.loads(args.json.read_text()) if args.json.exists() else {}
    for name, config in SETTINGS.items():
        if name in results:
            continue
        speed = run_env_benchmark(
            repeats=args.repeats, env_id=V1_ENV_ID, config=config, stream_env_id=V0_ENV_ID
        )
        start = time.perf_counter()
        evaluation = evaluate(
            "expert",
            episodes=args.seeds,
            env_id=V1_ENV_ID,
            env_kwargs={"obs_mode": "state", "config": config},
            workers=args.workers,
            progress=False,
        ).to_json()
        wall = time.perf_counter() - start
        simulated = sum(e["steps"] for e in evaluation["per_episode"]) * 0.1
        results[name] = {
            "config": {
                key: value
                for key, value in asdict(config).items()
                if key in ("physics_timestep", "noslip_only_in_grasp", "sleep_at_rest")
            },
            "speedup_vs_v0": speed["speedup_vs_v0"],
            "realtime_factor": speed["realtime_factor"],
            "v0_realtime_factor": speed["v0_realtime_factor"],
            "success_rate": evaluation["success_rate"],
            "success_ci95": evaluation["success_ci95"],
            "episodes": evaluation["episodes"],
            "episodes_without_arm_washer_contact": evaluation[
                "episodes_without_arm_washer_contact"
            ],
            "mean_task_time_s": evaluation["mean_task_time_s"],
            # The demonstrator's own episodes on v1 with this setting: simulated seconds per
            # wall second with all workers (the whole task, not the bench's fixed stream).
            "demonstrator_simulated_s": simulated,
            "demonstrator_wall_s": wall,
            "demonstrator_realtime_factor": simulated / wall,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    first = next(iter(results.values()))["demonstrator_realtime_factor"]
    print(
        "| setting | bench: speed-up vs v0 | demonstrator episodes: speed-up vs v0's physics "
        "| demonstrator success | without arm-washer contact |"
    )
    print("|---|---|---|---|---|")
    for name, row in results.items():
        low, high = row["success_ci95"]
        rate = format_rate(row["success_rate"], (low, high))
        free = f"{row['episodes_without_arm_washer_contact']}/{row['episodes']}"
        episodes = row["demonstrator_realtime_factor"] / first
        print(f"| {name} | {row['speedup_vs_v0']:.2f}x | {episodes:.2f}x | {rate} | {free} |")


if __name__ == "__main__":
    main()
