"""What a training run reports: its loss curves, checkpoint metadata, progress bar and plot.

:data:`_HISTORY_KEYS` are the per-epoch curves, :func:`_metadata` the checkpoint's metadata
as of now, :func:`_progress` the progress bar (tqdm, when installed) and
:func:`loss_plot_path` where the loss-curve PNG goes.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

_HISTORY_KEYS = (
    "epoch",
    "lr",
    "point_weight",
    "train_loss",
    "train_image",
    "train_joint",
    "train_point",
    "val_loss",
    "val_image",
    "val_joint",
    "val_point",
    "epoch_time_s",
)


def loss_plot_path(checkpoint: str | Path) -> Path:
    """Where :func:`train_sarnn` writes the loss curves of ``checkpoint``: ``<stem>.losses.png``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.stem + ".losses.png")


def _metadata(
    base: dict[str, Any],
    history: dict[str, list[float]],
    best_epoch: int,
    best_loss: float,
    start: float,
) -> dict[str, Any]:
    return {
        **base,
        "epochs_run": len(history["epoch"]),
        "best_epoch": best_epoch,
        "best_loss": best_loss,
        "wall_time_s": time.perf_counter() - start,
        "history": {k: list(v) for k, v in history.items()},
    }


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional for this sub-package
        return _NoBar()
    return tqdm(total=total, desc="train SARNN", unit="epoch")
