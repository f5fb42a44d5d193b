"""``dpl-aug backends``: the MPC on every QP backend with the policy in the loop."""

from __future__ import annotations

import argparse
from typing import Any

from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_backend,
    add_checkpoint,
    add_env,
    add_episodes,
    add_json,
    add_policy,
    add_seed,
    add_workers,
    check_policy_checkpoint,
    load_previous,
    positive_int,
    smoother_option,
    speed,
    write_json,
)


def solver_option(text: str) -> tuple[str, str, Any]:
    """Parse ``SOLVER:KEY=VALUE`` (VALUE as ``--smoother-option`` reads it)."""
    solver, colon, rest = text.partition(":")
    if not colon or not solver or "=" not in rest:
        raise argparse.ArgumentTypeError(
            f"expected SOLVER:KEY=VALUE (e.g. highs:time_limit=0.05), got {text!r}"
        )
    key, value = smoother_option(rest)
    return solver, key, value


def _solver_options(items: list[tuple[str, str, Any]] | None) -> dict[str, dict[str, Any]]:
    options: dict[str, dict[str, Any]] = {}
    for solver, key, value in items or []:
        options.setdefault(solver, {})[key] = value
    return options


def _cmd_backends(args: argparse.Namespace) -> int:
    from dpl_aug_env.qp_backends import format_backends, run_backend_comparison

    check_policy_checkpoint(args)
    result = run_backend_comparison(
        args.policy,
        speeds=args.speeds,
        solvers=args.solvers,
        episodes=args.episodes,
        first_seed=args.seed,
        preview=args.preview,
        checkpoint=args.checkpoint,
        env_id=args.env,
        workers=args.workers,
        backend=args.backend,
        previous=load_previous(args.json, args.overwrite),
        on_seed=lambda partial: write_json(args.json, partial, quiet=True, args=args),
        solver_options=_solver_options(args.solver_option),
    )
    print(format_backends(result))
    write_json(args.json, result, args=args)
    return 0


def register(sub: Any) -> None:
    """Add ``backends``."""
    from dpl_aug_env.playback import MPC_PREVIEW
    from dpl_aug_env.qp_backends import DEPARTURE_WINDOW_S, REFERENCE_SOLVER

    p = sub.add_parser(
        "backends",
        formatter_class=HelpFormatter,
        help="the MPC on every QP backend in closed loop: success, departure, tick times",
        description="Run the policy through the MPC on each QP backend, at each speed, on the "
        f"same seeds. Per seed, each backend's episode is compared with {REFERENCE_SOLVER}'s "
        f"(the first of --solvers): the largest setpoint difference over the first "
        f"{DEPARTURE_WINDOW_S:g} s, and whether the outcome differs. --json writes {{settings, "
        "backends: [{speed, solver, success_rate, success_ci95, outcome_differs, "
        "departure_max_rad, departure_median_rad, fallbacks, solver_errors, solver_warnings, "
        "tick_time_median_s, tick_time_p99_s, ticks_over_period, ...}], seeds_done}, after "
        "every seed; a rerun with the same settings resumes from it.",
    )
    add_policy(p, default="sarnn")
    add_episodes(p, 20, "seeds per speed")
    add_seed(p, what="first seed")
    p.add_argument("--speeds", type=speed, nargs="+", default=[2.0, 4.0], help="speed multipliers")
    p.add_argument(
        "--solvers",
        nargs="+",
        metavar="NAME",
        help=f"qpsolvers backends, the first the reference (default: every installed one, "
        f"{REFERENCE_SOLVER} first)",
    )
    p.add_argument(
        "--solver-option",
        type=solver_option,
        action="append",
        metavar="SOLVER:KEY=VALUE",
        help="an option of one backend only, repeatable (e.g. highs:time_limit=0.05, a time "
        "limit per solve in seconds)",
    )
    p.add_argument(
        "--preview", type=positive_int, default=MPC_PREVIEW, help="waypoints per step (MPC)"
    )
    add_checkpoint(p)
    add_json(p)
    p.add_argument("--overwrite", action="store_true", help="start again, ignoring --json")
    add_workers(p)
    add_backend(p)
    add_env(p)
    p.set_defaults(func=_cmd_backends)
