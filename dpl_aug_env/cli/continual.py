"""``dpl-aug continual``: argument parsing only (the loop is :mod:`dpl_aug_env.continual`)."""

from __future__ import annotations

import argparse
from typing import Any

from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_checkpoint,
    add_env,
    add_json,
    add_playback_options,
    add_seed,
    add_workers,
    fraction,
    key_value,
    playback_from_args,
    positive_float,
    positive_int,
    write_json,
)


def _cmd_continual(args: argparse.Namespace) -> int:
    from dpl_aug_env.continual import ContinualConfig, format_continual, run_continual

    playback = playback_from_args(args)  # --smoother defaults to mpc: never the bare env
    assert playback is not None
    config = ContinualConfig(
        rounds=args.rounds,
        speed=playback.speed,
        smoother=playback.smoother,
        preview=playback.preview,
        smoother_options=dict(playback.options),
        episodes=args.episodes,
        keep=args.keep,
        collect_seed=args.collect_seed,
        max_attempts=args.max_attempts,
        data=args.data,
        epochs=args.epochs,
        lr=args.lr,
        train_minutes=args.train_minutes,
        val_fraction=args.val_fraction,
        threads=args.threads,
        seed=args.seed,
        eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed,
        compare_sped_up=not args.no_compare,
        max_steps=args.max_steps,
        max_success_drop=None if args.keep_every_round else args.max_success_drop,
        on_reject=args.on_reject,
        min_speed=args.min_speed,
        governor=dict(args.governor) if args.governor else None,
        baseline=args.baseline or args.baseline_rounds is not None,
        baseline_rounds=None if args.baseline_rounds is None else tuple(args.baseline_rounds),
        conv_precision=args.conv_precision,
    )
    result = run_continual(
        config,
        args.out,
        initial=args.checkpoint,
        demos=None if args.demos is None else [d for d in args.demos.split(",") if d],
        demos_root=args.demos_root,
        overwrite=args.overwrite,
        progress=not args.quiet,
        on_update=lambda state: write_json(args.json, state, quiet=True, args=args),
        workers=args.workers,
        env_id=args.env,
    )
    print(format_continual(result))
    write_json(args.json, result, args=args)
    return 0


def register(sub: Any) -> None:
    """Add ``continual`` to ``sub``."""
    p = sub.add_parser(
        "continual",
        formatter_class=HelpFormatter,
        help="continual learning: augment at SPEED with the smoother, fine-tune, evaluate at 1x",
        description="Each round runs the last kept SARNN at --speed through the smoother, keeps "
        "the successful episodes (10 Hz), fine-tunes on them (--data new) or on the "
        "demonstrations and every kept round's episodes (--data all), and evaluates the new "
        "policy at 1x on unseen seeds; a round whose success falls more than "
        "--max-success-drop below round 0's is not kept (--on-reject). Round 0 is the starting "
        "policy. --json writes {rounds: [{round, speed, accepted, success_rate, success_ci95, "
        "mean_task_time_s, speedup_vs_demos, mean_abs_vel, mean_abs_acc, mean_abs_jerk, "
        "vs_round0, ...}], baseline, sped_up, stopped, demos_task_time_s, settings}, after "
        "every step; a rerun with the same --out goes on from where a stopped one ended.",
    )
    _add_collection_options(p)
    _add_training_options(p)
    _add_evaluation_options(p)
    add_checkpoint(p, "--init")
    p.add_argument(
        "--demos",
        metavar="DATASET[,DATASET...]",
        help="demonstrations datasets (default: the Minari datasets the starting checkpoint was "
        "trained on, else the env's: dpl_aug_env/demos-v1 for v1)",
    )
    p.add_argument("--demos-root", default="out/data", help="its datasets directory")
    p.add_argument("--out", default="out/continual", help="work directory")
    p.add_argument("--overwrite", action="store_true", help="start again in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_workers(p)
    add_env(p)
    add_json(p, "the rounds so far (after every step)")
    p.set_defaults(func=_cmd_continual)


def _add_collection_options(p: argparse.ArgumentParser) -> None:
    """Add the options of the rounds' augmentation runs."""
    p.add_argument("--rounds", type=positive_int, default=2, help="rounds of augmentation")
    add_playback_options(p, default_smoother="mpc", default_speed=2.0)
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes kept per round")
    p.add_argument("--keep", choices=("success", "all"), default="success", help="rollouts kept")
    p.add_argument("--collect-seed", type=int, default=2000, help="first rollout seed")
    p.add_argument("--max-attempts", type=positive_int, help="rollouts per round at most")


def _add_training_options(p: argparse.ArgumentParser) -> None:
    """Add the options of the fine-tunes."""
    p.add_argument("--data", choices=("new", "all"), default="new", help="fine-tuning data")
    p.add_argument(
        "--epochs", type=positive_int, default=12,
        help="fine-tuning epochs (the learning rate anneals over them: fit them in the budget)",
    )  # fmt: skip
    p.add_argument("--lr", type=positive_float, default=1e-3, help="fine-tuning learning rate")
    p.add_argument("--train-minutes", type=positive_float, default=20.0, help="per fine-tune")
    p.add_argument("--val-fraction", type=fraction, default=0.2, help="episodes held out")
    p.add_argument("--threads", type=positive_int, help="torch threads for fine-tuning")
    add_seed(p, what="seed of the fine-tunes")


def _add_evaluation_options(p: argparse.ArgumentParser) -> None:
    """Add the options of the evaluations, of keeping a round and of the baselines."""
    p.add_argument(
        "--eval-episodes", type=positive_int, default=50, help="evaluation episodes per round"
    )
    p.add_argument("--eval-seed", type=int, default=0, help="first evaluation seed")
    p.add_argument("--no-compare", action="store_true", help="skip round 0 at SPEED, linear")
    p.add_argument("--max-steps", type=positive_int, help="policy steps per episode at most")
    p.add_argument(
        "--max-success-drop", type=fraction, default=0.05,
        help="a round whose 1x success is lower than round 0's by more than this is not kept",
    )  # fmt: skip
    p.add_argument("--keep-every-round", action="store_true", help="keep rounds whatever success")
    p.add_argument(
        "--on-reject", choices=("slower", "stop"), default="slower",
        help="after a round not kept: retry from the last kept policy at a speed halfway to 1x, "
        "or stop",
    )  # fmt: skip
    p.add_argument(
        "--min-speed", type=positive_float, default=1.1, help="no retry slower than this"
    )
    p.add_argument(
        "--governor", type=key_value, action="append", metavar="KEY=VALUE",
        help="per-segment time scaling of the rollouts (SpeedGovernor settings but max_speed, "
        "which is the round's speed: velocity_fraction=0.5, min_speed=1, gripper_speed=1), "
        "repeatable",
    )  # fmt: skip
    p.add_argument(
        "--conv-precision", choices=("float32", "bfloat16"),
        help="the fine-tunes' convolution arithmetic (default: the starting checkpoint's, "
        "float32 instead of bfloat16 on a CPU without native bf16 kernels)",
    )  # fmt: skip
    p.add_argument(
        "--baseline", action="store_true",
        help="pair each kept round with the starting policy fine-tuned on the demonstrations "
        "downsampled by the round's target speed-up, evaluated on the same seeds (run after "
        "the rounds, the last round's first)",
    )  # fmt: skip
    p.add_argument(
        "--baseline-rounds", type=positive_int, nargs="+", metavar="ROUND",
        help="--baseline for these rounds only (a later run with --baseline adds the others)",
    )  # fmt: skip
