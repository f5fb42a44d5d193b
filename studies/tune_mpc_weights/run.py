"""Sweep the MPC weights S, Q, R1, R2 (and the preview) in closed loop, against linear.

The sweep runs on tuning seeds disjoint from the seeds of Table I (0-19 on v0, 0-49 on v1), so
the table reports the chosen weights on episodes they were not tuned on. Each candidate runs
the Table I protocol (:mod:`dpl_aug_env.table1`) with the MPC on all 8 joints. The selection
rule: among candidates with a success rate no lower than linear's and at most 3 % less mean |v|,
take the one with the largest cut in mean |a|. With a few dozen seeds the success rates of the
candidates are within each other's Wilson intervals: the rule then picks on |a|, and the JSON
holds every candidate's interval to show it.

Two candidate sets: ``demonstrator`` (the first tuning, on the scripted demonstrator, seeds
100-104: R1 over two decades, then S, Q, R2 around R1 = 1 and 3) and ``policy`` (for a learned
policy, whose reference is its own prediction: R1 around the default, a tighter position
weight, and a shorter preview). The JSON is written after every candidate; a rerun with the
same settings reuses the finished ones.

Run from the repository's root::

    python studies/tune_mpc_weights/run.py --env dpl_aug_env/GarmentPickPlace-v0 \
        --json studies/tune_mpc_weights/results/tune_mpc_weights.json
    python studies/tune_mpc_weights/run.py --policy sarnn --candidates policy \
        --seeds $(seq 100 139) --workers 2 \
        --json studies/tune_mpc_weights/results/tune_mpc_weights_sarnn_v1.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.policies.factory import NamedPolicy
from dpl_aug_env.table1 import Condition, reductions, run_condition

DEFAULT_WEIGHTS = {"S": (3e3, 1.0), "Q": (3e3, 1.0), "R1": 3.0, "R2": 1e-4}
"""The MPC's default weights (``dpl_aug_env.smoothing.mpc``), for the printed table."""


def demonstrator_candidates() -> list[dict[str, Any]]:
    """Return the first sweep's weight sets: R1 over two decades, then S, Q, R2 around 1 and 3."""
    rows: list[dict[str, Any]] = [{"R1": r1} for r1 in (0.1, 0.3, 1.0, 3.0, 10.0)]
    for r1 in (1.0, 3.0):
        rows += [
            {"R1": r1, "S": (1e4, 0.1), "Q": (1e4, 0.1)},
            {"R1": r1, "S": (1e4, 10.0), "Q": (1e4, 10.0)},
            {"R1": r1, "S": (3e3, 1.0), "Q": (3e3, 1.0)},
            {"R1": r1, "S": (3e4, 1.0), "Q": (3e4, 1.0)},
            {"R1": r1, "R2": 1e-2},
        ]
    return rows


def policy_candidates() -> list[dict[str, Any]]:
    """Return the learned policy's sweep: the defaults, R1 / 3 and x 3, tighter tracking, P = 3."""
    return [
        {},
        {"R1": 1.0},
        {"R1": 10.0},
        {"S": (1e4, 1.0), "Q": (1e4, 1.0)},
        {"preview": 3},
    ]


CANDIDATES = {"demonstrator": demonstrator_candidates, "policy": policy_candidates}


def _plain(value: Any) -> Any:
    return json.loads(json.dumps(value))


def main() -> None:
    """Run the sweep (resuming from ``--json``) and print a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=DEFAULT_ENV_ID, help="env id (default: %(default)s)")
    parser.add_argument("--policy", choices=("expert", "sarnn"), default="expert")
    parser.add_argument("--checkpoint", help="SARNN weights (default: the env's packaged one)")
    parser.add_argument("--candidates", choices=tuple(CANDIDATES), default="demonstrator")
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--preview", type=int, default=5, help="waypoints per step by default")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()

    policy = NamedPolicy(args.policy, args.checkpoint).validate(args.env)
    env_kwargs = {"obs_mode": "pixels"} if args.policy == "sarnn" else {}
    settings = _plain(
        {
            "env_id": args.env,
            "policy": args.policy,
            "checkpoint": policy.checkpoint,
            "seeds": args.seeds,
            "speed": args.speed,
            "preview": args.preview,
            "env_kwargs": env_kwargs,
        }
    )
    target = Path(args.json) if args.json else None
    done: dict[str, dict[str, Any]] = {}
    if target is not None and target.is_file():
        earlier = json.loads(target.read_text())
        if earlier.get("settings") == settings:
            done = {json.dumps(e["options"], sort_keys=True): e for e in earlier["finished"]}
            print(f"resuming: {len(done)} runs reused from {target}")

    def run(options: dict[str, Any], smoother: str = "mpc") -> dict[str, Any]:
        key = json.dumps(_plain({"smoother": smoother, **options}), sort_keys=True)
        if key in done:
            return done[key]["row"]
        weights = {k: v for k, v in options.items() if k != "preview"}
        condition = Condition(smoother, args.speed, options=weights)
        row = run_condition(
            condition,
            args.seeds,
            policy,
            preview=options.get("preview", args.preview),
            env_kwargs=env_kwargs,
            workers=args.workers,
            env_id=args.env,
        )["row"]
        done[key] = {"options": _plain({"smoother": smoother, **options}), "row": _plain(row)}
        if target is not None:
            target.parent.mkdir(parents=True, exist_ok=True)
            partial = {"settings": settings, "finished": list(done.values())}
            target.write_text(json.dumps(partial, indent=2) + "\n")
        print(f"  {condition.label} {options}: done", flush=True)
        return done[key]["row"]

    linear = run({}, smoother="linear")
    results = []
    for options in CANDIDATES[args.candidates]():
        row = run(options)
        change = reductions([linear, {**row, "label": "mpc"}], args.speed)["mpc"]
        results.append({"options": options, "row": row, "change": change})

    def admissible(entry: dict[str, Any]) -> bool:
        return entry["change"]["vel"] >= -0.03 and entry["change"]["success_delta"] >= 0

    eligible = [e for e in results if admissible(e)]
    chosen = min(eligible, key=lambda e: e["change"]["acc"]) if eligible else None
    print("| S | Q | R1 | R2 | preview | |v| | |a| | |j| | success | tracking RMSE [rad] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for entry in results:
        weights = {**DEFAULT_WEIGHTS, "preview": args.preview, **entry["options"]}
        change, row = entry["change"], entry["row"]
        low, high = row["success_ci95"]
        mark = " **chosen**" if entry is chosen else ""
        print(
            f"| {weights['S']} | {weights['Q']} | {weights['R1']} | {weights['R2']} | "
            f"{weights['preview']} | {100 * change['vel']:+.1f} % | {100 * change['acc']:+.1f} % | "
            f"{100 * change['jerk']:+.1f} % | {row['success_rate']:.0%} [{100 * low:.0f}, "
            f"{100 * high:.0f}] | {row['tracking_rmse']:.4f}{mark} |"
        )
    print(f"linear {args.speed:g}x: success {linear['success_rate']:.0%}")
    print(f"chosen: {chosen['options'] if chosen else 'none admissible'}")
    if target is not None:
        payload = {
            "settings": settings,
            "finished": list(done.values()),
            "seeds": args.seeds,
            "speed": args.speed,
            "preview": args.preview,
            "linear": linear,
            "candidates": [
                {
                    "options": e["options"],
                    "change_vs_linear": e["change"],
                    "success_rate": e["row"]["success_rate"],
                    "success_ci95": e["row"]["success_ci95"],
                    "tracking_rmse": e["row"]["tracking_rmse"],
                    "mean_abs_vel": e["row"]["mean_abs_vel"],
                    "mean_abs_acc": e["row"]["mean_abs_acc"],
                    "mean_abs_jerk": e["row"]["mean_abs_jerk"],
                    "fallbacks": e["row"]["fallbacks"],
                }
                for e in results
            ],
            "chosen": chosen["options"] if chosen else None,
            "rule": "largest cut in mean |a| with success >= linear and mean |v| >= -3 %",
        }
        target.write_text(json.dumps(_plain(payload), indent=2) + "\n")
        print(f"wrote {target}")


if __name__ == "__main__":
    main()
