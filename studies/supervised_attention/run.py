r"""Teach SARNN's position encoder to put its attention points on the garment, the hand, the basket.

``studies/oracle_attention`` shows what SARNN's LSTM could do with its points on the right
things. This study asks whether SARNN's own position encoder (three 3 x 3 convolutions and a
spatial softmax on the 64 x 64 head-camera image) can find those things: it trains the encoder
alone onto targets projected from the demonstrations' rerun states and reports, on the held-out
demonstrations' frames, how often each point lies within 4 px of its target.

The work is the package's: :func:`dpl_aug_env.policies.attention_targets.collect_states` (the
rerun states) and :func:`dpl_aug_env.policies.attention_encoder.train_encoder` (the encoder),
the first two steps of ``dpl-aug recipe v1-default``, which chains them with the SARNN around
the encoder. This script runs the two steps alone, as the study did, and writes their report.

Run from the repository's root (about 80 s per epoch of 128 demonstrations on 2 cores)::

    .venv/bin/python studies/supervised_attention/run.py \
        --data dpl_aug_env/demos-v1 dpl_aug_env/demos-v1-more-v0 --epochs 8 \
        --out runs/attention_encoder.pt \
        --json studies/supervised_attention/results/supervised_attention.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import dpl_aug_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dpl_aug_env.data.loader import load_sequences
from dpl_aug_env.policies.attention_encoder import (
    VALIDATION_FRACTION,
    EncoderConfig,
    train_encoder,
)
from dpl_aug_env.policies.attention_targets import collect_states


def main() -> None:
    """Rerun the states (unless cached), train the encoder, report, save the checkpoint."""
    defaults = EncoderConfig()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", default=["dpl_aug_env/demos-v1"])
    parser.add_argument("--root", default="out/data")
    parser.add_argument("--max-episodes", type=int, help="only each dataset's first N")
    parser.add_argument("--states-dir", default="runs/oracle/states")
    parser.add_argument("--workers", type=int, default=2, help="processes of the rerun")
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--batch", type=int, default=defaults.batch)
    parser.add_argument("--lr", type=float, default=defaults.lr)
    parser.add_argument("--softmax-temperature", type=float, default=defaults.softmax_temperature)
    parser.add_argument("--threads", type=int, default=defaults.threads)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--out", default="runs/attention_encoder.pt")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    config = EncoderConfig(epochs=args.epochs, batch=args.batch, lr=args.lr,
                           softmax_temperature=args.softmax_temperature, threads=args.threads,
                           seed=args.seed)  # fmt: skip
    data = load_sequences(args.data, args.root, validation_fraction=VALIDATION_FRACTION, seed=0,
                          max_episodes=args.max_episodes)  # fmt: skip
    (env_id,) = set(data.summary()["env_ids"])
    collect_states(list(data.train) + list(data.validation), env_id, args.states_dir,
                   args.workers)  # fmt: skip
    report = train_encoder(args.data, args.root, args.states_dir, args.out, config,
                           max_episodes=args.max_episodes)  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
