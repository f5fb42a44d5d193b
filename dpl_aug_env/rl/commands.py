"""The ``dpl-aug rl ...`` subcommands (argument parsing only; the work is in :mod:`dpl_aug_env.rl`).

* ``dpl-aug rl train``: train one PPO/SAC run (resumes from its ``last.zip``);
* ``dpl-aug rl evaluate``: success and Table I's motion metrics of a model or a random policy,
  with linear interpolation or MPC;
* ``dpl-aug rl study``: the whole baseline study (``examples/train_sb3.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _cmd_train(args: argparse.Namespace) -> int:
    from dpl_aug_env.rl.train import train

    smoother = None if args.smoother == "none" else args.smoother
    record = train(
        args.algo,
        smoother,
        args.out,
        total_timesteps=args.timesteps,
        time_budget_s=args.budget_min * 60,
        seed=args.seed,
        speed=args.speed,
        progress_bar=not args.quiet,
    )
    print(json.dumps(record, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=2))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from dpl_aug_env.rl.train import agent_policy, evaluate_policy_motion, load_agent, summary_table

    policy: Any = "random" if args.model == "random" else agent_policy(load_agent(args.model))
    row = evaluate_policy_motion(
        policy, smoother=args.smoother, speed=args.speed, episodes=args.episodes, seed=args.seed
    )
    row = {"label": args.model, **row}
    print(summary_table([row]))
    if args.json:
        Path(args.json).write_text(json.dumps(row, indent=2, default=float))
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from dpl_aug_env.rl.study import run_study

    run_study(
        runs=args.runs,
        runs_dir=args.runs_dir,
        results_dir=args.results,
        budget_min=args.budget_min,
        total_timesteps=args.timesteps,
        episodes=args.episodes,
        eval_seed=args.eval_seed,
        seed=args.seed,
        speed=args.speed,
        train_runs=not args.no_train,
        progress_bar=args.progress,
    )
    return 0


def add_subcommands(subparsers: Any) -> None:
    """Add ``rl`` with its ``train``, ``evaluate`` and ``study`` subcommands."""
    rl = subparsers.add_parser(
        "rl",
        help="stable-baselines3 baselines on dpl_aug_env/GarmentReachGrasp-v0",
        description="Train and evaluate PPO/SAC on the reach-and-grasp variant (docs/rl.md).",
    )
    sub = rl.add_subparsers(dest="rl_command", required=True)

    p = sub.add_parser("train", help="train one run (resumes from OUT/last.zip)")
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--smoother", default="none", help="none, mpc, linear, ... (on the actions)")
    p.add_argument("--out", default="runs/rl/ppo_none")
    p.add_argument("--timesteps", type=int, default=300_000)
    p.add_argument("--budget-min", type=float, default=12.0, help="wall-clock budget [min]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser(
        "evaluate",
        help="success and Table I's motion metrics of a model (or 'random')",
        description="--json writes {success_rate, metrics_all, metrics_mpc_joints, ...}.",
    )
    p.add_argument("--model", default="random", help="path of a saved SB3 model, or 'random'")
    p.add_argument("--smoother", default="mpc", help="linear (without MPC) or mpc")
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=10_000)
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser(
        "study",
        help="train the runs, evaluate with and without MPC, plot (examples/train_sb3.py)",
        description="Writes RESULTS/rl_study.json and RESULTS/rl_learning_curves.png.",
    )
    p.add_argument(
        "--runs", nargs="+", default=["ppo:none", "ppo:mpc"], help="algo:smoother[:minutes]"
    )
    p.add_argument("--runs-dir", default="runs/rl")
    p.add_argument("--results", default="results")
    p.add_argument("--budget-min", type=float, default=12.0)
    p.add_argument("--timesteps", type=int, default=300_000)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--no-train", action="store_true", help="only evaluate existing models")
    p.add_argument("--progress", action="store_true", help="SB3 progress bar while training")
    p.set_defaults(func=_cmd_study)


def main(argv: list[str] | None = None) -> int:
    """Run ``rl`` subcommands without the rest of the CLI (used by ``examples/train_sb3.py``)."""
    parser = argparse.ArgumentParser(prog="dpl-aug")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["rl", *(argv if argv is not None else sys.argv[1:])])
    return int(args.func(args))
