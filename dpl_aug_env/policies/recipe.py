"""A packaged SARNN's recipe as one call: attention targets, the encoder, the recurrent half.

v1's default SARNN (``sarnn_garment_v1_points240.pt``) is made in three steps after its
demonstrations are recorded (``dpl-aug demos``):

1. **attention targets**: each demonstration of the encoder's datasets is rerun for the
   garment's state (:func:`~dpl_aug_env.policies.attention_targets.collect_states`);
2. **encoder**: SARNN's position encoder is trained onto the garment, the pinch point and the
   basket (:func:`~dpl_aug_env.policies.attention_encoder.train_encoder`);
3. **recurrent half**: a fresh SARNN around that encoder, held fixed, trained on the joint and
   point losses only (:func:`~dpl_aug_env.policies.train.train_sarnn` with ``attention_init``,
   ``freeze_attention``, ``image_weight=0`` and no image augmentation, so the points are
   computed once and an epoch costs the LSTM's unrolling alone).

:func:`run_recipe` chains them in a work directory (``states/``, ``attention_encoder.pt`` and
its report ``attention_encoder.json``), reusing what a previous call with the same settings
left there. ``dpl-aug recipe v1-default`` is the command; :data:`RECIPES` holds the named ones.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from dpl_aug_env.policies.attention_encoder import VALIDATION_FRACTION, EncoderConfig

V1_ENCODER_DATA = ("dpl_aug_env/demos-v1", "dpl_aug_env/demos-v1-more-v0")
V1_DATA = (*V1_ENCODER_DATA, "dpl_aug_env/demos-v1-more2-v0")
ROOMS_ENCODER_DATA = ("dpl_aug_env/demos-v1-rooms-v0", "dpl_aug_env/demos-v1-rooms-more-v0")
ROOMS_DATA = (*ROOMS_ENCODER_DATA, "dpl_aug_env/demos-v1-rooms-more2-v0")


@dataclass(frozen=True)
class RecipeConfig:
    """What :func:`run_recipe` does.

    Attributes
    ----------
    encoder_data : tuple of str
        Dataset ids whose demonstrations the encoder is trained on (their targets rerun).
    data : tuple of str
        Dataset ids the recurrent half is trained on.
    encoder : EncoderConfig
        The encoder's training.
    lstm_size : int
        Units of the recurrent half's LSTM (>= 1).
    epochs : int
        Epochs of the recurrent half (>= 1).
    lr, lr_final : float
        Its learning rate, along a cosine from ``lr`` to ``lr_final`` (> 0).
    val_fraction : float
        Share of each dataset's demonstrations the recurrent half holds out, in [0, 1).
    seed : int
        Seed of the recurrent half's split, initialisation, order and noise.
    threads : int
        Torch threads of the recurrent half's training (>= 1; the encoder's are
        ``encoder.threads``).
    workers : int
        Processes rerunning the demonstrations (>= 1).
    max_episodes : int or None
        Only each dataset's first N demonstrations, in both steps (None: all).
    """

    encoder_data: tuple[str, ...] = V1_ENCODER_DATA
    data: tuple[str, ...] = V1_DATA
    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(epochs=8))
    lstm_size: int = 100
    epochs: int = 300
    lr: float = 3e-3
    lr_final: float = 1e-4
    val_fraction: float = 0.2
    seed: int = 1
    threads: int = 2
    workers: int = 2
    max_episodes: int | None = None

    def __post_init__(self) -> None:
        for name in ("encoder_data", "data"):
            ids = getattr(self, name)
            if isinstance(ids, str) or not ids or not all(isinstance(i, str) and i for i in ids):
                raise ValueError(f"{name} must be a non-empty tuple of dataset ids, got {ids!r}")
            object.__setattr__(self, name, tuple(ids))
        if not isinstance(self.encoder, EncoderConfig):
            raise ValueError(f"encoder must be an EncoderConfig, got {type(self.encoder)}")
        for name in ("lstm_size", "epochs", "threads", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        for name in ("lr", "lr_final"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if self.max_episodes is not None and (
            isinstance(self.max_episodes, bool) or not isinstance(self.max_episodes, int)
            or self.max_episodes < 1
        ):  # fmt: skip
            raise ValueError(f"max_episodes must be None or an int >= 1, got {self.max_episodes!r}")

    def train_config(self) -> Any:
        """Return the recurrent half's :class:`~dpl_aug_env.policies.train.TrainConfig`.

        ``dpl-aug train``'s defaults but for the encoder held fixed, no image loss and no
        image augmentation, and this recipe's epochs, rates, split, seed and threads.
        """
        from dpl_aug_env.policies.train import TrainConfig

        return TrainConfig(
            epochs=self.epochs,
            lr=self.lr,
            lr_final=self.lr_final,
            image_weight=0.0,
            image_augmentation=None,
            freeze_attention=True,
            val_fraction=self.val_fraction,
            seed=self.seed,
            threads=self.threads,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain values (lists for tuples), for metadata and reports."""
        values = asdict(self)
        values["encoder_data"], values["data"] = list(self.encoder_data), list(self.data)
        return values


RECIPES: dict[str, RecipeConfig] = {
    "v1-default": RecipeConfig(),
    "v1-rooms": RecipeConfig(encoder_data=ROOMS_ENCODER_DATA, data=ROOMS_DATA),
}
"""The named recipes: ``v1-default`` made ``sarnn_garment_v1_points240.pt`` from demonstrations
in v1's room; ``v1-rooms`` is the same recipe on demonstrations recorded in training rooms
(``dpl-aug demos --appearance train``, the same seeds), for a policy that holds in a room it has
not seen (``docs/unseen_room.md``; a wider jitter of the encoder's inputs was measured and not
kept: ``studies/room_jitter``)."""


def recipe_config(name: str, **changes: Any) -> RecipeConfig:
    """Return the named recipe of :data:`RECIPES` with ``changes`` (field names) applied.

    Raises
    ------
    ValueError
        An unknown name (the message lists the known ones) or an invalid change.
    """
    if name not in RECIPES:
        raise ValueError(f"no recipe {name!r}; recipes: {', '.join(RECIPES)}")
    return replace(RECIPES[name], **changes)


def _encoder_step(
    config: RecipeConfig, root: str | None, work: Path, log: Callable[[str], None]
) -> tuple[Path, dict[str, Any]]:
    """Rerun the states and train the encoder (steps 1 and 2), or reuse those made alike."""
    from dpl_aug_env.data.loader import load_sequences
    from dpl_aug_env.policies.attention_encoder import train_encoder
    from dpl_aug_env.policies.attention_targets import collect_states

    encoder, report_path = work / "attention_encoder.pt", work / "attention_encoder.json"
    wanted = {"data": list(config.encoder_data), "settings": {
        **config.encoder.to_dict(), "max_episodes": config.max_episodes}}  # fmt: skip
    if encoder.is_file() and report_path.is_file():
        report = json.loads(report_path.read_text())
        if {key: report.get(key) for key in wanted} == wanted:
            log(f"reusing {encoder} (made with the same data and settings)")
            return encoder, report
        raise ValueError(
            f"{encoder} was made with other data or settings: give another work directory"
        )
    sequences = load_sequences(list(config.encoder_data), root,
                               validation_fraction=VALIDATION_FRACTION, seed=0,
                               max_episodes=config.max_episodes)  # fmt: skip
    env_ids = set(sequences.summary()["env_ids"])
    if len(env_ids) != 1:
        raise ValueError(f"the encoder's data must come from one env, got {sorted(env_ids)}")
    start = time.perf_counter()
    everything = list(sequences.train) + list(sequences.validation)
    collect_states(everything, env_ids.pop(), work / "states", config.workers, log)
    states_time = time.perf_counter() - start
    report = train_encoder(config.encoder_data, root, work / "states", encoder, config.encoder,
                           max_episodes=config.max_episodes, log=log)  # fmt: skip
    report["states_time_s"] = states_time
    report_path.write_text(json.dumps(report, indent=1) + "\n")
    return encoder, report


def run_recipe(
    config: RecipeConfig,
    out: str | Path,
    *,
    root: str | Path | None = None,
    work_dir: str | Path,
    command: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Make a SARNN by the recipe: rerun states, the encoder, the recurrent half around it.

    Parameters
    ----------
    config : RecipeConfig
        The recipe (e.g. ``RECIPES["v1-default"]``).
    out : str or pathlib.Path
        The SARNN checkpoint to write (its loss curves beside it).
    root : str or pathlib.Path, optional
        The datasets directory.
    work_dir : str or pathlib.Path
        Where the states, the encoder and its report go.
    command : str, optional
        The command line, for the checkpoint's metadata.
    progress : bool
        Show the recurrent half's progress bar.
    log : callable
        Progress lines.

    Returns
    -------
    dict
        ``checkpoint``, ``encoder`` (its path), ``encoder_report``, ``best_epoch``,
        ``best_loss``, ``wall_time_s`` per step (``states``, ``encoder``, ``recurrent_half``)
        and ``recipe`` (:meth:`RecipeConfig.to_dict`).
    """
    from dpl_aug_env.data import load_training_episodes
    from dpl_aug_env.policies.checkpoint import load_checkpoint
    from dpl_aug_env.policies.train import config_around_encoder, train_sarnn

    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    root_text = None if root is None else str(root)
    encoder, encoder_report = _encoder_step(config, root_text, work, log)
    train, val, summary = load_training_episodes(
        list(config.data), root_text, config.val_fraction, config.seed,
        max_episodes=config.max_episodes,
    )  # fmt: skip
    model_config = config_around_encoder(
        load_checkpoint(encoder).model_config, rec_dim=config.lstm_size
    )
    env_ids = set(summary.get("env_ids") or ())
    result = train_sarnn(
        train, config.train_config(), val_episodes=val, attention_init=encoder,
        model_config=model_config, out=out, progress=progress, resume=True,
        metadata={"data": summary, "env_id": env_ids.pop() if len(env_ids) == 1 else None,
                  "command": command, "recipe": config.to_dict()},
    )  # fmt: skip
    log(f"wrote {result.checkpoint}: best epoch {result.best_epoch} (selection loss "
        f"{result.best_loss:.5f}), {result.wall_time_s / 60:.1f} min")  # fmt: skip
    return {
        "checkpoint": str(result.checkpoint),
        "encoder": str(encoder),
        "encoder_report": encoder_report,
        "best_epoch": result.best_epoch,
        "best_loss": result.best_loss,
        "wall_time_s": {
            "states": encoder_report.get("states_time_s"),
            "encoder": encoder_report.get("wall_time_s"),
            "recurrent_half": result.wall_time_s,
        },
        "recipe": config.to_dict(),
    }
