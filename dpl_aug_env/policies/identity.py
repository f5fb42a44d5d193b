"""Checkpoint identity: how a result names the weights it ran with, portably, and their hash."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGED_CHECKPOINT_PREFIX = "dpl_aug_env/policies/checkpoints/"
"""How results name a packaged checkpoint: this prefix and its file name, on every machine."""


def resolve_checkpoint(path: str | os.PathLike | None) -> str | None:
    """Return ``path`` as a string after checking that the file exists (None stays None).

    A path that does not exist but names a packaged checkpoint the way results do
    (:data:`PACKAGED_CHECKPOINT_PREFIX` and a file name, :func:`checkpoint_identity`) resolves
    to that file of the installed package, so a recorded checkpoint can be passed back from
    any directory.

    Raises
    ------
    ValueError
        For a missing file, naming it.
    """
    if path is None:
        return None
    target = Path(path).expanduser()
    text = os.fspath(path)
    if not target.is_file() and text.startswith(PACKAGED_CHECKPOINT_PREFIX):
        from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

        packaged = CHECKPOINT_DIR / text[len(PACKAGED_CHECKPOINT_PREFIX) :]
        if packaged.parent == CHECKPOINT_DIR and packaged.is_file():
            return os.fspath(packaged)
    if not target.is_file():
        raise ValueError(f"checkpoint {text!r} does not exist (or is not a file)")
    return os.fspath(target)


def checkpoint_identity(path: str | os.PathLike | None) -> dict[str, str | None]:
    """Name a checkpoint in a result: where it is, portably, and the SHA-256 of its bytes.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The checkpoint file the episodes ran with; None for a policy without one.

    Returns
    -------
    dict
        ``{"checkpoint": name, "checkpoint_sha256": hex}``: a packaged checkpoint is named
        :data:`PACKAGED_CHECKPOINT_PREFIX` and its file name (the same on every machine, and
        accepted back by :func:`resolve_checkpoint`), any other file by ``path`` as given.
        ``{"checkpoint": None}`` for no checkpoint.
    """
    if path is None:
        return {"checkpoint": None}
    import hashlib

    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    target = Path(path).expanduser()
    name = os.fspath(path)
    if target.resolve().parent == CHECKPOINT_DIR:
        name = PACKAGED_CHECKPOINT_PREFIX + target.name
    digest = hashlib.sha256(target.read_bytes()).hexdigest()
    return {"checkpoint": name, "checkpoint_sha256": digest}


__all__ = ["PACKAGED_CHECKPOINT_PREFIX", "checkpoint_identity", "resolve_checkpoint"]
