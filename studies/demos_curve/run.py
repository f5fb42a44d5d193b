"""Success against the number of demonstrations: one SARNN per count, evaluated on fresh seeds.

Usage (the v1 curve of ``results/demos_curve_v1.json`` in this folder, with its recipe)::

    python studies/demos_curve/run.py --data dpl_aug_env/demos-v1 --root out/data \
        --counts 20,40,80 --out-dir runs/points/curve --episodes 50 --pixels live --no-replay \
        --workers 2 --train-config studies/demos_curve/recipe_v1.json \
        --attention-init dpl_aug_env/policies/checkpoints/sarnn_garment_v1_supervised.pt \
        --plot runs/points/demos_curve_v1.png --json runs/points/demos_curve_v1.json

For each count N, :func:`demos_curve.run_demos_curve` trains a SARNN on each dataset's first N
episodes with one recipe (``--train-config``: a JSON of :class:`~dpl_aug_env.policies.TrainConfig`'s
fields, as the result's ``train_config`` records it) and evaluates it on seeds ``--eval-seed``
on under each ``--pixels`` mode; the open-loop replay runs once on the same seeds. Resumable:
training continues from its per-epoch state, and an evaluation of the same checkpoint is reused.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from demos_curve import plot_demos_curve, run_demos_curve

from dpl_aug_env._jsonio import write_json
from dpl_aug_env.policies import TrainConfig
from dpl_aug_env.stats import format_rate


def _recipe(parser: argparse.ArgumentParser, path: Path | None) -> TrainConfig:
    if path is None:
        return TrainConfig()
    try:
        fields = json.loads(path.read_text())
        return TrainConfig(**fields)
    except (OSError, ValueError, TypeError) as error:
        parser.error(f"--train-config {path}: not a JSON of TrainConfig's fields ({error})")
        raise  # parser.error exits


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, metavar="DATASET[,DATASET...]",
                        help="Minari dataset ids of demonstrations (under --root)")  # fmt: skip
    parser.add_argument("--root", help="Minari datasets directory (default $MINARI_DATASETS_PATH)")
    parser.add_argument("--counts", default="20,40,80", metavar="N[,N...]", help="demonstrations")
    parser.add_argument("--out-dir", required=True, help="checkpoints and evaluations go here")
    parser.add_argument("--env", metavar="ID", help="env of the evaluations (default: the data's)")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per mode")
    parser.add_argument("--eval-seed", type=int, default=0, help="seed of the first evaluation")
    parser.add_argument("--pixels", default="live", metavar="MODE[,MODE...]",
                        help="live, frozen, shuffled")  # fmt: skip
    parser.add_argument("--no-replay", action="store_true", help="skip the replay baseline")
    parser.add_argument("--max-steps", type=int, help="policy steps per evaluation episode at most")
    parser.add_argument("--workers", type=int, default=1, help="evaluation processes")
    parser.add_argument(
        "--train-config", type=Path, metavar="JSON", help="TrainConfig fields (JSON)"
    )
    parser.add_argument("--attention-init", metavar="CKPT",
                        help="every count's model starts with this position encoder")  # fmt: skip
    parser.add_argument("--plot", metavar="PNG", help="write the curve as a figure")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--json", metavar="PATH", help="write the curve here")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Build the curve, print it and write the JSON (and the figure)."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        counts = [int(v) for v in args.counts.split(",") if v]
    except ValueError:
        parser.error(
            f"--counts must be comma-separated integers, e.g. 20,40,80; got {args.counts!r}"
        )
    given = sys.argv[1:] if argv is None else argv
    curve = run_demos_curve(
        [s for s in args.data.split(",") if s],
        counts,
        args.out_dir,
        _recipe(parser, args.train_config),
        root=args.root,
        env_id=args.env,
        episodes=args.episodes,
        first_seed=args.eval_seed,
        workers=args.workers,
        pixels=[v for v in args.pixels.split(",") if v],
        replay=not args.no_replay,
        max_steps=args.max_steps,
        progress=not args.quiet,
        command=shlex.join(["python", "studies/demos_curve/run.py", *given]),
        attention_init=args.attention_init,
    )
    for point in curve["points"]:
        rates = ", ".join(
            f"{mode} {format_rate(point[mode]['success_rate'], point[mode]['success_ci95'])}"
            for mode in curve["pixels"]
        )
        print(f"{point['demos']} demonstrations: {rates}")
    if not curve["complete"]:
        print("a training stopped at its time limit: rerun the same command to continue")
    if curve["replay"]:
        replay = curve["replay"]
        print(f"open-loop replay: {format_rate(replay['success_rate'], replay['success_ci95'])}")
    if args.plot:
        print(f"wrote {plot_demos_curve(curve, args.plot)}")
    if args.json:
        write_json(args.json, curve)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
