"""``dpl-aug recipe``: a packaged SARNN's recipe end to end; argument parsing only.

The work is done by :func:`~dpl_aug_env.policies.recipe.run_recipe`.
"""

from __future__ import annotations

import argparse
import shlex
from dataclasses import replace
from typing import Any

from dpl_aug_env.cli.args import HelpFormatter, positive_int, write_json


def _dataset_ids(text: str) -> tuple[str, ...]:
    ids = tuple(s for s in text.split(",") if s)
    if not ids:
        raise argparse.ArgumentTypeError("give at least one dataset id")
    return ids


def _command_line(args: argparse.Namespace) -> str:
    """Rebuild the command from the parsed options (for the checkpoint's metadata)."""
    words = ["dpl-aug", "recipe", args.name]
    for key, value in sorted(vars(args).items()):
        if key in ("func", "command", "name", "quiet", "json") or value in (None, False):
            continue
        text = ",".join(value) if isinstance(value, tuple) else str(value)
        words += ["--" + key.replace("_", "-")] + ([] if value is True else [text])
    return shlex.join(words)


def _cmd_recipe(args: argparse.Namespace) -> int:
    from dpl_aug_env.policies.recipe import recipe_config, run_recipe

    base = recipe_config(args.name)
    changes: dict[str, Any] = {
        key: value
        for key, value in {
            "data": args.data,
            "encoder_data": args.encoder_data,
            "epochs": args.epochs,
            "threads": args.threads,
            "workers": args.workers,
            "max_episodes": args.max_episodes,
        }.items()
        if value is not None
    }
    encoder = {"epochs": args.encoder_epochs, "threads": args.threads}
    encoder = {key: value for key, value in encoder.items() if value is not None}
    if encoder:
        changes["encoder"] = replace(base.encoder, **encoder)
    config = replace(base, **changes)
    out = args.out or f"{args.work_dir}/sarnn.pt"
    result = run_recipe(
        config,
        out,
        root=args.root,
        work_dir=args.work_dir,
        command=_command_line(args),
        progress=not args.quiet,
        log=(lambda line: None) if args.quiet else print,
    )
    write_json(args.json, result)
    return 0


def register(subparsers: Any) -> None:
    """Add ``recipe`` to ``dpl-aug``."""
    from dpl_aug_env.policies.recipe import RECIPES

    p = subparsers.add_parser(
        "recipe",
        formatter_class=HelpFormatter,
        help="make a packaged SARNN by its recipe (attention targets, encoder, recurrent half)",
        description="Make a SARNN by a named recipe from recorded demonstrations: rerun the "
        "encoder's demonstrations for their attention targets (WORK_DIR/states), train the "
        "position encoder onto them (WORK_DIR/attention_encoder.pt and .json), then train a "
        "fresh SARNN around it, held fixed (--out). Steps already done with the same settings "
        "in WORK_DIR are reused. v1-default made sarnn_garment_v1_points240.pt (about 40 min "
        "on 2 cores after the demonstrations; docs/checkpoints.md); v1-rooms is the same recipe "
        "on demonstrations recorded in training rooms (dpl-aug demos --appearance train; "
        "docs/unseen_room.md). --json writes {checkpoint, "
        "encoder, encoder_report, best_epoch, best_loss, wall_time_s, recipe}.",
    )
    p.add_argument("name", choices=sorted(RECIPES), help="the recipe")
    p.add_argument("--root", help="Minari datasets directory (default $MINARI_DATASETS_PATH)")
    p.add_argument("--work-dir", required=True, metavar="DIR", help="states, encoder, report")
    p.add_argument("--out", metavar="CKPT", help="SARNN checkpoint to write (default DIR/sarnn.pt)")
    p.add_argument(
        "--data",
        type=_dataset_ids,
        metavar="DATASET[,DATASET...]",
        help="datasets of the recurrent half (default: the recipe's, e.g. v1-default's three)",
    )
    p.add_argument(
        "--encoder-data",
        type=_dataset_ids,
        metavar="DATASET[,DATASET...]",
        help="datasets of the encoder (default: the recipe's, e.g. v1-default's first two)",
    )
    p.add_argument("--epochs", type=positive_int, help="recurrent half's epochs (default 300)")
    p.add_argument("--encoder-epochs", type=positive_int, help="encoder's epochs (default 8)")
    p.add_argument("--threads", type=positive_int, help="threads of both trainings (default 2)")
    p.add_argument("--workers", type=positive_int, help="processes of the rerun (default 2)")
    p.add_argument(
        "--max-episodes", type=positive_int, metavar="N", help="only each dataset's first N"
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--json", metavar="PATH", help="write the result here")
    p.set_defaults(func=_cmd_recipe)
