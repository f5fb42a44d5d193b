"""Levers of the continual-learning loop, one run per arm, on development seeds.

Every arm is one ``dpl-aug continual`` run from v1's default checkpoint at 1.5x through the MPC,
evaluated on seeds 500-549 (disjoint from the evaluation seeds 0-99 of the final run, from the
demonstrations' 1000+ and from the rollouts' 2000+). The arms differ in one setting each, so
that each lever's effect on a round's success can be read against the same round 0. A control
fine-tunes the starting checkpoint on its own demonstrations, undownsampled, with the loop's
schedule: if that breaks the policy, no baseline of the loop says anything about speed.

Each arm writes ``runs/continual_levers/ARM/`` (its work directory) and
``studies/continual_levers/results/ARM.json``; a rerun resumes. Usage::

    python studies/continual_levers/run.py --arms new all --rounds 1
    python studies/continual_levers/run.py --check-demos --control
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEMOS = "dpl_aug_env/demos-v1,dpl_aug_env/demos-v1-more-v0,dpl_aug_env/demos-v1-more2-v0"
CHECKPOINT = "dpl_aug_env/policies/checkpoints/sarnn_garment_v1_points240.pt"
COMMON = [
    "--env", "dpl_aug_env/GarmentPickPlace-v1", "--checkpoint", CHECKPOINT, "--speed", "1.5",
    "--smoother", "mpc", "--epochs", "12", "--eval-seed", "500", "--eval-episodes", "50",
    "--no-compare", "--workers", "2", "--threads", "2", "--quiet",
]  # fmt: skip
"""What every arm shares (the loop's defaults otherwise: 20 episodes kept per round, --data new,
a 20-minute budget per fine-tune, a round kept within 5 points of round 0)."""

ARMS = {
    "new": [],
    "all": ["--data", "all"],
    "episodes40": ["--episodes", "40"],
    "governor": ["--governor", "velocity_fraction=0.5"],
}
"""Each arm's change to :data:`COMMON`."""


def run_arm(name: str, rounds: int, root: str) -> None:
    """Run (or resume) one arm's continual-learning loop."""
    command = ["dpl-aug", "continual", *COMMON, *ARMS[name], "--rounds", str(rounds),
               "--demos", DEMOS, "--demos-root", root,
               "--out", f"runs/continual_levers/{name}",
               "--json", str(HERE / "results" / f"{name}.json")]  # fmt: skip
    print(" ".join(command), flush=True)
    subprocess.run(command, check=True)


def run_control(root: str) -> None:
    """Fine-tune the start on its undownsampled demonstrations by the loop's recipe; evaluate."""
    out = Path("runs/continual_levers/control.pt")
    if not out.is_file():
        subprocess.run(["dpl-aug", "train", "--init", CHECKPOINT, "--data", DEMOS, "--root", root,
                        "--freeze-attention", "--image-weight", "0", "--no-image-augmentation",
                        "--epochs", "12", "--lr", "1e-3", "--lr-final", "1e-4", "--seed", "1",
                        "--threads", "2", "--quiet", "--out", str(out),
                        "--json", str(HERE / "results" / "control.train.json")],
                       check=True)  # fmt: skip
    result = HERE / "results" / "control.json"
    if not result.is_file():
        subprocess.run(["dpl-aug", "evaluate", "--policy", "sarnn", "--checkpoint", str(out),
                        "--seed", "500", "--episodes", "50", "--workers", "2",
                        "--json", str(result)], check=True)  # fmt: skip


def check_demos(root: str) -> dict:
    """Compare the demonstrations found under ``root`` with those the checkpoint records.

    The frame counts of its split and the joint ranges it normalises by identify them.
    """
    import json

    import numpy as np

    from dpl_aug_env.data import load_training_episodes
    from dpl_aug_env.policies.checkpoint import load_checkpoint
    from dpl_aug_env.provenance import provenance

    recorded = load_checkpoint(CHECKPOINT).metadata["data"]
    _, _, found = load_training_episodes(DEMOS.split(","), root, 0.2, 1)
    keys = ("train_episodes", "validation_episodes", "train_frames", "validation_frames")
    report = {key: {"recorded": recorded[key], "found": found[key]} for key in keys}
    for key in ("joint_min", "joint_max"):
        gap = np.abs(np.subtract(recorded[key], found[key])).max()
        report[f"{key}_largest_difference"] = float(gap)
    report["same"] = (
        all(v["recorded"] == v["found"] for k, v in report.items() if k in keys)
        and report["joint_min_largest_difference"] == report["joint_max_largest_difference"] == 0
    )
    report["provenance"] = provenance()
    (HERE / "results" / "demos_check.json").write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "provenance"}, indent=1))
    return report


def summarise() -> dict:
    """Write ``results/summary.json``: round 0, the control and every arm's rounds, paired."""
    import json

    from dpl_aug_env.provenance import provenance
    from dpl_aug_env.stats import bootstrap_difference_interval, paired_success_test

    results = HERE / "results"
    arms = {n: json.loads((results / f"{n}.json").read_text()) for n in ARMS
            if (results / f"{n}.json").is_file()}  # fmt: skip
    start = next(iter(arms.values()))["rounds"][0]
    ok0 = [e["success"] for e in start["per_episode"]]
    report: dict = {"round0": {k: start[k] for k in ("success_rate", "success_ci95",
                                                    "mean_task_time_s")}}  # fmt: skip
    control = json.loads((results / "control.json").read_text())
    if [e["seed"] for e in control["per_episode"]] == [e["seed"] for e in start["per_episode"]]:
        ok = [e["success"] for e in control["per_episode"]]
        report["control"] = {"success_rate": control["success_rate"],
                             "success_ci95": control["success_ci95"],
                             "vs_round0": paired_success_test(ok0, ok),
                             "difference_ci95": bootstrap_difference_interval(ok0, ok)}  # fmt: skip
    report["arms"] = {}
    for name, run in arms.items():
        rows = [r for r in run["rounds"] if r["round"] >= 1]
        report["arms"][name] = [{
            "round": r["round"], "speed": r["speed"], "accepted": r["accepted"],
            "success_rate": r["success_rate"], "success_ci95": r.get("success_ci95"),
            "speedup_vs_demos": r["speedup_vs_demos"],
            "collection": {k: r["collection"].get(k) for k in ("episodes", "attempts")},
            "train_episodes": r["training"]["train_episodes"],
            "updates": r["training"]["updates"],
            "vs_round0": paired_success_test(ok0, [e["success"] for e in r["per_episode"]]),
            "difference_ci95": bootstrap_difference_interval(
                ok0, [e["success"] for e in r["per_episode"]]),
        } for r in rows]  # fmt: skip
    report["provenance"] = provenance()
    (results / "summary.json").write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "provenance"}, indent=1))
    return report


def main() -> None:
    """Parse the arguments and run the arms asked for."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arms", nargs="*", default=[], choices=sorted(ARMS))
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--control", action="store_true", help="the undownsampled fine-tune")
    p.add_argument("--check-demos", action="store_true", help="the same demonstrations?")
    p.add_argument("--summarise", action="store_true", help="write results/summary.json")
    p.add_argument("--root", default="out/data", help="the demonstrations' datasets directory")
    args = p.parse_args()
    (HERE / "results").mkdir(exist_ok=True)
    if args.check_demos and not check_demos(args.root)["same"]:
        raise SystemExit("the demonstrations differ from those the checkpoint was trained on")
    if args.control:
        run_control(args.root)
    for name in args.arms:
        run_arm(name, args.rounds, args.root)
    if args.summarise:
        summarise()


if __name__ == "__main__":
    sys.exit(main())
