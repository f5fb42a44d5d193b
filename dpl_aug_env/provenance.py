"""Where a result came from: the block every result JSON of the package carries.

:func:`provenance` describes this process (the code's git commit, the command, the machine and
its numerical kernels, the time) and the run's inputs (env id, checkpoint); :func:`stamp` adds
that block to a result under the key ``provenance``. Every writer of a result JSON goes through
:func:`dpl_aug_env._jsonio.write_json`, which stamps dict payloads, so a file in ``results/``
can be traced to the commit and the command that made it.

The git lookups run once per process (``git rev-parse`` in the package's source tree); outside a
git checkout, for example an installed wheel, ``git_commit`` and ``git_dirty`` are None.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

PROVENANCE_KEYS: tuple[str, ...] = (
    "git_commit",
    "git_dirty",
    "package_version",
    "command",
    "env_id",
    "checkpoint_sha256",
    "kernels",
    "machine",
    "created",
)
"""The keys of a provenance block, in the order they are written."""

_PACKAGE_DIR = Path(__file__).resolve().parent
_command: str | None = None
PACKAGED_PREFIX = "dpl_aug_env/policies/checkpoints/"
"""How results name a packaged checkpoint (as `rollout.PACKAGED_CHECKPOINT_PREFIX`)."""


def record_command(argv: list[str] | None, program: str = "dpl-aug") -> None:
    """Remember the command this process runs, for every result it writes afterwards.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program's name (``sys.argv[1:]`` when None).
    program : str
        The program's name, written before the arguments.
    """
    global _command
    args = sys.argv[1:] if argv is None else list(argv)
    _command = shlex.join([program, *args])


def current_command() -> str:
    """Return the command of this process: the recorded one, else ``python`` and ``sys.argv``."""
    if _command is not None:
        return _command
    argv = list(sys.argv)
    if argv and Path(argv[0]).name == "dpl-aug":
        return shlex.join(["dpl-aug", *argv[1:]])
    return shlex.join(["python", *argv])


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", os.fspath(_PACKAGE_DIR), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def git_state() -> tuple[str | None, bool | None]:
    """Return ``(commit, dirty)`` of the git checkout holding the package, or ``(None, None)``.

    The package counts as a checkout only when its directory sits at the top of a git work tree
    (``dpl_aug_env/`` directly under ``git rev-parse --show-toplevel``); ``dirty`` is True when
    a tracked file differs from the commit. Cached for the process.
    """
    top = _git("rev-parse", "--show-toplevel")
    if top is None or Path(top.strip()).resolve() != _PACKAGE_DIR.parent:
        return None, None
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    if commit is None:
        return None, None
    return commit.strip(), None if status is None else bool(status.strip())


@functools.lru_cache(maxsize=32)
def _file_sha256(path: str, size: int, mtime_ns: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def file_sha256(path: str | os.PathLike) -> str:
    """Return the SHA-256 (hex) of the file at ``path``, cached while the file is unchanged."""
    target = Path(path).expanduser().resolve()
    info = target.stat()
    return _file_sha256(os.fspath(target), info.st_size, info.st_mtime_ns)


def _checkpoint_file(checkpoint: str | os.PathLike | None) -> Path | None:
    """Return the file ``checkpoint`` names (a packaged one as results name it), else None."""
    if checkpoint is None:
        return None
    target = Path(checkpoint).expanduser()
    text = os.fspath(checkpoint)
    if not target.is_file() and text.startswith(PACKAGED_PREFIX):
        target = _PACKAGE_DIR / "policies" / "checkpoints" / text[len(PACKAGED_PREFIX) :]
    return target if target.is_file() else None


def machine_description() -> dict[str, Any]:
    """Return the CPU model, its logical core count, the platform and the Python version."""
    from dpl_aug_env.machine import cpu_model

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def provenance(
    *,
    command: str | None = None,
    env_id: str | None = None,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_sha256: str | None = None,
) -> dict[str, Any]:
    """Return the provenance block of a result made now, in this process.

    Parameters
    ----------
    command : str, optional
        The command that made the result; default :func:`current_command`.
    env_id : str, optional
        The Gymnasium id of the env the result ran on (None when it ran on none).
    checkpoint : str or os.PathLike, optional
        The checkpoint file the result used; its SHA-256 is recorded.
    checkpoint_sha256 : str, optional
        The checkpoint's SHA-256 when it is known without the file (ignored if ``checkpoint``
        is given).

    Returns
    -------
    dict
        The keys of :data:`PROVENANCE_KEYS`: ``git_commit`` (str or None), ``git_dirty``
        (bool or None), ``package_version``, ``command``, ``env_id``, ``checkpoint_sha256``
        (hex or None), ``kernels`` (:func:`dpl_aug_env.machine.cpu_kernels`), ``machine``
        (:func:`machine_description`) and ``created`` (UTC, ISO 8601, to the second).

    A ``checkpoint`` that names no file (a run that failed before it loaded one) leaves
    ``checkpoint_sha256`` as given: the block is written after the run and never fails it.
    """
    from dpl_aug_env import __version__
    from dpl_aug_env.machine import cpu_kernels

    commit, dirty = git_state()
    target = _checkpoint_file(checkpoint)
    if target is not None:
        checkpoint_sha256 = file_sha256(target)
    created = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return {
        "git_commit": commit,
        "git_dirty": dirty,
        "package_version": __version__,
        "command": current_command() if command is None else command,
        "env_id": env_id,
        "checkpoint_sha256": checkpoint_sha256,
        "kernels": cpu_kernels(),
        "machine": machine_description(),
        "created": created.replace("+00:00", "Z"),
    }


def stamp(
    payload: dict[str, Any],
    *,
    command: str | None = None,
    env_id: str | None = None,
    checkpoint: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Return a copy of ``payload`` with its ``provenance`` block (replacing any it had).

    Where the arguments leave a value open, the payload's own fields fill it: ``env_id`` from
    its ``env_id``; the checkpoint from its ``checkpoint`` (a path, or ``{"name", "sha256"}``)
    and its ``checkpoint_sha256`` (what :func:`dpl_aug_env.policies.identity.checkpoint_identity`
    records, also for a default checkpoint).

    Parameters
    ----------
    payload : dict
        The result; it is not modified.
    command, env_id, checkpoint
        As for :func:`provenance`.
    """
    if env_id is None and isinstance(payload.get("env_id"), str):
        env_id = payload["env_id"]
    named = payload.get("checkpoint")
    known = payload.get("checkpoint_sha256")
    if isinstance(named, dict):  # {"name": ..., "sha256": ...}, as takeover records it
        known = named.get("sha256", known)
    elif checkpoint is None and isinstance(named, str):
        checkpoint = named
    block = provenance(
        command=command,
        env_id=env_id,
        checkpoint=checkpoint,
        checkpoint_sha256=known if isinstance(known, str) else None,
    )
    stamped = {key: value for key, value in payload.items() if key != "provenance"}
    stamped["provenance"] = block
    return stamped


__all__ = [
    "PROVENANCE_KEYS",
    "current_command",
    "file_sha256",
    "git_state",
    "machine_description",
    "provenance",
    "record_command",
    "stamp",
]
