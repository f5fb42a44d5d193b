"""``dpl-aug demos``, ``augment``, ``downsample``, ``time-optimal``, ``bench collect``: parsing.

Each command calls :func:`dpl_aug_env.data.collect`,
:func:`dpl_aug_env.data.downsample.downsample`,
:func:`dpl_aug_env.retime.dataset_time_optimal` or
:func:`dpl_aug_env.data.benchmark.run_collect_benchmark`.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_appearance,
    add_backend,
    add_env,
    add_json,
    add_playback_options,
    appearance_kwargs,
    key_value,
    playback_from_args,
    positive_float,
    positive_int,
    write_json,
)
from dpl_aug_env.data.store import DEMOS_DATASET_ID, demos_dataset_id

JSON_KEYS = (
    "dataset_id, root (use it as MINARI_DATASETS_PATH), episodes (in the dataset), requested, "
    "added, resumed_from, attempts, successes, success_rate, complete, dataset_steps, "
    "elapsed_s, workers, backend"
)


def _add_common(p: argparse.ArgumentParser, default_seed: int = 0) -> None:
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes in the dataset")
    p.add_argument(
        "--out",
        default="data",
        help="datasets directory (MINARI_DATASETS_PATH), created if missing (default: data)",
    )
    p.add_argument("--seed", type=int, default=default_seed, help="seed of the first attempt")
    p.add_argument(
        "--keep",
        choices=("success", "all"),
        default="success",
        help="keep only successful episodes (default) or all",
    )
    p.add_argument(
        "--max-attempts",
        type=positive_int,
        help="cap on attempts (default: episodes with --keep all, else 3 x episodes)",
    )
    p.add_argument("--max-steps", type=positive_int, help="cap on policy steps per episode")
    p.add_argument("--workers", type=positive_int, default=1, help="parallel rollouts")
    add_backend(p)
    p.add_argument("--image-size", type=positive_int, default=64, help="camera image [px]")
    p.add_argument(
        "--garment-resolution", type=positive_int, default=9, help="cloth vertices per side"
    )
    p.add_argument(
        "--dataset-period", type=positive_float, default=0.1, help="period of the dataset [s]"
    )
    p.add_argument("--overwrite", action="store_true", help="replace a dataset already at the path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_env(p)
    add_json(p, "the collection's summary")


def _collect(args: argparse.Namespace, **settings: Any) -> int:
    from dpl_aug_env.data import collect

    result = collect(
        dataset_id=args.dataset_id,
        root=args.out,
        episodes=args.episodes,
        first_seed=args.seed,
        env_id=args.env,
        env_kwargs={
            "obs_mode": "pixels",
            "image_size": args.image_size,
            "garment_resolution": args.garment_resolution,
            **appearance_kwargs(args),
        },
        dataset_period=args.dataset_period,
        keep=args.keep,
        max_attempts=args.max_attempts,
        max_steps=args.max_steps,
        workers=args.workers,
        backend=args.backend,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        **settings,
    )
    rate = result.success_rate
    print(
        f"dataset {result.dataset_id} in {result.root}: {result.episodes} episodes "
        f"({result.added} added"
        + (f", resumed from {result.resumed_from}" if result.resumed_from else "")
        + f"), {result.dataset_steps} steps; {result.attempts} attempts, "
        + ("success n/a" if math.isnan(rate) else f"{rate:.0%} success")
        + f"; {result.elapsed_s:.1f} s"
    )
    if not result.complete:
        print(f"only {result.episodes} of {result.requested} episodes: --max-attempts ran out")
    print(f"load it with: MINARI_DATASETS_PATH={result.root} minari show {result.dataset_id}")
    write_json(args.json, result.to_json(), args=args)
    return 0 if result.complete else 1


def _add_source(p: argparse.ArgumentParser) -> None:
    """Add ``--data``, ``--root`` and ``--max-episodes``: a dataset that is read."""
    p.add_argument("--data", default=DEMOS_DATASET_ID, help="dataset id to read")
    p.add_argument("--root", default="data", help="datasets directory (default: data)")
    p.add_argument("--max-episodes", type=positive_int, help="only the first N episodes")


def _cmd_demos(args: argparse.Namespace) -> int:
    if args.dataset_id is None:
        args.dataset_id = demos_dataset_id(args.env)
    return _collect(args, policy=args.policy)


def _cmd_takeover(args: argparse.Namespace) -> int:
    from dpl_aug_env.policies.factory import default_checkpoint_for
    from dpl_aug_env.takeover import Takeover

    checkpoint = args.checkpoint or default_checkpoint_for(args.env)
    factory = Takeover(checkpoint, args.first_step, args.last_step, args.style)
    return _collect(args, policy=factory)


def default_augmented_id(env_id: str, speed: float, smoother: str, governed: bool = False) -> str:
    """Return the dataset id ``augment`` writes by default (``dpl_aug_env/augmented-1p5x-mpc-v1``).

    Its version is the env's, as the demonstrations' (:func:`~dpl_aug_env.data.store.
    demos_dataset_id`), so that data recorded on v0 and on v1 never share an id. A decimal point
    in the speed becomes ``p`` (Minari ids have no dots in their names); a governed collection
    is ``...-mpc-governed-vN``, so that it never meets the uniform one's.

    Raises
    ------
    ValueError
        If ``env_id`` is not of the form ``[namespace/]Name-vN``.
    """
    version = env_id.rpartition("/")[2].rpartition("-v")[2]
    if "-v" not in env_id or not version.isdigit():
        raise ValueError(f"env id {env_id!r} is not of the form [namespace/]Name-vN")
    suffix = "-governed" if governed else ""
    name = f"augmented-{speed:g}x-{smoother}{suffix}".replace(".", "p")
    return f"dpl_aug_env/{name}-v{version}"


def _cmd_augment(args: argparse.Namespace) -> int:
    playback = playback_from_args(args)  # --smoother defaults to mpc: never the bare env
    assert playback is not None
    governor = dict(args.governor) if args.governor else None
    if args.dataset_id is None:
        args.dataset_id = default_augmented_id(
            args.env, playback.speed, playback.smoother, governor is not None
        )
    return _collect(args, policy=args.policy, playback=playback, governor=governor)


def _cmd_downsample(args: argparse.Namespace) -> int:
    from dpl_aug_env.data.downsample import downsample

    result = downsample(
        args.data,
        args.factor,
        args.root,
        dataset_id=args.dataset_id,
        max_episodes=args.max_episodes,
        overwrite=args.overwrite,
    )
    print(
        f"{result.dataset_id}: {result.episodes} episodes (every {result.factor:g}-th frame of "
        f"{result.source_id}), {result.dataset_steps} steps from {result.source_steps}"
        + (f"; resumed from {result.resumed_from}" if result.resumed_from else "")
    )
    write_json(args.json, result.to_json(), args=args)
    return 0


def _cmd_time_optimal(args: argparse.Namespace) -> int:
    from dpl_aug_env.retime import dataset_time_optimal

    result = dataset_time_optimal(
        args.data, args.root, max_episodes=args.max_episodes, subdivisions=args.subdivisions
    )
    q = result["speedup_quantiles"]
    print(
        f"{result['dataset_id']}: {result['episodes']} episodes; time-optimal speed-up of the "
        f"arm path under the arm's limits: median {q['median']:.2f}x "
        f"(min {q['min']:.2f}x, 10 % {q['p10']:.2f}x, 90 % {q['p90']:.2f}x, max {q['max']:.2f}x)"
    )
    write_json(args.json, result, args=args)
    return 0


def _cmd_bench_collect(args: argparse.Namespace) -> int:
    from dpl_aug_env.data.benchmark import format_collect_benchmark, run_collect_benchmark

    result = run_collect_benchmark(
        episodes=args.episodes,
        workers=args.workers,
        first_seed=args.seed,
        image_size=args.image_size,
        garment_resolution=args.garment_resolution,
        max_steps=args.max_steps,
        env_id=args.env,
    )
    print(format_collect_benchmark(result))
    write_json(args.json, result, args=args)
    return 0


def _add_demos(subparsers: Any) -> None:
    """Add ``demos``."""
    p = subparsers.add_parser(
        "demos",
        formatter_class=HelpFormatter,
        help="record demonstrations (scripted demonstrator, 1x) as a Minari dataset",
        description="Run the scripted demonstrator at 1x and write a Minari dataset of "
        "(image, joints) at the dataset period under OUT. A rerun with the same arguments "
        f"resumes an interrupted collection. --json writes {{{JSON_KEYS}}}.",
    )
    p.add_argument(
        "--policy", choices=("expert", "expert-clean"), default="expert", help="demonstrator"
    )
    p.add_argument(
        "--dataset-id",
        help="dataset id (default: the env's, dpl_aug_env/demos-v1 for v1, "
        "dpl_aug_env/demos-v0 for v0)",
    )
    _add_common(p)
    add_appearance(p)
    p.set_defaults(func=_cmd_demos)


def _add_augment(subparsers: Any) -> None:
    """Add ``augment``."""
    from dpl_aug_env.policies.factory import POLICIES

    p = subparsers.add_parser(
        "augment",
        formatter_class=HelpFormatter,
        help="record augmented data: a policy played faster through the smoother",
        description="Run a policy through SpeedSmoothingWrapper (speed, smoother) and write "
        "the executed motion, resampled to the dataset period, as a Minari dataset under OUT "
        "(successful episodes only by default). A rerun with the same arguments resumes. "
        f"--json writes {{{JSON_KEYS}}}.",
    )
    p.add_argument(
        "--policy",
        required=True,
        help=f"a SARNN checkpoint path, or one of {', '.join(POLICIES)}",
    )
    add_playback_options(p, default_smoother="mpc", default_speed=2.0)
    p.add_argument(
        "--governor",
        type=key_value,
        action="append",
        metavar="KEY=VALUE",
        help="a speed per step instead of --speed (SpeedGovernor: max_speed=3, "
        "velocity_fraction=0.5, min_speed, gripper_speed, gripper_tolerance), repeatable",
    )
    p.add_argument(
        "--dataset-id",
        help="dataset id; default: dpl_aug_env/augmented-{speed}x-{smoother}-vN, N the env's "
        "version (1.5x: 1p5x)",
    )
    _add_common(p)
    p.set_defaults(func=_cmd_augment)


def _add_takeover(subparsers: Any) -> None:
    """Add ``takeover``."""
    p = subparsers.add_parser(
        "takeover",
        formatter_class=HelpFormatter,
        help="record recovery data: SARNN starts each episode, the demonstrator finishes it",
        description="In each episode the SARNN checkpoint plays the first k policy steps (k "
        "drawn per seed from [FIRST_STEP, LAST_STEP]), then v1's scripted demonstrator takes "
        "over from where the arm and the garment are and finishes the task; the episodes "
        "(successful ones by default) are written as a Minari dataset under OUT, each with "
        "its hand-over in the episode metadata (policy_record). A rerun with the same "
        f"arguments resumes. --json writes {{{JSON_KEYS}}}.",
    )
    p.add_argument("--checkpoint", help="the SARNN that starts (default: the env's packaged one)")
    p.add_argument("--first-step", type=int, default=20, help="earliest hand-over [policy steps]")
    p.add_argument("--last-step", type=int, default=150, help="latest hand-over [policy steps]")
    p.add_argument(
        "--style", choices=("human", "clean"), default="human", help="the demonstrator's style"
    )
    p.add_argument("--dataset-id", default="dpl_aug_env/takeover-v1-v0", help="dataset id to write")
    _add_common(p, default_seed=3000)
    p.set_defaults(func=_cmd_takeover)


def _add_downsample(subparsers: Any) -> None:
    """Add ``downsample``."""
    p = subparsers.add_parser(
        "downsample",
        formatter_class=HelpFormatter,
        help="every k-th frame of a dataset at the same period (the DemoSpeedup baseline)",
        description="Write every FACTOR-th frame of each episode of a dataset as a new dataset "
        "at the same dataset period, so that a policy trained on it moves FACTOR times as fast "
        "(nothing is smoothed or simulated again). A rerun resumes. --json writes {dataset_id, "
        "source_id, root, factor, episodes, resumed_from, dataset_steps, source_steps}.",
    )
    _add_source(p)
    p.add_argument(
        "--factor",
        type=positive_float,
        default=2.0,
        help="keep every FACTOR-th frame (> 1; 1.5: the nearest frame every 1.5 steps)",
    )
    p.add_argument(
        "--dataset-id", help="dataset id to write; default: {source id}-every{FACTOR}-v0"
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    add_json(p)
    p.set_defaults(func=_cmd_downsample)


def _add_time_optimal(subparsers: Any) -> None:
    """Add ``time-optimal``."""
    p = subparsers.add_parser(
        "time-optimal",
        formatter_class=HelpFormatter,
        help="how fast each recorded motion could go under the arm's limits (TOPP-RA)",
        description="Time-optimal retiming (toppra) of each episode's commanded arm path "
        "under the arm's velocity and acceleration limits, rest to rest; still stretches take "
        "no time, so the speed-up is an upper bound for the task. --json writes {dataset_id, "
        "period_s, episodes, limits, per_episode, speedup_quantiles}.",
    )
    _add_source(p)
    p.add_argument(
        "--subdivisions", type=positive_int, default=4, help="TOPP-RA grid points per segment"
    )
    add_json(p)
    p.set_defaults(func=_cmd_time_optimal)


def _add_bench_collect(bench_subparsers: Any) -> None:
    """Add ``bench collect``."""
    p = bench_subparsers.add_parser(
        "collect",
        formatter_class=HelpFormatter,
        help="collection overhead over a bare rollout, and parallel speedup",
        description="Roll out the demonstrator bare, then collect the same episodes with "
        "1 worker and with N workers, in one process. --json writes {overhead, speedup, "
        "identical, bare_s, collect_s, parallel_s, load_average, ...}.",
    )
    p.add_argument("--episodes", type=positive_int, default=8, help="episodes per run")
    p.add_argument("--workers", type=positive_int, default=2, help="workers of the parallel run")
    p.add_argument("--seed", type=int, default=5, help="seed of the first episode")
    p.add_argument("--image-size", type=positive_int, default=64, help="camera image [px]")
    p.add_argument(
        "--garment-resolution", type=positive_int, default=9, help="cloth vertices per side"
    )
    p.add_argument("--max-steps", type=positive_int, help="policy steps per episode at most")
    add_env(p)
    add_json(p)
    p.set_defaults(func=_cmd_bench_collect)


def register(subparsers: Any, bench_subparsers: Any | None = None) -> None:
    """Add ``demos``, ``augment``, ``takeover``, ``downsample`` and ``time-optimal`` to ``dpl-aug``.

    And ``collect`` under ``bench``.

    Parameters
    ----------
    subparsers
        The top-level sub-parsers of ``dpl-aug``.
    bench_subparsers
        The sub-parsers of ``dpl-aug bench``, if any.
    """
    _add_demos(subparsers)
    _add_augment(subparsers)
    _add_takeover(subparsers)
    _add_downsample(subparsers)
    _add_time_optimal(subparsers)
    if bench_subparsers is not None:
        _add_bench_collect(bench_subparsers)
