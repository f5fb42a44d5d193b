"""The ``dpl-aug`` command. It parses arguments and calls the library; it holds no logic of its own.

Every subcommand has ``--help``; those that report figures accept ``--json PATH`` and write
the documented JSON object there (see each subcommand's help).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def _write_json(path: str | None, payload: dict[str, Any], quiet: bool = False) -> None:
    if path is None:
        return
    from dpl_aug_env._jsonio import write_json

    target = write_json(path, payload)
    if not quiet:
        print(f"wrote {target}")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from dpl_aug_env.evaluation import evaluate

    env_kwargs = {"obs_mode": "state", "garment_resolution": args.garment_resolution}
    result = evaluate(
        args.policy,
        episodes=args.episodes,
        first_seed=args.seed,
        env_kwargs=env_kwargs,
        checkpoint=args.checkpoint,
    )
    mean = result.mean_task_time_s
    print(
        f"policy {result.policy}: success rate {result.success_rate:.0%} over "
        f"{result.episodes} episodes, mean task time "
        + ("n/a" if math.isnan(mean) else f"{mean:.2f} s")
    )
    _write_json(args.json, result.to_json())
    return 0


def _cmd_bench_env(args: argparse.Namespace) -> int:
    from dpl_aug_env.envs.benchmark import run_env_benchmark

    result = run_env_benchmark(
        steps=args.steps,
        garment_resolution=args.garment_resolution,
        obs_mode=args.obs_mode,
        repeats=args.repeats,
    )
    print(
        f"env.step: {result['realtime_factor']:.2f}x real time "
        f"(bare mj_step {result['mj_step_realtime_factor']:.2f}x), "
        f"overhead vs mj_step {100 * result['overhead_vs_mj_step']:.1f} %, "
        f"{result['env_step_ms']:.1f} ms per step"
    )
    _write_json(args.json, result)
    return 0


def _cmd_bench_mpc(args: argparse.Namespace) -> int:
    from dpl_aug_env.smoothing.benchmark import format_mpc_benchmark, run_mpc_benchmark

    result = run_mpc_benchmark(
        joints=args.joints,
        horizon=args.horizon,
        ticks=args.ticks,
        seed=args.seed,
        baseline=not args.no_baseline,
    )
    print(format_mpc_benchmark(result))
    _write_json(args.json, result)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from dpl_aug_env.demo import run_demo

    result = run_demo(
        args.out,
        episodes=args.episodes,
        first_seed=args.seed,
        checkpoint=args.checkpoint,
        fast=args.fast,
    )
    print(result["table"])
    print()
    for name in ("table1_json", "video", *(f"figure{i}" for i in (4, 5))):
        if result.get(name):
            print(f"{name}: {result[name]}")
    print(f"demo finished in {result['wall_time_s'] / 60:.1f} min")
    _write_json(args.json, result)
    return 0


def _cmd_video(args: argparse.Namespace) -> int:
    from dpl_aug_env.video import record_rollout

    result = record_rollout(
        Path(args.out),
        policy=args.policy,
        seed=args.seed,
        speed=args.speed,
        smoother=args.smoother,
        preview=args.preview,
        checkpoint=args.checkpoint,
        fast=args.fast,
        max_steps=args.max_steps,
    )
    status = "success" if result["success"] else "failure"
    print(
        f"{result['policy']} at {result['speed']:g}x ({result['smoother'] or 'env'}), seed "
        f"{result['seed']}: {status}, {result['steps']} steps; wrote {result['video']}"
    )
    _write_json(args.json, result)
    return 0


def _cmd_table1(args: argparse.Namespace) -> int:
    from dpl_aug_env.table1 import format_table1, run_table1, select_conditions

    conditions = select_conditions(args.speeds, args.smoothers)
    previous, previous_traces, save = None, None, None
    if args.json is not None:
        from dpl_aug_env.table1 import load_traces, save_traces

        json_path = Path(args.json)
        traces_path = json_path.with_name(json_path.stem + ".traces.npz")
        if json_path.exists() and not args.overwrite:
            previous = json.loads(json_path.read_text())
            previous_traces = load_traces(traces_path)

        def save(partial: dict[str, Any], traces: dict[str, Any]) -> None:
            _write_json(args.json, partial, quiet=True)
            save_traces(traces_path, traces)

    result, traces = run_table1(
        args.policy,
        episodes=args.episodes,
        first_seed=args.seed,
        conditions=conditions,
        preview=args.preview,
        checkpoint=args.checkpoint,
        previous=previous,
        previous_traces=previous_traces,
        on_condition=save,
    )
    print(format_table1(result))
    plots_dir = args.plots
    if plots_dir is None and args.json is not None:
        plots_dir = str(Path(args.json).parent)
    if plots_dir is not None:
        from dpl_aug_env.table1 import write_figures

        written = write_figures(traces, args.speeds, plots_dir).values()
        for path in written:
            print(f"wrote {path}")
        result["figures"] = [str(path) for path in written]
    _write_json(args.json, result)
    return 0


def _positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def _cmd_continual(args: argparse.Namespace) -> int:
    from dpl_aug_env.continual import ContinualConfig, format_continual, run_continual

    config = ContinualConfig(
        rounds=args.rounds,
        speed=args.speed,
        smoother=args.smoother,
        preview=args.preview,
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
    )
    result = run_continual(
        config,
        args.out,
        initial=args.init,
        demos=args.demos,
        demos_root=args.demos_root,
        overwrite=args.overwrite,
        progress=not args.quiet,
        on_update=lambda state: _write_json(args.json, state, quiet=True),
    )
    print(format_continual(result))
    _write_json(args.json, result)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``dpl-aug``."""
    from dpl_aug_env.evaluation import POLICIES

    parser = argparse.ArgumentParser(
        prog="dpl-aug",
        description="Fast, smooth imitation motions by MPC data augmentation (MuJoCo).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "evaluate",
        help="success rate and task time of a policy",
        description="Run a policy for N episodes (seeds SEED, SEED+1, ...). --json writes "
        "{policy, success_rate, mean_task_time_s, episodes, per_episode}.",
    )
    p.add_argument("--policy", choices=POLICIES, default="expert")
    p.add_argument("--episodes", type=_positive_int, default=50)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--garment-resolution", type=int, default=9, help="cloth vertices per side")
    p.add_argument("--checkpoint", metavar="CKPT", help="SARNN weights (default: the packaged)")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_evaluate)

    bench = sub.add_parser("bench", help="benchmarks (ratios measured in one run)")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="WHAT")
    p = bench_sub.add_parser(
        "env",
        help="real-time factor of env.step and its overhead over bare mj_step",
        description="--json writes {realtime_factor, mj_step_realtime_factor, "
        "overhead_vs_mj_step, env_step_ms, ...}.",
    )
    p.add_argument("--steps", type=_positive_int, default=150)
    p.add_argument("--garment-resolution", type=int, default=9)
    p.add_argument("--obs-mode", default="pixels", choices=("pixels", "privileged", "state"))
    p.add_argument("--repeats", type=_positive_int, default=3)
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_bench_env)
    p = bench_sub.add_parser(
        "mpc",
        help="MPC tick time per qpsolvers backend against CasADi + OSQP",
        description="--json writes {speedup_vs_baseline, backends: [{solver, median_s, p99_s, "
        "agrees}], ...}; see docs/smoothing.md.",
    )
    p.add_argument("--joints", type=_positive_int, default=8)
    p.add_argument("--horizon", type=_positive_int, default=30)
    p.add_argument("--ticks", type=_positive_int, default=4000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-baseline", action="store_true", help="skip CasADi + OSQP")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_bench_mpc)

    p = sub.add_parser(
        "table1",
        help="the paper's Table I: smoothness of sped-up motion per smoother (+ Figures 4, 5)",
        description="Run the policy's 10 Hz waypoints under {linear, mpc (8 joints), mpc on "
        "joints 0-4 (the paper's set-up), zoh, minjerk, ruckig} x SPEEDS on the same seeds and "
        "print a Markdown table. --json writes {conditions: [{smoother, speed, mpc_joints, "
        "mean_abs_vel, mean_abs_acc, mean_abs_jerk, success_rate, mean_task_time_s, "
        "tracking_rmse, ...}], reductions, ...}; the figures go to --plots DIR (default: the "
        "JSON's folder).",
    )
    p.add_argument("--policy", choices=POLICIES, default="expert")
    p.add_argument("--episodes", type=_positive_int, default=20)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--speeds", type=_positive_float, nargs="+", default=[1.0, 2.0])
    p.add_argument(
        "--smoothers",
        nargs="+",
        metavar="NAME",
        help="subset of linear mpc mpc5 zoh minjerk ruckig (linear is always run)",
    )
    p.add_argument("--preview", type=_positive_int, default=5, help="waypoints per step")
    p.add_argument("--checkpoint", metavar="CKPT", help="SARNN weights (default: the packaged)")
    p.add_argument("--plots", metavar="DIR")
    p.add_argument(
        "--json",
        metavar="PATH",
        help="written after every condition; a rerun with the same settings resumes from it",
    )
    p.add_argument("--overwrite", action="store_true", help="start again, ignoring --json")
    p.set_defaults(func=_cmd_table1)

    p = sub.add_parser(
        "demo",
        help="the main job: a short Table I with the packaged SARNN, its figures and a video",
        description="With the packaged SARNN checkpoint: {linear, mpc} x {1x, 2x} on EPISODES "
        "seeds (Table I), Figures 4 and 5, and a video of the policy at 2x with MPC and its "
        "attention points, all under OUT; prints the table and the files. --json writes "
        "{table1_json, figure4, figure5, video, video_success, conditions, reductions, "
        "wall_time_s}.",
    )
    p.add_argument("--out", default="out/demo")
    p.add_argument("--episodes", type=_positive_int, default=5, help="seeds per condition")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--checkpoint", metavar="CKPT", help="SARNN weights (default: the packaged)")
    p.add_argument("--fast", action="store_true", help="1 episode of 20 steps, small video (CI)")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "video",
        help="an mp4 of one rollout: scene camera beside the head camera (+ attention points)",
        description="Any policy at any speed and smoother (SARNN: attention points on the head "
        "camera). --json writes {success, task_time_s, steps, seed, policy, speed, smoother, "
        "preview, frames, fps, video}.",
    )
    p.add_argument("--out", default="out/rollout.mp4")
    p.add_argument("--policy", choices=POLICIES, default="expert")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=_positive_float, default=1.0)
    p.add_argument("--smoother", help="default: linear when --speed is not 1, else the bare env")
    p.add_argument("--preview", type=_positive_int, help="waypoints per step (default 5 for mpc)")
    p.add_argument("--checkpoint", metavar="CKPT", help="SARNN weights (default: the packaged)")
    p.add_argument("--max-steps", type=_positive_int)
    p.add_argument("--fast", action="store_true", help="small frames")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_video)
    p = sub.add_parser(
        "continual",
        help="continual learning: augment at SPEED with the smoother, fine-tune, evaluate at 1x",
        description="Each round runs the current SARNN at --speed through the smoother, keeps "
        "the successful episodes (10 Hz), fine-tunes on them (--data new) or on the "
        "demonstrations and every round's episodes (--data all), and evaluates the new policy "
        "at 1x on unseen seeds. Round 0 is the starting policy. --json writes {rounds: [{round, "
        "success_rate, mean_task_time_s, speedup_vs_demos, mean_abs_vel, mean_abs_acc, "
        "mean_abs_jerk, ...}], sped_up, demos_task_time_s, settings}, after every step; "
        "a rerun with the same --out goes on from where a stopped one ended.",
    )
    p.add_argument("--rounds", type=_positive_int, default=2)
    p.add_argument("--speed", type=_positive_float, default=2.0, help="speed of the rollouts")
    p.add_argument("--smoother", default="mpc", help="smoother of the rollouts (default mpc)")
    p.add_argument("--preview", type=_positive_int, default=5, help="waypoints per step")
    p.add_argument("--episodes", type=_positive_int, default=20, help="episodes kept per round")
    p.add_argument("--keep", choices=("success", "all"), default="success")
    p.add_argument("--collect-seed", type=int, default=2000, help="first rollout seed")
    p.add_argument("--max-attempts", type=_positive_int, help="rollouts per round at most")
    p.add_argument("--data", choices=("new", "all"), default="new", help="fine-tuning data")
    p.add_argument("--epochs", type=_positive_int, default=150, help="fine-tuning epochs")
    p.add_argument("--lr", type=_positive_float, default=1e-3, help="fine-tuning learning rate")
    p.add_argument("--train-minutes", type=_positive_float, default=20.0, help="per fine-tune")
    p.add_argument("--val-fraction", type=float, default=0.2, help="episodes held out")
    p.add_argument("--threads", type=_positive_int, help="torch threads for fine-tuning")
    p.add_argument("--seed", type=int, default=0, help="seed of the fine-tunes")
    p.add_argument("--eval-episodes", type=_positive_int, default=50)
    p.add_argument("--eval-seed", type=int, default=0, help="first evaluation seed")
    p.add_argument("--no-compare", action="store_true", help="skip round 0 at SPEED, linear")
    p.add_argument("--max-steps", type=_positive_int, help="policy steps per episode at most")
    p.add_argument("--init", metavar="CKPT", help="starting SARNN (default: the packaged)")
    p.add_argument("--demos", default="dpl_aug_env/demos-v0", help="demonstrations dataset")
    p.add_argument("--demos-root", default="out/data", help="its datasets directory")
    p.add_argument("--out", default="out/continual", help="work directory")
    p.add_argument("--overwrite", action="store_true", help="start again in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_continual)

    from dpl_aug_env.data.commands import add_subcommands as add_data_subcommands

    add_data_subcommands(sub, bench_sub)  # demos, augment, bench collect
    from dpl_aug_env.policies.commands import add_bench_subcommands, add_subcommands

    add_subcommands(sub)  # train, attention
    add_bench_subcommands(bench_sub)  # bench policy
    from dpl_aug_env.rl.commands import add_subcommands as add_rl_subcommands

    add_rl_subcommands(sub)  # rl train, rl evaluate, rl study
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``dpl-aug``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as error:
        print(f"dpl-aug: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
