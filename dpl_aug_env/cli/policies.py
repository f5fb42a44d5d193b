"""``dpl-aug train`` and ``bench policy``: argument parsing only.

The work is done by :func:`~dpl_aug_env.policies.train_sarnn`,
:func:`~dpl_aug_env.data.load_training_episodes` and
:func:`~dpl_aug_env.policies.benchmark.run_policy_benchmark`.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from dpl_aug_env.cli.args import (
    HelpFormatter,
    add_checkpoint,
    add_json,
    existing_file,
    fraction,
    non_negative_float,
    positive_float,
    positive_int,
    unit_fraction,
    write_json,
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


def _train_config(args: argparse.Namespace) -> Any:
    """Return the :class:`TrainConfig` of the recipe options (:func:`_add_recipe_options`)."""
    from dpl_aug_env.policies.augment import ImageAugmentation
    from dpl_aug_env.policies.train import TrainConfig

    if args.no_image_augmentation and args.image_shift:
        raise ValueError("--image-shift is an image augmentation; drop --no-image-augmentation")
    augmentation = None if args.no_image_augmentation else ImageAugmentation(shift=args.image_shift)
    extra = {"image_augmentation": augmentation}
    return TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        lr_final=args.lr_final if args.lr_final is not None else min(args.lr, 1e-4),
        point_ramp_epochs=args.point_ramp,
        image_loss_fraction=args.image_loss_fraction,
        foreground_weight=args.foreground_weight,
        image_weight=args.image_weight,
        point_noise=args.point_noise,
        grad_clip=args.grad_clip if args.grad_clip > 0 else None,
        val_fraction=args.val_fraction,
        seed=args.seed,
        threads=args.threads,
        targets=args.targets,
        time_limit_s=args.time_limit * 60 if args.time_limit else None,
        conv_precision=args.conv_precision,
        freeze_attention=args.freeze_attention,
        **extra,
    )


def _model_overrides(args: argparse.Namespace) -> dict[str, Any] | None:
    """Return the architecture options given (:func:`_add_model_options`), None for defaults."""
    overrides = {
        "k_dim": args.attention_points,
        "heatmap_size": args.heatmap_size,
        "temperature": args.softmax_temperature,
        "rec_dim": args.lstm_size,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return overrides or None


_ENCODER_OPTIONS = {"k_dim": "--attention-points", "temperature": "--softmax-temperature"}
"""The architecture options that shape the position encoder (refused with --attention-init)."""


def _fresh_architecture(args: argparse.Namespace, train: Any) -> Any:
    """Return the SARNNConfig the architecture options ask for, None for the default one.

    Raises
    ------
    ValueError
        Architecture options with ``--init``, or options that shape the position encoder with
        ``--attention-init``.
    """
    from dpl_aug_env.policies.checkpoint import load_checkpoint
    from dpl_aug_env.policies.train import config_around_encoder, fresh_model_config

    overrides = _model_overrides(args)
    if overrides is None:
        return None
    if args.init is not None:
        raise ValueError(
            "--attention-points, --heatmap-size, --softmax-temperature and --lstm-size make a "
            "new model; --init fine-tunes a checkpoint, whose architecture is fixed"
        )
    if args.attention_init is None:
        return fresh_model_config(train, **overrides)
    fixed = [flag for key, flag in _ENCODER_OPTIONS.items() if key in overrides]
    if fixed:
        raise ValueError(
            f"{' and '.join(fixed)} shape the position encoder that --attention-init provides; "
            "around it only --lstm-size and --heatmap-size can change"
        )
    return config_around_encoder(load_checkpoint(args.attention_init).model_config, **overrides)


def _cmd_train(args: argparse.Namespace) -> int:
    from dpl_aug_env.data import load_training_episodes
    from dpl_aug_env.policies.train import loss_plot_path, train_sarnn

    specs = [s for s in args.data.split(",") if s]
    if not specs:
        raise ValueError("--data needs at least one dataset")
    if args.freeze_attention and args.init is None and args.attention_init is None:
        raise ValueError(
            "--freeze-attention keeps a trained position encoder: give --init CKPT or "
            "--attention-init CKPT"
        )
    if args.attention_init is not None and args.init is not None:
        raise ValueError(
            "--attention-init starts a fresh model with that checkpoint's attention; --init "
            "fine-tunes a whole checkpoint: give one of them"
        )
    for spec in specs:
        if spec.endswith(".npz") and not Path(spec).is_file():
            raise ValueError(f"--data: no such file: {spec}")
    train, val, summary = load_training_episodes(
        specs, args.root, args.val_fraction, args.seed, max_episodes=args.max_episodes
    )
    config = _train_config(args)
    model_config = _fresh_architecture(args, train)
    env_ids = set(summary.get("env_ids") or ())
    meta = {
        "data": summary,
        "env_id": env_ids.pop() if len(env_ids) == 1 else None,
        "command": _command_line("train", args),
    }
    result = train_sarnn(
        train,
        config,
        val_episodes=val,
        init=args.init,
        attention_init=args.attention_init,
        model_config=model_config,
        out=args.out,
        resume=args.resume,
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
    write_json(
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
        args=args,
        checkpoint=str(result.checkpoint),
    )
    return 0


def _cmd_bench_policy(args: argparse.Namespace) -> int:
    from dpl_aug_env.data import load_training_episodes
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
    write_json(args.json, result, args=args)
    return 0


def _cmd_bench_train(args: argparse.Namespace) -> int:
    from dpl_aug_env.policies.train_benchmark import (
        format_training_benchmark,
        run_training_benchmark,
    )

    result = run_training_benchmark(frames=args.frames, repeats=args.repeats, threads=args.threads)
    print(format_training_benchmark(result))
    write_json(args.json, result, args=args)
    return 0


def _add_recipe_options(p: argparse.ArgumentParser) -> None:
    """Add the training recipe's options (read back by :func:`_train_config`)."""
    p.add_argument("--epochs", type=positive_int, default=300, help="epochs at most")
    p.add_argument("--batch-size", type=positive_int, default=1, help="episodes per step")
    p.add_argument("--lr", type=positive_float, default=3e-3, help="initial learning rate")
    p.add_argument("--lr-final", type=positive_float, help="final learning rate (cosine)")
    p.add_argument(
        "--point-ramp",
        type=int,
        metavar="EPOCHS",
        help="epochs of the point-loss ramp (default: a quarter of --epochs; 0 with --init)",
    )
    p.add_argument(
        "--image-loss-fraction",
        type=unit_fraction,
        default=0.5,
        metavar="F",
        help="share of steps (random per episode and epoch) with the image loss (default 0.5)",
    )
    p.add_argument(
        "--foreground-weight",
        type=non_negative_float,
        default=0.0,
        metavar="W",
        help="extra image-loss weight of pixels away from the median frame (the garment, the "
        "arm); 0: plain MSE (default)",
    )
    p.add_argument(
        "--image-weight",
        type=non_negative_float,
        default=0.1,
        metavar="W",
        help="weight of the image loss (default 0.1, the reference's; 0: the image encoder and "
        "decoder do not train)",
    )
    p.add_argument(
        "--no-image-augmentation",
        action="store_true",
        help="no colour jitter, erasing or noise on the input frames",
    )
    p.add_argument(
        "--image-shift",
        type=int,
        default=0,
        metavar="PX",
        help="random shift of each training sequence by up to PX pixels (DrQ's; 0: none, the "
        "reference's), with the colour jitter, erasing and noise",
    )
    p.add_argument(
        "--point-noise",
        type=non_negative_float,
        default=0.0,
        metavar="STD",
        help="Gaussian noise on the attention points fed to the LSTM, image units (1/64: a "
        "pixel; default 0). With --freeze-attention, --image-weight 0 and "
        "--no-image-augmentation the points are computed once and epochs take seconds",
    )
    p.add_argument(
        "--grad-clip", type=float, default=1.0, help="gradient-norm clip (0: none; default 1)"
    )
    p.add_argument("--val-fraction", type=fraction, default=0.2, help="episodes held out")
    p.add_argument(
        "--targets",
        choices=("auto", "targets", "next_joints"),
        default="auto",
        help="joint targets: the commanded ones if the data have them (auto) or the next joints",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the split and the training")
    p.add_argument("--threads", type=positive_int, help="torch threads (default: up to 4)")
    p.add_argument("--time-limit", type=positive_float, metavar="MIN", help="stop after MIN")
    p.add_argument(
        "--conv-precision",
        choices=("float32", "bfloat16"),
        default="float32",
        help="the convolutions' arithmetic while training (bfloat16: faster on CPUs with bf16 "
        "units; weights stay float32)",
    )
    p.add_argument(
        "--attention-init",
        metavar="CKPT",
        type=existing_file,
        help="a fresh model with this checkpoint's position encoder (its attention points) and "
        "architecture; the rest drawn under --seed",
    )
    p.add_argument(
        "--freeze-attention",
        action="store_true",
        help="keep the position encoder of --init or --attention-init and train the rest",
    )


def _add_model_options(p: argparse.ArgumentParser) -> None:
    """Add the architecture options of a fresh SARNN (read back by :func:`_model_overrides`)."""
    p.add_argument(
        "--attention-points", type=positive_int, metavar="K", help="attention points (default 5)"
    )
    p.add_argument(
        "--heatmap-size",
        type=positive_float,
        metavar="S",
        help="heatmap width exp(-d^2 / S), d in feature-map units (default 0.1, the reference's)",
    )
    p.add_argument(
        "--softmax-temperature",
        type=positive_float,
        metavar="T",
        help="spatial-softmax temperature (default 1e-4, the reference's: nearly an argmax)",
    )
    p.add_argument(
        "--lstm-size",
        type=positive_int,
        metavar="H",
        help="LSTM hidden units (default 50, the reference's); allowed with --attention-init",
    )


def _add_train(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        formatter_class=HelpFormatter,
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
    p.add_argument(
        "--init",
        metavar="CKPT",
        type=existing_file,
        help="start from this checkpoint (fine-tuning); default: from scratch",
    )
    _add_recipe_options(p)
    _add_model_options(p)
    p.add_argument(
        "--max-episodes",
        type=positive_int,
        metavar="N",
        help="use only each dataset's first N episodes (the split is the whole dataset's, cut "
        "to them: both sets nest across N, for a curve over the number of demonstrations)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a stopped run of the same command from its last finished epoch (the "
        "state in <CKPT stem>.resume.pt, written after every epoch); bit-identical to an "
        "uninterrupted run",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_json(p)
    p.set_defaults(func=_cmd_train)


def _add_bench_policy(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "policy",
        formatter_class=HelpFormatter,
        help="SARNN act/reference time: the fast path against plain eager PyTorch",
        description="--json writes {act_median_s, reference_median_s, plain_act_median_s, "
        "plain_reference_median_s, act_speedup, reference_speedup, reference_image_median_s, "
        "max_abs_diff_act, threads, horizon, loadavg, ...}; see docs/policies.md.",
    )
    add_checkpoint(p)
    p.add_argument("--horizon", type=positive_int, default=5, help="reference length")
    p.add_argument("--repeats", type=positive_int, default=300, help="timed calls per path")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    p.add_argument(
        "--drift-data",
        metavar="DATASET[,DATASET...]",
        help="also measure points- vs image-mode reference drift on these episodes",
    )
    p.add_argument(
        "--drift-episodes", type=positive_int, default=2, help="episodes of the drift measurement"
    )
    p.add_argument("--root", help="Minari datasets directory")
    add_json(p)
    p.set_defaults(func=_cmd_bench_policy)


def _add_bench_train(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "train",
        formatter_class=HelpFormatter,
        help="SARNN training-step time per convolution precision (float32, bfloat16)",
        description="--json writes {ms_per_frame: {precision: ms}, speedup_vs_float32, frames, "
        "repeats, threads, loadavg, torch, cpu_capability, native_bfloat16}; see docs/policies.md.",
    )
    p.add_argument("--frames", type=positive_int, default=300, help="frames of the episode")
    p.add_argument("--repeats", type=positive_int, default=5, help="timed steps per precision")
    p.add_argument("--threads", type=positive_int, default=2, help="torch threads")
    add_json(p)
    p.set_defaults(func=_cmd_bench_train)


def register(subparsers: Any, bench_sub: Any) -> None:
    """Add ``train`` to ``dpl-aug``, ``policy`` and ``train`` to ``dpl-aug bench``."""
    _add_train(subparsers)
    _add_bench_policy(bench_sub)
    _add_bench_train(bench_sub)
