"""``dpl-aug evaluate``, ``compare``, ``table1``, ``video``, ``attention``, ``demo``: parsing."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_appearance,
    add_backend,
    add_checkpoint,
    add_env,
    add_episodes,
    add_garment_resolution,
    add_json,
    add_playback_options,
    add_policy,
    add_seed,
    add_workers,
    appearance_kwargs,
    check_policy_checkpoint,
    load_previous,
    playback_from_args,
    positive_int,
    preview_of,
    smoother_options_of,
    speed,
    write_json,
)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from dpl_aug_env.evaluation import evaluate

    check_policy_checkpoint(args)
    smoothing = playback_from_args(args)
    result = evaluate(
        args.policy,
        episodes=args.episodes,
        first_seed=args.seed,
        env_kwargs={
            "obs_mode": "state",
            "garment_resolution": args.garment_resolution,
            **appearance_kwargs(args),
        },
        checkpoint=args.checkpoint,
        workers=args.workers,
        backend=args.backend,
        env_id=args.env,
        pixels=args.pixels,
        replay_seed=args.replay_seed,
        max_steps=args.max_steps,
        smoothing=smoothing,
    )
    print(result.summary())
    write_json(args.json, result.to_json(), args=args)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from dpl_aug_env.evaluation import compare_results, format_comparison

    results = []
    for path in (args.first, args.second):
        try:
            results.append(json.loads(Path(path).read_text()))
        except FileNotFoundError:
            raise FileNotFoundError(f"no evaluate result at {path}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ValueError(f"{path} is not a JSON file ({error})") from None
    comparison = compare_results(*results)
    print(format_comparison(comparison))
    write_json(args.json, comparison, args=args)
    return 0


def _cmd_table1(args: argparse.Namespace) -> int:
    from dpl_aug_env.table1 import format_table1, run_table1, select_conditions

    check_policy_checkpoint(args)
    conditions = select_conditions(args.speeds, args.smoothers)
    if args.smoother_option:
        from dpl_aug_env.table1 import with_mpc_options

        conditions = with_mpc_options(conditions, smoother_options_of(args))
    previous, previous_traces, save = load_previous(args.json, args.overwrite), None, None
    if args.json is not None:
        from dpl_aug_env.table1 import load_traces, save_traces

        json_path = Path(args.json)
        traces_path = json_path.with_name(json_path.stem + ".traces.npz")
        if previous is not None:
            previous_traces = load_traces(traces_path)

        def save(partial: dict[str, Any], traces: dict[str, Any]) -> None:
            write_json(args.json, partial, quiet=True, args=args)
            save_traces(traces_path, traces)

    result, traces = run_table1(
        args.policy,
        episodes=args.episodes,
        first_seed=args.seed,
        conditions=conditions,
        preview=preview_of("mpc", args.preview),
        checkpoint=args.checkpoint,
        previous=previous,
        previous_traces=previous_traces,
        on_condition=save,
        workers=args.workers,
        backend=args.backend,
        env_id=args.env,
        pixels=args.pixels,
        env_kwargs=appearance_kwargs(args) or None,
    )
    print(format_table1(result))
    plots_dir = args.plots
    if plots_dir is None and args.json is not None:
        plots_dir = str(Path(args.json).parent)
    if plots_dir is not None:
        from dpl_aug_env.table1 import write_figures, write_speed_figure

        written = list(
            write_figures(
                traces, args.speeds, plots_dir, policy=args.policy, seed=args.seed
            ).values()
        )
        written += [p for p in [write_speed_figure(result, plots_dir)] if p is not None]
        for path in written:
            print(f"wrote {path}")
        result["figures"] = [str(path) for path in written]
    write_json(args.json, result, args=args)
    return 0


def _cmd_video(args: argparse.Namespace) -> int:
    from dpl_aug_env.video import record_rollout

    check_policy_checkpoint(args)
    result = record_rollout(
        Path(args.out),
        policy=args.policy,
        seed=args.seed,
        playback=playback_from_args(args),
        checkpoint=args.checkpoint,
        fast=args.fast,
        max_steps=args.max_steps,
        env_id=args.env,
        env_kwargs=appearance_kwargs(args),
    )
    status = "success" if result["success"] else "failure"
    print(
        f"{result['policy']} at {result['speed']:g}x ({result['smoother'] or 'env'}), seed "
        f"{result['seed']}: {status}, {result['steps']} steps; wrote {result['video']}"
    )
    write_json(args.json, result, args=args)
    return 0


def _cmd_attention(args: argparse.Namespace) -> int:
    if args.episodes is not None:
        return _measure_attention(args)
    from dpl_aug_env.video import record_attention

    result = record_attention(args.out, checkpoint=args.checkpoint, seed=args.seed,
                              env_kwargs=appearance_kwargs(args), env_id=args.env)  # fmt: skip
    status = "success" if result["success"] else "failure"
    print(f"SARNN rollout, seed {args.seed}: {status}, {result['steps']} steps; wrote {args.out}")
    write_json(args.json, result, args=args)
    return 0


def _measure_attention(args: argparse.Namespace) -> int:
    from dpl_aug_env.policies.attention import measure_attention

    seeds = range(args.seed, args.seed + args.episodes)
    room = appearance_kwargs(args)
    result = measure_attention(args.checkpoint, seeds, env_id=args.env, pixels=args.pixels,
                               max_steps=args.max_steps, env_kwargs=room)  # fmt: skip
    result["appearance"] = args.appearance
    radius = result["radius_px"]
    print(f"SARNN attention on {args.env}, {args.appearance} room, seeds {seeds.start}-"
          f"{seeds.stop - 1} ({args.pixels}):")  # fmt: skip
    for name, when in (
        ("garment", "before the first grasp"),
        ("gripper", "on every frame"),
        ("basket", "on every frame"),
    ):
        entry = result[name]
        if not entry["frames"]:
            print(f"  {name}: no frames {when}")
            continue
        medians = ", ".join(f"{m:.1f}" for m in entry["per_point_median_px"])
        print(
            f"  {name} ({when}, {entry['frames']} frames): some point within {radius:g} px on "
            f"{100 * entry['fraction_with_a_point_within']:.0f} %; median distance per point "
            f"[px]: {medians}"
        )
    write_json(args.json, result, args=args)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from dpl_aug_env.demo import run_demo

    result = run_demo(
        args.out,
        playback=playback_from_args(args, speed=2.0, smoother="mpc"),
        episodes=args.episodes,
        first_seed=args.seed,
        checkpoint=args.checkpoint,
        fast=args.fast,
        workers=args.workers,
        env_id=args.env,
    )
    print(result["table"])
    print()
    for name in ("table1_json", "video", *(f"figure{i}" for i in (4, 5))):
        if result.get(name):
            print(f"{name}: {result[name]}")
    print(f"demo finished in {result['wall_time_s'] / 60:.1f} min")
    write_json(args.json, result, args=args)
    return 0


def _add_pixels(p: argparse.ArgumentParser, what: str) -> None:
    from dpl_aug_env.rollout import PIXEL_MODES

    p.add_argument("--pixels", choices=PIXEL_MODES, default="live", help=what)


def _add_max_steps(
    p: argparse.ArgumentParser, what: str = "policy steps per episode at most"
) -> None:
    p.add_argument("--max-steps", type=positive_int, help=what)


def _add_evaluate(sub: Any) -> None:
    from dpl_aug_env.policies.factory import REPLAY_SEED

    p = sub.add_parser(
        "evaluate",
        formatter_class=HelpFormatter,
        help="success rate (with its Wilson interval) and task time of a policy",
        description="Run a policy for N episodes (seeds SEED, SEED+1, ...). --json writes "
        "{policy, success_rate, success_ci95, mean_task_time_s, episodes, "
        "episodes_without_arm_washer_contact, stages, env_id, pixels, "
        "checkpoint, checkpoint_sha256, first_seed, kernels, per_episode} "
        "(and speed, smoother, preview, smoother_options with --speed or --smoother); "
        "kernels names the CPU and the "
        "numerical kernels the run used (dpl_aug_env.machine); stages counts the episodes "
        "by the furthest stage reached (not_grasped, grasped, out_of_drum, in_basket, "
        "success), and the printed summary names where the failures stopped. With --speed "
        "or --smoother the episodes run through SpeedSmoothingWrapper.",
    )
    add_policy(p)
    add_episodes(p, 50)
    add_seed(p)
    add_garment_resolution(p)
    add_checkpoint(p)
    _add_pixels(
        p,
        "what a pixel policy sees: the live camera, the reset frame throughout "
        "(frozen), or another seed's reset frame throughout (shuffled)",
    )
    p.add_argument(
        "--replay-seed",
        type=int,
        default=REPLAY_SEED,
        help="--policy replay: the seed whose demonstration is replayed open loop on every seed",
    )
    _add_max_steps(
        p, "policy steps per episode at most (default: the env's limit; cut short: failure)"
    )
    add_playback_options(p)
    add_workers(p)
    add_backend(p)
    add_env(p)
    add_appearance(p)
    add_json(p)
    p.set_defaults(func=_cmd_evaluate)


def _add_compare(sub: Any) -> None:
    p = sub.add_parser(
        "compare",
        formatter_class=HelpFormatter,
        help="two evaluate results on their common seeds: both rates and the exact McNemar test",
        description="Pair two `evaluate --json` results by seed (the seeds both ran) and "
        "report each success rate with its Wilson interval on those seeds, the seeds where "
        "only one succeeds, and the exact McNemar p-value. --json writes {seeds, first, second, "
        "paired}.",
    )
    p.add_argument("first", metavar="A.json", help="an `evaluate --json` result")
    p.add_argument("second", metavar="B.json", help="another one, on the same env")
    add_json(p)
    p.set_defaults(func=_cmd_compare)


def _add_table1(sub: Any) -> None:
    from dpl_aug_env.table1 import CONDITION_NAMES

    p = sub.add_parser(
        "table1",
        formatter_class=HelpFormatter,
        help="the paper's Table I: smoothness of sped-up motion per smoother (+ Figures 4, 5)",
        description="Run the policy's 10 Hz waypoints under {linear, mpc (8 joints), mpc on "
        "joints 0-4 (the paper's set-up), zoh, minjerk, ruckig} x SPEEDS on the same seeds and "
        "print a Markdown table. --json writes {conditions: [{smoother, speed, mpc_joints, "
        "mean_abs_vel, mean_abs_acc, mean_abs_jerk, success_rate, success_ci95, "
        "mean_task_time_s, tracking_rmse, fallbacks, measured_over_setpoint_acc (measured "
        "mean |a| over the setpoints'), peak_speed_over_limit (fastest joint's peak over its "
        "velocity limit), setpoints (the commanded motion's mean |v|, |a|, |j|), ...}], "
        "reductions (with bootstrap *_ci95, the setpoints' changes and the McNemar "
        "success_test against linear), ...}; the figures go to --plots DIR (default: the "
        "JSON's folder). --preview and --smoother-option apply to the mpc and mpc5 conditions.",
    )
    add_policy(p)
    add_episodes(p, 20, "seeds per condition")
    add_seed(p)
    p.add_argument("--speeds", type=speed, nargs="+", default=[1.0, 2.0], help="speed multipliers")
    p.add_argument(
        "--smoothers",
        nargs="+",
        metavar="NAME",
        choices=CONDITION_NAMES,
        help=f"subset of {' '.join(CONDITION_NAMES)} (linear is always run); default: all",
    )
    add_playback_options(p, speed_flag=False, smoother_flag=False)
    _add_pixels(
        p,
        "what a pixel policy sees in every condition: the live camera, or the blind "
        "baselines (frozen: the reset frame throughout; shuffled: another seed's)",
    )
    add_checkpoint(p)
    p.add_argument("--plots", metavar="DIR", help="folder of the figures")
    p.add_argument(
        "--json",
        metavar="PATH",
        help="written after every condition; a rerun with the same settings resumes from it",
    )
    p.add_argument("--overwrite", action="store_true", help="start again, ignoring --json")
    add_workers(p)
    add_backend(p)
    add_env(p)
    add_appearance(p)
    p.set_defaults(func=_cmd_table1)


def _add_video(sub: Any) -> None:
    p = sub.add_parser(
        "video",
        formatter_class=HelpFormatter,
        help="an mp4 of one rollout: scene camera beside the head camera (+ attention points)",
        description="Any policy at any speed and smoother (SARNN: attention points on the head "
        "camera). --json writes {success, task_time_s, steps, seed, policy, speed, smoother, "
        "preview, smoother_options, frames, fps, video}.",
    )
    p.add_argument("--out", default="out/rollout.mp4", help="the .mp4 to write")
    add_policy(p)
    add_seed(p, what="seed of the episode")
    add_playback_options(p)
    add_checkpoint(p)
    _add_max_steps(p, "policy steps at most")
    p.add_argument("--fast", action="store_true", help="small frames")
    add_env(p)
    add_appearance(p)
    add_json(p, "the rollout's summary")
    p.set_defaults(func=_cmd_video)


def _add_attention(sub: Any) -> None:
    p = sub.add_parser(
        "attention",
        formatter_class=HelpFormatter,
        help="SARNN's attention points: drawn on one rollout, or measured over episodes",
        description="Without --episodes: run the SARNN policy for one episode and write the "
        "head-camera frames with the extracted (crosses) and predicted (rings) attention "
        "points, as an mp4 or a PNG contact sheet (--json writes {success, steps, seed, out, "
        "checkpoint}). With --episodes N: run N episodes from --seed and measure, in the "
        "policy's image, the distance of every point to the garment's projected centroid "
        "(frames before the first grasp), to the gripper's pinch point and to the basket "
        "floor's centre (every frame), from "
        "the simulator's state and the camera's pose; prints the fraction of frames with some "
        "point within 4 px of each (--json writes the figures, per point and per episode).",
    )
    add_checkpoint(p)
    add_seed(p, what="seed of the (first) episode")
    p.add_argument("--out", default="out/attention.mp4", help="output .mp4 or .png")
    p.add_argument(
        "--episodes", type=positive_int, help="measure over this many episodes (no video)"
    )
    _add_pixels(p, "what the policy sees (measuring)")
    _add_max_steps(p)
    add_env(p)
    add_appearance(p)
    add_json(p, "the summary")
    p.set_defaults(func=_cmd_attention)


def _add_demo(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        formatter_class=HelpFormatter,
        help="the main job: a short Table I with the packaged SARNN, its figures and a video",
        description="With the packaged SARNN checkpoint of --env: {linear, mpc} x {1x, 2x} on "
        "EPISODES seeds (Table I), Figures 4 and 5, and a video of the policy at 2x with MPC and "
        "its attention points, all under OUT; prints the table and the files. --preview and "
        "--smoother-option apply to the MPC. --json writes "
        "{table1_json, figure4, figure5, video, video_success, conditions, reductions, "
        "wall_time_s}.",
    )
    p.add_argument("--out", default="out/demo", help="output folder")
    add_episodes(p, 5, "seeds per condition")
    add_seed(p, what="first seed")
    add_checkpoint(p)
    add_playback_options(p, speed_flag=False, smoother_flag=False)
    p.add_argument("--fast", action="store_true", help="1 episode of 20 steps, small video (CI)")
    add_workers(p)
    add_env(p)
    add_json(p)
    p.set_defaults(func=_cmd_demo)


def _cmd_rooms(args: argparse.Namespace) -> int:
    from PIL import Image

    from dpl_aug_env.video import room_sheet

    seeds = list(range(args.seed, args.seed + args.episodes))
    sheet = room_sheet(seeds, args.appearances, size=args.size, env_id=args.env)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(sheet).save(out)
    print(f"wrote {out}: rows {', '.join(args.appearances)}; seeds {seeds[0]}-{seeds[-1]}")
    return 0


def _add_rooms(sub: Any) -> None:
    from dpl_aug_env.envs.appearance import APPEARANCES

    p = sub.add_parser(
        "rooms",
        formatter_class=HelpFormatter,
        help="a picture of the head camera's first frame in each room (--appearance)",
        description="Reset the env on SEED, SEED + 1, ... in each appearance and write the "
        "head camera's first frames as one PNG: a row per appearance, a column per seed.",
    )
    p.add_argument("out", metavar="OUT.png", help="the picture to write")
    add_episodes(p, 6, "seeds (columns)")
    add_seed(p, what="first seed")
    p.add_argument(
        "--appearances",
        nargs="+",
        choices=sorted(APPEARANCES),
        default=["default", "train", "heldout"],
        help="rooms (rows)",
    )
    p.add_argument("--size", type=positive_int, default=128, help="side of each frame [px]")
    add_env(p)
    p.set_defaults(func=_cmd_rooms)


def register(sub: Any) -> None:
    """Add ``evaluate``, ``compare``, ``table1``, ``video``, ``attention``, ``demo``, ``rooms``."""
    adders = (_add_evaluate, _add_compare, _add_table1, _add_video, _add_attention, _add_demo,
              _add_rooms)  # fmt: skip
    for add in adders:
        add(sub)
