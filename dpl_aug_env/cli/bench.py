"""``dpl-aug bench env``, ``bench mpc``, ``bench workers``: parsing only (ratios in one run)."""

from __future__ import annotations

import argparse
from typing import Any

from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_env,
    add_json,
    add_policy,
    env_id,
    positive_int,
    write_json,
)


def _cmd_bench_env(args: argparse.Namespace) -> int:
    from dpl_aug_env.envs.benchmark import run_env_benchmark

    result = run_env_benchmark(
        steps=args.steps,
        garment_resolution=args.garment_resolution,
        obs_mode=args.obs_mode,
        repeats=args.repeats,
        env_id=args.env,
        baseline_env_id=args.baseline_env,
        stream_env_id=args.stream_env,
    )
    for prefix, name in (("", result["env_id"]), ("v0_", result["baseline_env_id"])):
        print(
            f"{name}: env.step {result[prefix + 'realtime_factor']:.2f}x real time "
            f"(bare mj_step {result[prefix + 'mj_step_realtime_factor']:.2f}x), overhead vs "
            f"mj_step {100 * result[prefix + 'overhead_vs_mj_step']:.1f} %, "
            f"{result[prefix + 'env_step_ms']:.1f} ms per step"
        )
    print(f"speedup of {result['env_id']} over {result['baseline_env_id']}: "
          f"{result['speedup_vs_v0']:.2f}x (one control stream, the demonstrator's on "
          f"{result['stream_env_id']}; same process)")  # fmt: skip
    write_json(args.json, result, args=args)
    return 0


def _cmd_bench_mpc(args: argparse.Namespace) -> int:
    from dpl_aug_env.smoothing.benchmark import format_mpc_benchmark, run_mpc_benchmark

    result = run_mpc_benchmark(
        joints=args.joints,
        horizon=args.horizon,
        ticks=args.ticks,
        seed=args.seed,
        solvers=args.solvers,
        progress=not args.quiet,
        baseline=not args.no_baseline,
    )
    print(format_mpc_benchmark(result))
    write_json(args.json, result, args=args)
    return 0


def _cmd_bench_workers(args: argparse.Namespace) -> int:
    from dpl_aug_env.rollout_benchmark import format_workers_benchmark, run_workers_benchmark

    result = run_workers_benchmark(
        policy=args.policy,
        episodes=args.episodes,
        workers=args.workers,
        first_seed=args.seed,
        env_id=args.env,
    )
    print(format_workers_benchmark(result))
    write_json(args.json, result, args=args)
    return 0


def _add_bench_env(bench_sub: Any) -> None:
    from dpl_aug_env._registration import V0_ENV_ID as V0
    from dpl_aug_env._registration import V1_ENV_ID as V1
    from dpl_aug_env.envs.garment_pick_place import OBS_MODES

    p = bench_sub.add_parser(
        "env",
        formatter_class=HelpFormatter,
        help="real-time factor of env.step, v1 against v0 on one control stream, and the "
        "overhead over bare mj_step",
        description="--json writes {realtime_factor, v0_realtime_factor, speedup_vs_v0, "
        "mj_step_realtime_factor, overhead_vs_mj_step, env_step_ms, v0_..., ...}.",
    )
    add_env(p, V1, "the env measured")
    p.add_argument(
        "--baseline-env", type=env_id, default=V0, metavar="ID", help="the env compared with"
    )
    p.add_argument(
        "--stream-env",
        type=env_id,
        metavar="ID",
        help="the env whose demonstrator records the control stream, closed loop (default: "
        "--env; the figure depends on it, so measure both)",
    )
    p.add_argument("--steps", type=positive_int, default=150, help="env steps per repeat")
    p.add_argument(
        "--garment-resolution", type=positive_int, default=9, help="cloth vertices per side"
    )
    p.add_argument("--obs-mode", default="pixels", choices=OBS_MODES, help="observation mode")
    p.add_argument("--repeats", type=positive_int, default=3, help="repeats (the best counts)")
    add_json(p)
    p.set_defaults(func=_cmd_bench_env)


def _add_bench_mpc(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "mpc",
        formatter_class=HelpFormatter,
        help="MPC tick time per qpsolvers backend against CasADi + OSQP",
        description="--json writes {speedup_vs_baseline, backends: [{solver, median_s, p99_s, "
        "agrees}], ...}; see docs/smoothing.md.",
    )
    p.add_argument("--joints", type=positive_int, default=8, help="joints under MPC")
    p.add_argument("--horizon", type=positive_int, default=30, help="N_m in control ticks")
    p.add_argument("--ticks", type=positive_int, default=4000, help="control ticks")
    p.add_argument("--seed", type=int, default=0, help="seed of the reference stream")
    p.add_argument(
        "--solvers", nargs="+", metavar="NAME", help="qpsolvers backends; default: all installed"
    )
    p.add_argument("--no-baseline", action="store_true", help="skip CasADi + OSQP")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_json(p)
    p.set_defaults(func=_cmd_bench_mpc)


def _add_bench_workers(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "workers",
        formatter_class=HelpFormatter,
        help="parallel evaluation: the speedup of N worker processes over one, same episodes",
        description="Evaluate the same seeds with 1 worker, N workers, and 1 again, in one "
        "run. --json writes {speedup, serial_s, parallel_s, identical, success_rate, "
        "episodes, workers, load_average, ...}.",
    )
    add_policy(p)
    p.add_argument("--episodes", type=positive_int, default=8, help="episodes per run")
    p.add_argument("--workers", type=positive_int, default=2, help="workers of the parallel run")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    add_env(p)
    add_json(p)
    p.set_defaults(func=_cmd_bench_workers)


def register(bench_sub: Any) -> None:
    """Add ``env``, ``mpc`` and ``workers`` to the ``dpl-aug bench`` sub-parsers."""
    for add in (_add_bench_env, _add_bench_mpc, _add_bench_workers):
        add(bench_sub)
