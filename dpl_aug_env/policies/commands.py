"""The ``dpl-aug train``, ``dpl-aug attention`` and ``dpl-aug bench policy`` subcommands.

Argument parsing, plus the glue that turns datasets into :class:`~dpl_aug_env.policies.Episode`
lists (:func:`load_training_episodes`: Minari datasets through :mod:`dpl_aug_env.data`, imported
only then, or ``.npz`` archives). The work is done by :func:`~dpl_aug_env.policies.train_sarnn`,
:func:`~dpl_aug_env.policies.benchmark.run_policy_benchmark` and
:func:`~dpl_aug_env.policies.visualize.record_attention`.
"""

from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path
from typing import Any

from dpl_aug_env.cli import _positive_int, _write_json


def _positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def _fraction(text: str) -> float:
    value = float(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value


def _unit_fraction(text: str) -> float:
    value = float(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def load_training_episodes(
    specs: list[str], root: str | None, val_fraction: float, seed: int
) -> tuple[list[Any], list[Any] | None, dict[str, Any]]:
    """Read training data: Minari dataset ids (via :mod:`dpl_aug_env.data`) or ``.npz`` files.

    Parameters
    ----------
    specs : list of str
        Dataset ids (under ``root``) or paths ending in ``.npz``; not mixed.
    root : str, optional
        Minari datasets directory.
    val_fraction : float
        Share of episodes held out, per dataset, by episode.
    seed : int
        Seed of the split.

    Returns
    -------
    train, validation : list of Episode
        ``validation`` is None for ``.npz`` input (:func:`train_sarnn` then splits).
    summary : dict
        What was read (for the checkpoint's metadata).
    """
    from dpl_aug_env.policies.train import Episode, load_npz_episodes

    npz = [s for s in specs if s.endswith(".npz")]
    if npz and len(npz) != len(specs):
        raise ValueError("give either Minari dataset ids or .npz files, not both")
    if npz:
        episodes = [ep for path in npz for ep in load_npz_episodes(path)]
        return episodes, None, {"files": npz, "episodes": len(episodes)}
    from dpl_aug_env.data import load_sequences

    data = load_sequences(specs, root, validation_fraction=val_fraction, seed=seed)

    def convert(seq: Any) -> Episode:
        targets = getattr(seq, "actions", None)
        if targets is not None and len(targets) != len(seq.joints) - 1:
            targets = None
        return Episode(seq.images, seq.joints, targets, name=f"{seq.dataset_id}#{seq.episode_id}")

    return (
        [convert(s) for s in data.train],
        [convert(s) for s in data.validation],
        {**data.summary(), "root": root},
    )


def _command_line(name: str, args: argparse.Namespace) -> str:
    """Rebuild the command from the parsed options (for the checkpoint's metadata)."""
    words = ["dpl-aug", name]
    for key, value in sorted(vars(args).items()):
        if key in ("func", "command", "bench", "quiet", "json") or value in (None, False):
            continue
        flag = "--" + key.replace("_", "-")
        words += [flag] if value is True else [flag, str(value)]
    return shlex.join(words)


def _cmd_train(args: argparse.Namespace) -> int:
    from dpl_aug_env.policies.train import TrainConfig, loss_plot_path, train_sarnn

    specs = [s for s in args.data.split(",") if s]
    if not specs:
        raise ValueError("--data needs at least one dataset")
    train, val, summary = load_training_episodes(specs, args.root, args.val_fraction, args.seed)
    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        lr_final=args.lr_final if args.lr_final is not None else min(args.lr, 1e-4),
        point_ramp_epochs=args.point_ramp,
        image_loss_fraction=args.image_loss_fraction,
        grad_clip=args.grad_clip if args.grad_clip > 0 else None,
        val_fraction=args.val_fraction,
        seed=args.seed,
        threads=args.threads,
        targets=args.targets,
        time_limit_s=args.time_limit * 60 if args.time_limit else None,
    )
    meta = {"data": summary, "command": _command_line("train", args)}
    result = train_sarnn(
        train,
        config,
        val_episodes=val,
        init=args.init,
        out=args.out,
        progress=not args.quiet,
        metadata=meta,
    )
    m = result.metadata
    print(
        f"trained on {len(m['train_episodes'])} episodes ({m['train_frames']} frames), "
        f"{len(m['val_episodes'])} held out; best epoch {result.best_epoch}/"
        f"{m['epochs_run']} (selection loss {result.best_loss:.5f}); "
        f"{result.wall_time_s / 60:.1f} min on {m['threads']} thread(s)"
    )
    print(f"wrote {result.checkpoint} and {loss_plot_path(args.out)}")
    _write_json(
        args.json,
        {
            "checkpoint": str(result.checkpoint),
            "loss_plot": str(loss_plot_path(args.out)),
            "best_epoch": result.best_epoch,
            "best_loss": result.best_loss,
            "epochs_run": m["epochs_run"],
            "wall_time_s": result.wall_time_s,
            "threads": m["threads"],
            "train_episodes": len(m["train_episodes"]),
            "val_episodes": len(m["val_episodes"]),
            "train_frames": m["train_frames"],
            "targets": m["targets"],
            "history": result.history,
        },
    )
    return 0


def _cmd_bench_policy(args: argparse.Namespace) -> int:
    from dpl_aug_env.policies.benchmark import format_policy_benchmark, run_policy_benchmark

    drift = None
    if args.drift_data:
        train, val, _ = load_training_episodes(args.drift_data.split(","), args.root, 0.0, 0)
        episodes = (val or []) + train
        drift = [
            {"pixels": ep.images, "agent_pos": ep.joints} for ep in episodes[: args.drift_episodes]
        ]
    result = run_policy_benchmark(
        args.checkpoint,
        horizon=args.horizon,
        repeats=args.repeats,
        threads=args.threads,
        drift_episodes=drift,
    )
    print(format_policy_benchmark(result))
    _write_json(args.json, result)
    return 0


def record_attention(
    path: str | Path,
    checkpoint: str | None = None,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the SARNN policy for one episode and write its attention frames.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.mp4`` (10 fps) or ``.png`` (a contact sheet of every 5th frame).
    checkpoint : str, optional
        Checkpoint (default: the packaged one).
    seed : int
        Seed of the episode.
    env_kwargs : dict, optional
        Passed to ``gym.make``.

    Returns
    -------
    dict
        ``success``, ``steps``, ``seed``, ``out``, ``checkpoint``.
    """
    import gymnasium as gym

    from dpl_aug_env.evaluation import ENV_ID, run_episode
    from dpl_aug_env.policies.policy import SARNNPolicy
    from dpl_aug_env.policies.visualize import attention_frame, write_frames

    policy = SARNNPolicy(checkpoint)
    feature_size = policy.config.feature_size
    frames: list[Any] = []

    class _Recording:
        """Act, then draw the points the step saw on the frame it saw."""

        def reset(self) -> None:
            policy.reset()

        def act(self, obs: dict[str, Any]) -> Any:
            action = policy.act(obs)
            frames.append(
                attention_frame(
                    obs["pixels"],
                    policy.last_enc_points,
                    policy.last_dec_points,
                    feature_size=feature_size,
                )
            )
            return action

    env = gym.make(ENV_ID, **{"obs_mode": "pixels", **(env_kwargs or {})})
    try:
        result = run_episode(env, _Recording(), seed)
    finally:
        env.close()
    out = write_frames(path, frames)
    return {
        "success": result.success,
        "steps": result.steps,
        "seed": seed,
        "out": str(out),
        "checkpoint": str(policy.checkpoint.path),
    }


def _cmd_attention(args: argparse.Namespace) -> int:
    result = record_attention(args.out, checkpoint=args.checkpoint, seed=args.seed)
    status = "success" if result["success"] else "failure"
    print(f"SARNN rollout, seed {args.seed}: {status}, {result['steps']} steps; wrote {args.out}")
    _write_json(args.json, result)
    return 0


def add_subcommands(subparsers: Any) -> None:
    """Add ``train`` and ``attention`` to the ``dpl-aug`` sub-parsers."""
    p = subparsers.add_parser(
        "train",
        help="train a SARNN on demonstrations (or fine-tune one: continual learning)",
        description="Train SARNN on one or several datasets (full BPTT over episodes, held-out "
        "episodes for model selection). Writes CKPT (the best weights) and <CKPT stem>."
        "losses.png. --json writes {checkpoint, loss_plot, best_epoch, best_loss, epochs_run, "
        "wall_time_s, threads, train_episodes, val_episodes, train_frames, targets, history}.",
    )
    p.add_argument(
        "--data",
        required=True,
        metavar="DATASET[,DATASET...]",
        help="Minari dataset ids (under --root) or .npz files",
    )
    p.add_argument("--root", help="Minari datasets directory (default $MINARI_DATASETS_PATH)")
    p.add_argument("--out", required=True, metavar="CKPT", help="checkpoint to write (.pt)")
    p.add_argument("--init", metavar="CKPT", help="start from this checkpoint (fine-tuning)")
    p.add_argument("--epochs", type=_positive_int, default=300)
    p.add_argument("--batch-size", type=_positive_int, default=1, help="episodes per step")
    p.add_argument("--lr", type=_positive_float, default=3e-3, help="initial learning rate")
    p.add_argument("--lr-final", type=_positive_float, help="final learning rate (cosine)")
    p.add_argument(
        "--point-ramp",
        type=int,
        metavar="EPOCHS",
        help="epochs of the point-loss ramp (default: a quarter of --epochs; 0 with --init)",
    )
    p.add_argument(
        "--image-loss-fraction",
        type=_unit_fraction,
        default=0.5,
        metavar="F",
        help="share of steps (random per episode and epoch) with the image loss (default 0.5)",
    )
    p.add_argument(
        "--grad-clip", type=float, default=1.0, help="gradient-norm clip (0: none; default 1)"
    )
    p.add_argument("--val-fraction", type=_fraction, default=0.2, help="episodes held out")
    p.add_argument(
        "--targets",
        choices=("auto", "targets", "next_joints"),
        default="auto",
        help="joint targets: the commanded ones if the data have them (auto) or the next joints",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=_positive_int, help="torch threads (default: up to 4)")
    p.add_argument("--time-limit", type=_positive_float, metavar="MIN", help="stop after MIN")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_train)

    p = subparsers.add_parser(
        "attention",
        help="a SARNN rollout with its attention points drawn on the head-camera frames",
        description="Run the SARNN policy for one episode and write the head-camera frames "
        "with the extracted (crosses) and predicted (rings) attention points, as an mp4 or a "
        "PNG contact sheet. --json writes {success, steps, seed, out, checkpoint}.",
    )
    p.add_argument("--checkpoint", help="checkpoint (default: the packaged one)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/attention.mp4", help="output .mp4 or .png")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_attention)


def add_bench_subcommands(bench_sub: Any) -> None:
    """Add ``policy`` to the ``dpl-aug bench`` sub-parsers."""
    p = bench_sub.add_parser(
        "policy",
        help="SARNN act/reference time: the fast path against plain eager PyTorch",
        description="--json writes {act_median_s, reference_median_s, plain_act_median_s, "
        "plain_reference_median_s, act_speedup, reference_speedup, reference_image_median_s, "
        "max_abs_diff_act, threads, horizon, loadavg, ...}; see docs/policies.md.",
    )
    p.add_argument("--checkpoint", help="checkpoint (default: the packaged one)")
    p.add_argument("--horizon", type=_positive_int, default=5, help="reference length")
    p.add_argument("--repeats", type=_positive_int, default=300)
    p.add_argument("--threads", type=_positive_int, default=1)
    p.add_argument(
        "--drift-data",
        metavar="DATASET[,DATASET...]",
        help="also measure points- vs image-mode reference drift on these episodes",
    )
    p.add_argument("--drift-episodes", type=_positive_int, default=2)
    p.add_argument("--root", help="Minari datasets directory")
    p.add_argument("--json", metavar="PATH")
    p.set_defaults(func=_cmd_bench_policy)


__all__ = ["add_bench_subcommands", "add_subcommands", "load_training_episodes", "record_attention"]
