"""Short SARNN trainings on v1 that rank attention recipes by where their points land.

Each variant trains a fresh SARNN for a few epochs on the first demonstrations of a v1 dataset
(the recipe of the shipped v1 model otherwise: bfloat16 convolutions, a quarter of the steps with
the image loss, seed 0), then runs it closed loop on a few seeds and measures, with
:func:`dpl_aug_env.policies.attention.measure_attention`, how often some attention point is
within 4 px of the garment (before the grasp) and of the gripper. The variants differ in the
foreground weight of the image loss, the heatmap size and the spatial-softmax temperature.
A pilot ranks recipes for a long run; its figures (a few episodes of a barely trained model)
are not the policy's. Checkpoints are kept: a rerun measures again without retraining, and a
stopped training resumes.

Run from the repository's root (about 6 minutes per variant on 2 cores)::

    python studies/attention_pilots/run.py \
        --json studies/attention_pilots/results/attention_pilots.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env.data import load_training_episodes
from dpl_aug_env.policies.attention import measure_attention
from dpl_aug_env.policies.train import (
    TrainConfig,
    fresh_model_config,
    resume_state_path,
    train_sarnn,
)

VARIANTS = {
    # name: (foreground weight, heatmap size, softmax temperature)
    "A": (0.0, 0.1, 1e-4),  # the reference's architecture and loss
    "B": (20.0, 0.1, 1e-4),
    "P1": (20.0, 0.1, 1e-2),
    "P2": (20.0, 0.02, 1e-2),
}


def main() -> None:
    """Train (or reuse) each variant, measure its attention, print and write one row each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--data", default="dpl_aug_env/demos-v1")
    parser.add_argument("--root", default="out/data")
    parser.add_argument("--demos", type=int, default=30, help="first N demonstrations")
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--seeds", type=int, default=3, help="closed-loop episodes, seeds 0..")
    parser.add_argument("--max-steps", type=int, default=250)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out-dir", default="runs/pilot")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    train, val, summary = load_training_episodes(
        [args.data], args.root, 0.2, 0, max_episodes=args.demos
    )
    (env_id,) = set(summary["env_ids"])
    rows = []
    for name in args.variants:
        foreground, heatmap, temperature = VARIANTS[name]
        checkpoint = Path(args.out_dir) / f"{name}.pt"
        if not checkpoint.is_file() or resume_state_path(checkpoint).is_file():
            config = TrainConfig(
                epochs=args.epochs,
                threads=args.threads,
                seed=0,
                conv_precision="bfloat16",
                image_loss_fraction=0.25,
                foreground_weight=foreground,
            )
            model = fresh_model_config(train, heatmap_size=heatmap, temperature=temperature)
            train_sarnn(
                train,
                config,
                val_episodes=val,
                model_config=model,
                out=checkpoint,
                resume=True,
                progress=False,
                plot=False,
                metadata={"env_id": env_id},
            )
        found = measure_attention(
            str(checkpoint), seeds=range(args.seeds), env_id=env_id, max_steps=args.max_steps
        )
        row = {
            "variant": name,
            "foreground_weight": foreground,
            "heatmap_size": heatmap,
            "softmax_temperature": temperature,
            "checkpoint": str(checkpoint),
            "garment_fraction": found["garment"]["fraction_with_a_point_within"],
            "garment_frames": found["garment"]["frames"],
            "garment_median_px": found["garment"]["per_point_median_px"],
            "gripper_fraction": found["gripper"]["fraction_with_a_point_within"],
            "gripper_frames": found["gripper"]["frames"],
            "gripper_median_px": found["gripper"]["per_point_median_px"],
        }
        rows.append(row)
        print(
            f"{name}: foreground {foreground:g}, heatmap {heatmap:g}, temperature "
            f"{temperature:g}: garment {row['garment_fraction']:.1%} of {row['garment_frames']} "
            f"frames, gripper {row['gripper_fraction']:.1%} of {row['gripper_frames']}",
            flush=True,
        )
    if args.json:
        settings = {k: v for k, v in vars(args).items() if k not in ("json", "variants")}
        Path(args.json).write_text(json.dumps({"settings": settings, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
