"""The state of a stopped training run, beside its checkpoint (:func:`resume_state_path`).

A run resumes only with the same data and settings (:func:`_run_identity`, checked by
:func:`_load_train_state`); the file is marked :data:`TRAIN_STATE_FORMAT`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from dpl_aug_env.policies.checkpoint import plain_values
from dpl_aug_env.policies.train.config import TrainConfig
from dpl_aug_env.policies.train.episodes import Episode

TRAIN_STATE_FORMAT = "dpl_aug_env.sarnn.train_state"


def resume_state_path(checkpoint: str | Path) -> Path:
    """Return where :func:`train_sarnn` keeps a run's state: ``<checkpoint stem>.resume.pt``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.stem + ".resume.pt")


def _run_identity(
    config: TrainConfig,
    train_eps: Sequence[Episode],
    val_eps: Sequence[Episode],
    **resolved: Any,
) -> dict[str, Any]:
    """Return what a resumed run must share with the saved one (the time limit may differ).

    ``resolved``: what the configuration leaves to the call (model, normalisation, point ramp,
    targets, init checkpoint, threads, torch build).
    """
    settings = {k: v for k, v in config.to_dict().items() if k != "time_limit_s"}
    settings.update(plain_values(resolved))
    return {
        "format": TRAIN_STATE_FORMAT,
        "settings": settings,
        "train_episodes": [f"{ep.name}:{len(ep)}" for ep in train_eps],
        "val_episodes": [f"{ep.name}:{len(ep)}" for ep in val_eps],
    }


def _load_train_state(path: Path, identity: dict[str, Any]) -> dict[str, Any]:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(
            f"{path} is not a readable training state ({exc}); delete it to start afresh"
        ) from exc
    if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT:
        raise ValueError(f"{path} is not a SARNN training state; delete it to start afresh")
    for key in ("train_episodes", "val_episodes", "settings"):
        if state.get(key) != identity[key]:
            if key == "settings":
                theirs, ours = state.get(key) or {}, identity[key]
                what = ", ".join(
                    f"{k}: {theirs.get(k)!r} there, {ours.get(k)!r} now"
                    for k in sorted(set(theirs) | set(ours))
                    if theirs.get(k) != ours.get(k)
                )
            else:
                theirs, ours = state.get(key) or [], identity[key]
                differ = sorted(set(theirs) ^ set(ours))[:3]
                what = f"other {key.replace('_', ' ')}: {', '.join(differ) or 'another order'}"
            raise ValueError(
                f"{path} belongs to another run ({what}); resume with the same data and "
                "settings, or delete it to start afresh"
            )
    return state
