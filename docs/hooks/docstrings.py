"""Griffe extension for the API reference: the package's docstrings read as Markdown.

The docstrings are written for ``help()`` and ``python -m doctest``: Sphinx roles
(``:class:`~pkg.Name```) and doctest blocks outside an Examples section. Markdown would print
a role as it is and read a doctest's output as text (and ``[a][b]`` in it as a
cross-reference), so before mkdocstrings renders a docstring this extension turns each role into
inline code and fences each doctest block as Python. The source files stay as they are.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|attr|data|mod|obj|exc|const):`(~?)([^`]+)`")


def plain_roles(text: str) -> str:
    """Return ``text`` with each Sphinx role as inline code (``~`` keeps the last name)."""

    def code(match: re.Match[str]) -> str:
        short, target = match.groups()
        return f"`{target.rsplit('.', 1)[-1] if short else target}`"

    return ROLE.sub(code, text)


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


class MarkdownDocstrings(griffe.Extension):
    """Rewrite every docstring with :func:`plain_roles` and :func:`fence_doctests`."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Rewrite one object's docstring for rendering."""
        if obj.docstring is not None:
            obj.docstring.value = fence_doctests(plain_roles(obj.docstring.value))
