"""The training run: :class:`SARNNTrainer`, one method per step, and :func:`train_sarnn`.

:func:`train_sarnn` trains a SARNN (or fine-tunes one) and returns a :class:`TrainResult` with
the best weights and the loss curves.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dpl_aug_env.policies.checkpoint import (
    Checkpoint,
    atomic_torch_save,
    load_checkpoint,
    save_checkpoint,
)
from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig, native_bfloat16
from dpl_aug_env.policies.train.architecture import POSITION_ENCODER_FIELDS
from dpl_aug_env.policies.train.config import TrainConfig
from dpl_aug_env.policies.train.episodes import Episode, split_episodes
from dpl_aug_env.policies.train.epoch import _evaluate_losses, _train_epoch
from dpl_aug_env.policies.train.losses import median_frame
from dpl_aug_env.policies.train.prepare import _cache_points, _prepare, _resolve_targets
from dpl_aug_env.policies.train.report import _HISTORY_KEYS, _metadata, _progress, loss_plot_path
from dpl_aug_env.policies.train.schedules import cosine_lr, point_loss_weight
from dpl_aug_env.policies.train.state import _load_train_state, _run_identity, resume_state_path
from dpl_aug_env.policies.train.threads import torch_threads


@dataclass
class TrainResult:
    """What :func:`train_sarnn` returns.

    Attributes
    ----------
    model : SARNN
        The model with the best held-out loss (eval mode).
    normalizer : JointNormalizer
        The joint normalisation used.
    history : dict of str to list of float
        Per epoch: ``epoch``, ``lr``, ``point_weight``, ``train_loss``, ``train_image``,
        ``train_joint``, ``train_point`` (weighted as trained), ``val_loss``,
        ``val_image``, ``val_joint``, ``val_point`` (unweighted MSEs; ``val_loss`` is the
        selection loss with the full point weight; NaN when not evaluated) and
        ``epoch_time_s``.
    best_epoch : int
        Epoch (1-based) of the kept weights.
    best_loss : float
        Its selection loss (held-out, or training loss without held-out episodes).
    wall_time_s : float
        Training wall time [s].
    checkpoint : pathlib.Path or None
        Where the best weights were written.
    metadata : dict
        The training metadata stored in the checkpoint.
    """

    model: SARNN
    normalizer: JointNormalizer
    history: dict[str, list[float]]
    best_epoch: int
    best_loss: float
    wall_time_s: float
    checkpoint: Path | None = None
    metadata: dict[str, Any] = field(default_factory=dict)


class SARNNTrainer:
    """One SARNN training (or fine-tuning) run, step by step (see :func:`train_sarnn`).

    The constructor checks the options and prepares the data (:meth:`_load_inits`,
    :meth:`_split`, :meth:`_resolve_model_config`, :meth:`_prepare_data`); :meth:`run` builds
    the model and optimizer under the seed (:meth:`_build_model`, :meth:`_start`), restores a
    stopped run (:meth:`_restore`), trains epoch by epoch (:meth:`_epoch`: the schedule, one
    pass, :meth:`_validate`, :meth:`_record`, :meth:`_save_state` and the best checkpoint) and
    ends with the best weights (:meth:`_finish`).

    Its parameters are those of :func:`train_sarnn`.
    """

    def __init__(
        self,
        episodes: Sequence[Episode],
        config: TrainConfig | None = None,
        *,
        val_episodes: Sequence[Episode] | None = None,
        model_config: SARNNConfig | None = None,
        init: str | Path | Checkpoint | None = None,
        attention_init: str | Path | Checkpoint | None = None,
        normalizer: JointNormalizer | None = None,
        out: str | Path | None = None,
        plot: bool = True,
        progress: bool = True,
        metadata: dict[str, Any] | None = None,
        resume: bool = False,
    ) -> None:
        self.config = config = config or TrainConfig()
        episodes = list(episodes)
        if not episodes:
            raise ValueError("no training episodes")
        self.start = time.perf_counter()
        self.out, self.plot, self.progress, self.resume = out, plot, progress, resume
        self.extra_metadata = metadata
        self._load_inits(init, attention_init)
        self._split(episodes, val_episodes)
        self.model_config = self._resolve_model_config(model_config)
        if self.init_ckpt is not None:
            normalizer = normalizer or self.init_ckpt.normalizer
        if normalizer is None:
            normalizer = JointNormalizer.fit(
                [ep.joints for ep in self.train_eps]
                + [ep.targets for ep in self.train_eps if ep.targets is not None],
                margin=config.norm_margin,
            )
        self.normalizer = normalizer
        ramp = config.point_ramp_epochs
        if ramp is None:
            ramp = 0 if self.init_ckpt is not None else config.epochs // 4
        self.ramp = ramp
        self._prepare_data()

    def _load_inits(
        self, init: str | Path | Checkpoint | None, attention_init: str | Path | Checkpoint | None
    ) -> None:
        """Read the starting checkpoints and check they go together with the config."""
        load = lambda c: load_checkpoint(c) if isinstance(c, str | Path) else c  # noqa: E731
        self.init_ckpt, self.attention_ckpt = load(init), load(attention_init)
        if self.attention_ckpt is not None and self.init_ckpt is not None:
            raise ValueError(
                "attention_init starts a fresh model with that checkpoint's position encoder: it "
                "cannot be combined with init (which fixes every weight)"
            )
        if self.config.freeze_attention and self.init_ckpt is None and self.attention_ckpt is None:
            raise ValueError(
                "freeze_attention keeps a position encoder: give init or attention_init (a "
                "checkpoint whose attention points already sit on their targets)"
            )

    def _split(self, episodes: list[Episode], val_episodes: Sequence[Episode] | None) -> None:
        """Hold out the validation episodes and check that all episodes share their shapes."""
        config = self.config
        if val_episodes is None:
            train_eps, val_eps = split_episodes(episodes, config.val_fraction, config.seed)
        else:
            train_eps, val_eps = episodes, list(val_episodes)
        joint_dims = {ep.joints.shape[1] for ep in train_eps + val_eps}
        image_sizes = {ep.images.shape[1:3] for ep in train_eps + val_eps}
        if len(joint_dims) != 1 or len(image_sizes) != 1:
            raise ValueError(
                f"episodes differ in joint count {sorted(joint_dims)} or image size "
                f"{sorted(image_sizes)}"
            )
        self.train_eps, self.val_eps = train_eps, val_eps
        self.joint_dim, self.image_size = joint_dims.pop(), image_sizes.pop()

    def _resolve_model_config(self, model_config: SARNNConfig | None) -> SARNNConfig:
        """Return the architecture: ``init``'s, around the attention checkpoint's, or fresh."""
        joint_dim, image_size = self.joint_dim, self.image_size
        if self.init_ckpt is not None:
            if model_config is not None:
                raise ValueError("model_config cannot be given with init (the init fixes it)")
            model_config = self.init_ckpt.model_config
        elif self.attention_ckpt is not None:
            encoder = self.attention_ckpt.model_config
            if model_config is None:
                model_config = encoder
            differ = [f for f in POSITION_ENCODER_FIELDS
                      if getattr(model_config, f) != getattr(encoder, f)]  # fmt: skip
            if differ:
                raise ValueError(
                    f"model_config differs from the attention checkpoint's in "
                    f"{', '.join(differ)}, which shape the position encoder it provides "
                    "(config_around_encoder changes only the other fields)"
                )
        else:
            model_config = model_config or SARNNConfig(joint_dim=joint_dim, image_size=image_size)
        if model_config.joint_dim != joint_dim or tuple(model_config.image_size) != image_size:
            raise ValueError(
                f"data have {joint_dim} joints and {image_size} images; the model expects "
                f"{model_config.joint_dim} joints and {tuple(model_config.image_size)} images"
            )
        return model_config

    def _prepare_data(self) -> None:
        """Normalise the episodes into tensors; the median frame for the foreground weight."""
        config = self.config
        self.use_targets = _resolve_targets(self.train_eps + self.val_eps, config.targets)
        self.train_data = _prepare(self.train_eps, self.normalizer, self.use_targets)
        self.val_data = _prepare(self.val_eps, self.normalizer, self.use_targets)
        self.background = None
        if config.foreground_weight > 0:
            frame = median_frame(self.train_eps)
            self.background = torch.from_numpy(frame).permute(2, 0, 1) / 255.0

    def run(self) -> TrainResult:
        """Train (or go on with a stopped run); return the best weights and the curves.

        Raises
        ------
        RuntimeError
            If no epoch gave a finite loss.
        """
        config = self.config
        with torch_threads(config.threads) as threads, torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.model = self._build_model()
            self._start(threads)
            self._restore()
            self.session_start, self.start = self.start, self.start - self.earlier_s
            bar = _progress(config.epochs, self.progress)
            bar.update(self.first_epoch)
            self.finished = self.first_epoch >= config.epochs
            try:
                for epoch in range(self.first_epoch, config.epochs):
                    if self._epoch(epoch, bar):
                        break
            finally:
                bar.close()
        return self._finish()

    def _build_model(self) -> SARNN:
        """Build the model under the seed: weights from ``init`` or the attention checkpoint."""
        config = self.config
        model = SARNN(self.model_config)
        if self.init_ckpt is not None:
            model.load_state_dict(self.init_ckpt.state_dict)
        if self.attention_ckpt is not None:
            prefix = "pos_encoder."
            model.pos_encoder.load_state_dict(
                {
                    key[len(prefix) :]: value
                    for key, value in self.attention_ckpt.state_dict.items()
                    if key.startswith(prefix)
                }
            )
        if config.freeze_attention:
            model.pos_encoder.requires_grad_(False)
        model.set_conv_precision(config.conv_precision)
        if config.freeze_attention:
            # Validation sees clean frames, whose points a frozen encoder fixes.
            _cache_points(model, self.val_data)
            if config.points_computed_once:
                _cache_points(model, self.train_data)
        if config.conv_precision == "bfloat16" and not native_bfloat16():
            warnings.warn(
                "conv_precision='bfloat16' on a CPU without native bf16 kernels (oneDNN reports "
                f"none; capability {torch.backends.cpu.get_cpu_capability()}): the convolutions "
                "are emulated and train several times slower than in float32; use "
                "conv_precision='float32' (--conv-precision float32) here",
                UserWarning,
                stacklevel=4,  # the caller of train_sarnn
            )
        return model

    def _start(self, threads: int) -> None:
        """Seed the shuffling and augmentation, make the optimizer and the run's metadata."""
        config, init, attention = self.config, self.init_ckpt, self.attention_ckpt
        self.generator = torch.Generator().manual_seed(config.seed + 1)
        self.rng = np.random.default_rng(config.seed + 2)
        trained = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(trained, lr=config.lr, eps=config.adam_eps)
        self.history: dict[str, list[float]] = {k: [] for k in _HISTORY_KEYS}
        self.best_loss, self.best_epoch, self.best_state = math.inf, 0, None
        self.base_meta = {
            **(self.extra_metadata or {}),
            "train_config": config.to_dict(),
            "train_episodes": [ep.name for ep in self.train_eps],
            "val_episodes": [ep.name for ep in self.val_eps],
            "train_frames": int(sum(len(ep) for ep in self.train_eps)),
            "targets": "targets" if self.use_targets else "next_joints",
            "point_ramp_epochs": self.ramp,
            "init": str(init.path) if init is not None and init.path else None,
            "attention_init": (
                str(attention.path) if attention is not None and attention.path else None
            ),
            "points_computed_once": config.points_computed_once,
            "threads": threads,
            "torch_version": torch.__version__,
        }
        self.state_path = resume_state_path(self.out) if self.out is not None else None
        if self.resume and self.state_path is None:
            raise ValueError("resume=True needs out (the run's state lives beside it)")
        self.identity = _run_identity(
            config,
            self.train_eps,
            self.val_eps,
            model=self.model_config.to_dict(),
            normalization=self.normalizer.to_dict(),
            point_ramp_epochs=self.ramp,
            targets=self.use_targets,
            init=None if init is None else str(init.path),
            attention_init=None if attention is None else str(attention.path),
            threads=threads,
            torch=torch.__version__,
        )

    def _restore(self) -> None:
        """With ``resume``, take up the state a stopped run left (weights, RNGs, curves)."""
        self.first_epoch, self.earlier_s = 0, 0.0
        state_path, out = self.state_path, self.out
        if not self.resume or state_path is None:
            return
        if not state_path.is_file() and Path(out).exists():
            raise ValueError(
                f"nothing to resume: {out} exists and {state_path} does not (the run finished); "
                "train without resume to start afresh"
            )
        if not state_path.is_file():
            return
        restored = _load_train_state(state_path, self.identity)
        self.model.load_state_dict(restored["model"])
        self.optimizer.load_state_dict(restored["optimizer"])
        self.rng.bit_generator.state = restored["rng"]
        self.generator.set_state(restored["generator"])
        self.history = {k: list(restored["history"][k]) for k in _HISTORY_KEYS}
        self.best_loss, self.best_epoch = restored["best_loss"], restored["best_epoch"]
        self.best_state = restored["best_state"]
        self.first_epoch, self.earlier_s = restored["epoch"], restored["wall_time_s"]
        self.base_meta["resumed_at_epoch"] = self.first_epoch

    def _epoch(self, epoch: int, bar: Any) -> bool:
        """Train epoch ``epoch`` (0-based) and save what it gives; return whether to stop."""
        config = self.config
        tic = time.perf_counter()
        lr = cosine_lr(epoch, config.epochs, config.lr, config.lr_final)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        w_pt = point_loss_weight(epoch, self.ramp, config.point_weight)
        weights = {"image": config.image_weight, "joint": config.joint_weight, "point": w_pt}
        train_terms = _train_epoch(
            self.model, self.optimizer, self.train_data, self.rng, self.generator, config,
            weights, self.background,
        )  # fmt: skip
        final = epoch == config.epochs - 1
        last = final or _out_of_time(self.session_start, config)
        val = self._validate(epoch, final)
        full = {**weights, "point": config.point_weight}
        terms = val if self.val_data else train_terms
        selection = sum(full[k] * terms[k] for k in full if full[k] > 0)
        row = {
            "epoch": epoch + 1,
            "lr": lr,
            "point_weight": w_pt,
            "train_loss": sum(weights[k] * train_terms[k] for k in weights if weights[k] > 0),
            "train_image": train_terms["image"],
            "train_joint": train_terms["joint"],
            "train_point": train_terms["point"],
            "val_loss": selection if self.val_data else math.nan,
            "val_image": val["image"],
            "val_joint": val["joint"],
            "val_point": val["point"],
            "epoch_time_s": time.perf_counter() - tic,
        }
        improved = self._record(epoch, row, selection)
        # The state first: a checkpoint without a state file is a finished run.
        self._save_state(epoch)
        if improved and self.out is not None:
            save_checkpoint(self.out, self.model, self.normalizer, self._metadata())
        bar.update(1)
        bar.set_postfix(
            train=f"{row['train_loss']:.4f}", val=f"{row['val_loss']:.4f}", best=self.best_epoch
        )
        self.finished = final
        return last

    def _validate(self, epoch: int, final: bool) -> dict[str, float]:
        """Return the held-out losses on their schedule (and at the final epoch), else NaN.

        On the schedule only, so that a run stopped at its time limit and resumed sees the
        epochs an uninterrupted run sees.
        """
        if self.val_data and ((epoch + 1) % self.config.val_every == 0 or final):
            return _evaluate_losses(self.model, self.val_data, self.config.image_weight > 0)
        return {"image": math.nan, "joint": math.nan, "point": math.nan}

    def _record(self, epoch: int, row: dict[str, float], selection: float) -> bool:
        """Append the epoch's row to the curves; keep the weights if they are the best so far."""
        for key in _HISTORY_KEYS:
            self.history[key].append(float(row[key]))
        improved = math.isfinite(selection) and selection <= self.best_loss
        if improved:
            self.best_loss, self.best_epoch = selection, epoch + 1
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        return improved

    def _save_state(self, epoch: int) -> None:
        """Write the run's state after epoch ``epoch`` (what :meth:`_restore` reads)."""
        if self.state_path is None:
            return
        atomic_torch_save(
            {
                **self.identity,
                "epoch": epoch + 1,
                "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "rng": self.rng.bit_generator.state,
                "generator": self.generator.get_state(),
                "history": self.history,
                "best_loss": self.best_loss,
                "best_epoch": self.best_epoch,
                "best_state": self.best_state,
                "wall_time_s": time.perf_counter() - self.start,
            },
            self.state_path,
        )

    def _metadata(self) -> dict[str, Any]:
        """Return the checkpoint's metadata as of now."""
        return _metadata(self.base_meta, self.history, self.best_epoch, self.best_loss, self.start)

    def _finish(self) -> TrainResult:
        """Load the best weights, write the checkpoint and its loss curves; return the result."""
        if self.best_state is None:
            raise RuntimeError("training diverged: no finite loss in any epoch")
        if self.finished and self.state_path is not None:
            self.state_path.unlink(missing_ok=True)
        model = self.model
        model.load_state_dict(self.best_state)
        model.set_conv_precision("float32")
        model.eval()
        wall = time.perf_counter() - self.start
        meta = self._metadata()
        path = None
        if self.out is not None:
            path = save_checkpoint(self.out, model, self.normalizer, meta)
            if self.plot:
                from dpl_aug_env.policies.visualize import plot_losses

                plot_losses(self.history, loss_plot_path(path))
        return TrainResult(
            model, self.normalizer, self.history, self.best_epoch, self.best_loss, wall, path, meta
        )


def train_sarnn(
    episodes: Sequence[Episode],
    config: TrainConfig | None = None,
    *,
    val_episodes: Sequence[Episode] | None = None,
    model_config: SARNNConfig | None = None,
    init: str | Path | Checkpoint | None = None,
    attention_init: str | Path | Checkpoint | None = None,
    normalizer: JointNormalizer | None = None,
    out: str | Path | None = None,
    plot: bool = True,
    progress: bool = True,
    metadata: dict[str, Any] | None = None,
    resume: bool = False,
) -> TrainResult:
    """Train a SARNN (or fine-tune one: continual learning) and keep the best weights.

    Parameters
    ----------
    episodes : sequence of Episode
        Training episodes; when ``val_episodes`` is None, ``config.val_fraction`` of them are
        held out by episode.
    config : TrainConfig, optional
        Hyperparameters.
    val_episodes : sequence of Episode, optional
        Held-out episodes (e.g. a dataset's own split).
    model_config : SARNNConfig, optional
        Architecture of a fresh model (default :class:`SARNNConfig` with J from the data, image
        size from the data). Not allowed with ``init``.
    init : path or Checkpoint, optional
        Start from this checkpoint's weights, config and normalisation (fine-tuning).
    attention_init : path or Checkpoint, optional
        Start a fresh model (its architecture from this checkpoint unless ``model_config`` is
        given, every other weight drawn under ``config.seed``, the normalisation fitted on the
        data) whose position encoder is this checkpoint's: its attention points, e.g. those of
        an encoder trained to find chosen targets or of a packaged policy. A ``model_config``
        given with it must agree on :data:`POSITION_ENCODER_FIELDS` (see
        :func:`config_around_encoder`). Not allowed with ``init``.
    normalizer : JointNormalizer, optional
        Joint normalisation; default: ``init``'s, else fitted on the training episodes' joints
        and targets (held-out ones are not looked at).
    out : path, optional
        Checkpoint file, rewritten whenever the selection loss improves; the loss curves go
        beside it as ``<stem>.losses.png`` when ``plot``, and the run's state after every epoch
        as ``<stem>.resume.pt`` (see ``resume``; removed when the last epoch is done, kept when
        the time limit stops the run).
    plot : bool
        Write the loss-curve PNG (needs matplotlib).
    progress : bool
        Show a progress bar (tqdm).
    metadata : dict, optional
        Extra entries for the checkpoint's metadata (e.g. the data sets' names, the command).
    resume : bool
        Continue the run whose state :func:`resume_state_path` of ``out`` holds (written after
        every epoch; removed when the last epoch is done): same data and configuration
        (``time_limit_s`` aside), and the result is bit-identical to an uninterrupted run.
        Without a state file the run starts from scratch, unless ``out`` exists (a finished
        run: an error).

    Returns
    -------
    TrainResult

    Raises
    ------
    ValueError
        No episodes, images or joints that do not fit the model, or invalid options.

    Notes
    -----
    Bit-identical under ``config.seed`` for the same data, thread count and torch build.
    """
    return SARNNTrainer(
        episodes, config, val_episodes=val_episodes, model_config=model_config, init=init,
        attention_init=attention_init, normalizer=normalizer, out=out, plot=plot,
        progress=progress, metadata=metadata, resume=resume,
    ).run()  # fmt: skip


def _out_of_time(start: float, config: TrainConfig) -> bool:
    return config.time_limit_s is not None and time.perf_counter() - start > config.time_limit_s
