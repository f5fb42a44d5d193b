"""``dpl-aug rl train``, ``rl evaluate`` and ``rl study``: argument parsing only.

The work is in :mod:`dpl_aug_env.rl` (PPO/SAC on ``dpl_aug_env/GarmentReachGrasp-v0``).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from dpl_aug_env._jsonio import json_ready
from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_json,
    positive_float,
    positive_int,
    speed,
    write_json,
)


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
    print(json.dumps(json_ready(record), indent=2))
    write_json(args.json, record, args=args)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from dpl_aug_env.rl.train import agent_policy, evaluate_policy_motion, load_agent, summary_table

    policy: Any = "random" if args.model == "random" else agent_policy(load_agent(args.model))
    row = evaluate_policy_motion(
        policy, smoother=args.smoother, speed=args.speed, episodes=args.episodes, seed=args.seed
    )
    row = {"label": args.model, **row}
    print(summary_table([row]))
    write_json(args.json, row, args=args)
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


def register(subparsers: Any) -> None:
    """Add ``rl`` with its ``train``, ``evaluate`` and ``study`` subcommands."""
    rl = subparsers.add_parser(
        "rl",
        help="stable-baselines3 baselines on dpl_aug_env/GarmentReachGrasp-v0",
        description="Train and evaluate PPO/SAC on the reach-and-grasp variant (docs/rl.md).",
    )
    sub = rl.add_subparsers(dest="rl_command", required=True)
    for add in (_add_train, _add_evaluate, _add_study):
        add(sub)


def _add_train(sub: Any) -> None:
    p = sub.add_parser(
        "train", formatter_class=HelpFormatter, help="train one run (resumes from OUT/last.zip)"
    )
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo", help="SB3 algorithm")
    p.add_argument("--smoother", default="none", help="none, mpc, linear, ... (on the actions)")
    p.add_argument("--out", default="runs/rl/ppo_none", help="run folder")
    p.add_argument(
        "--timesteps", type=positive_int, default=300_000, help="environment steps at most"
    )
    p.add_argument(
        "--budget-min", type=positive_float, default=12.0, help="wall-clock budget [min]"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the run")
    p.add_argument("--speed", type=speed, default=1.0, help="speed multiplier")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_json(p)
    p.set_defaults(func=_cmd_train)


def _add_evaluate(sub: Any) -> None:
    p = sub.add_parser(
        "evaluate",
        formatter_class=HelpFormatter,
        help="success and Table I's motion metrics of a model (or 'random')",
        description="--json writes {success_rate, metrics_all, metrics_mpc_joints, ...}.",
    )
    p.add_argument("--model", default="random", help="path of a saved SB3 model, or 'random'")
    p.add_argument("--smoother", default="mpc", help="linear (without MPC) or mpc")
    p.add_argument("--speed", type=speed, default=1.0, help="speed multiplier")
    p.add_argument("--episodes", type=positive_int, default=30, help="evaluation episodes")
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    add_json(p)
    p.set_defaults(func=_cmd_evaluate)


def _add_study(sub: Any) -> None:
    p = sub.add_parser(
        "study",
        formatter_class=HelpFormatter,
        help="train the runs, evaluate with and without MPC, plot (examples/train_sb3.py)",
        description="Writes RESULTS/rl_study.json and RESULTS/rl_learning_curves.png.",
    )
    p.add_argument(
        "--runs", nargs="+", default=["ppo:none", "ppo:mpc"], help="algo:smoother[:minutes]"
    )
    p.add_argument("--runs-dir", default="runs/rl", help="folder of the runs")
    p.add_argument("--results", default="results/rl", help="folder of the figures and JSON")
    p.add_argument(
        "--budget-min", type=positive_float, default=12.0, help="wall-clock budget per run [min]"
    )
    p.add_argument(
        "--timesteps", type=positive_int, default=300_000, help="environment steps at most"
    )
    p.add_argument("--episodes", type=positive_int, default=30, help="evaluation episodes")
    p.add_argument(
        "--eval-seed", type=int, default=10_000, help="seed of the first evaluation episode"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the run")
    p.add_argument("--speed", type=speed, default=1.0, help="speed multiplier")
    p.add_argument("--no-train", action="store_true", help="only evaluate existing models")
    p.add_argument("--progress", action="store_true", help="SB3 progress bar while training")
    p.set_defaults(func=_cmd_study)
