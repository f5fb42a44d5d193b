"""Sweep the MPC weights S, Q, R1, R2 on the scripted demonstrator at 2x, against linear.

The sweep runs on tuning seeds (100-104 by default) disjoint from the seeds of Table I (0-19),
so the table reports the chosen weights on episodes they were not tuned on. Each candidate runs
the Table I protocol (:mod:`dpl_aug_env.table1`) with the MPC on all 8 joints and a 5-waypoint
preview. The selection rule: among candidates with a success rate no lower than linear's and at
most 3 % less mean |v|, take the one with the largest cut in mean |a|.

Run from the repository's root::

    .venv/bin/python benchmarks/tune_mpc_weights.py --json results/tune_mpc_weights.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env.rollout import make_policy
from dpl_aug_env.table1 import Condition, reductions, run_condition


def candidates() -> list[dict]:
    """Return the weight sets to try: R1 over two decades, then S, Q, R2 around R1 = 1 and 3."""
    rows = [{"R1": r1} for r1 in (0.1, 0.3, 1.0, 3.0, 10.0)]
    for r1 in (1.0, 3.0):
        rows += [
            {"R1": r1, "S": (1e4, 0.1), "Q": (1e4, 0.1)},
            {"R1": r1, "S": (1e4, 10.0), "Q": (1e4, 10.0)},
            {"R1": r1, "S": (3e3, 1.0), "Q": (3e3, 1.0)},
            {"R1": r1, "S": (3e4, 1.0), "Q": (3e4, 1.0)},
            {"R1": r1, "R2": 1e-2},
        ]
    return rows


def main() -> None:
    """Run the sweep and print a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--preview", type=int, default=5)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    def policy(env, seed):
        return make_policy("expert", env, seed=seed)

    def run(condition: Condition) -> dict:
        row = run_condition(condition, args.seeds, policy, preview=args.preview)["row"]
        print(f"  {condition.label} {condition.options}: done", flush=True)
        return row

    linear = run(Condition("linear", args.speed))
    results = []
    for options in candidates():
        row = run(Condition("mpc", args.speed, options=options))
        change = reductions([linear, row], args.speed)[row["label"]]
        results.append({"options": options, "row": row, "change": change})

    def admissible(entry: dict) -> bool:
        return entry["change"]["vel"] >= -0.03 and entry["change"]["success_delta"] >= 0

    chosen = min((e for e in results if admissible(e)), key=lambda e: e["change"]["acc"])
    print("| S | Q | R1 | R2 | |v| | |a| | |j| | success | tracking RMSE [rad] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for entry in results:
        weights = {"S": (1e4, 1.0), "Q": (1e4, 1.0), "R2": 1e-4, **entry["options"]}
        change, row = entry["change"], entry["row"]
        mark = " **chosen**" if entry is chosen else ""
        print(
            f"| {weights['S']} | {weights['Q']} | {weights['R1']} | {weights['R2']} | "
            f"{100 * change['vel']:+.1f} % | {100 * change['acc']:+.1f} % | "
            f"{100 * change['jerk']:+.1f} % | {row['success_rate']:.0%} | "
            f"{row['tracking_rmse']:.4f}{mark} |"
        )
    print(f"linear {args.speed:g}x: success {linear['success_rate']:.0%}")
    print(f"chosen: {chosen['options']}")
    if args.json:
        payload = {
            "seeds": args.seeds,
            "speed": args.speed,
            "preview": args.preview,
            "linear": {k: v for k, v in linear.items() if k != "per_episode"},
            "candidates": [
                {
                    "options": e["options"],
                    "change_vs_linear": e["change"],
                    "success_rate": e["row"]["success_rate"],
                    "tracking_rmse": e["row"]["tracking_rmse"],
                    "mean_abs_vel": e["row"]["mean_abs_vel"],
                    "mean_abs_acc": e["row"]["mean_abs_acc"],
                    "mean_abs_jerk": e["row"]["mean_abs_jerk"],
                }
                for e in results
            ],
            "chosen": chosen["options"],
            "rule": "largest cut in mean |a| with success >= linear and mean |v| >= -3 %",
        }
        target = Path(args.json)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {target}")


if __name__ == "__main__":
    main()
