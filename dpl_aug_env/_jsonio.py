"""JSON results: NaN and infinities become null (JSON has none), files are replaced atomically."""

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


def write_json(path: str | Path, payload: Any) -> Path:
    """Write ``payload`` (through :func:`json_ready`) to ``path`` via a temporary file."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(target.suffix + ".tmp")
    tmp.write_text(json.dumps(json_ready(payload), indent=2, allow_nan=False) + "\n")
    tmp.replace(target)
    return target
