"""JSON results: NaN and infinities become null (JSON has none), files are replaced atomically.

A dict written by :func:`write_json` gets its ``provenance`` block
(:func:`dpl_aug_env.provenance.stamp`): every result file says which commit, command, env,
checkpoint and machine made it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def json_ready(value: Any) -> Any:
    """Return ``value`` with NaN/inf floats as None and numpy values as Python ones (nested)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if hasattr(value, "tolist"):
        return json_ready(value.tolist())
    return value


def write_json(
    path: str | Path,
    payload: Any,
    *,
    env_id: str | None = None,
    checkpoint: str | Path | None = None,
    provenance: bool = True,
) -> Path:
    """Write ``payload`` (through :func:`json_ready`) to ``path`` via a temporary file.

    Parameters
    ----------
    path : str or Path
        The file to write (its directory is created).
    payload : Any
        The value; a dict is written with its ``provenance`` block unless ``provenance`` is
        False (the caller's dict is not modified).
    env_id, checkpoint : optional
        The env id and checkpoint file of the run, for the provenance block
        (:func:`dpl_aug_env.provenance.stamp`).
    provenance : bool
        Stamp a dict payload (default True).

    Returns
    -------
    Path
        The file written.
    """
    if provenance and isinstance(payload, dict):
        from dpl_aug_env.provenance import stamp

        payload = stamp(payload, env_id=env_id, checkpoint=checkpoint)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(target.suffix + ".tmp")
    tmp.write_text(json.dumps(json_ready(payload), indent=2, allow_nan=False) + "\n")
    tmp.replace(target)
    return target
