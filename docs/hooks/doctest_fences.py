"""Griffe extension for the API reference: doctest blocks outside an Examples section as code.

A docstring may show a doctest (``>>>`` lines and their output) in its description. Markdown
would read such output as text, and ``[a][b]`` in it as a cross-reference; this extension fences
every such block as Python code before mkdocstrings renders it. Docstrings themselves stay as
they are (``python -m doctest`` reads them unchanged).
"""

from __future__ import annotations

from typing import Any

import griffe


def fence_doctests(text: str) -> str:
    """Return ``text`` with each run of doctest lines wrapped in a ```` ```python ```` fence.

    A run starts at a line beginning with ``>>>`` and ends at the first blank line (or the end).
    Text already inside a fence is left alone.
    """
    out: list[str] = []
    in_fence = in_doctest = False
    for line in text.splitlines():
        stripped = line.strip()
        if in_doctest and not stripped:
            out.append("```")
            in_doctest = False
        if stripped.startswith("```") and not in_doctest:
            in_fence = not in_fence
        elif not in_fence and not in_doctest and stripped.startswith(">>>"):
            out.append("```python")
            in_doctest = True
        out.append(line)
    if in_doctest:
        out.append("```")
    return "\n".join(out)


class DoctestFences(griffe.Extension):
    """Fence the doctest blocks of every docstring (see :func:`fence_doctests`)."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Rewrite one object's docstring for rendering."""
        if obj.docstring is not None and ">>>" in obj.docstring.value:
            obj.docstring.value = fence_doctests(obj.docstring.value)
