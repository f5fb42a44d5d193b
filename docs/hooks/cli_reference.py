"""MkDocs hook: render ``dpl-aug``'s argument parser into the CLI reference page.

The page ``reference/cli.md`` holds the marker ``<!-- cli-reference -->``; at build time the
marker is replaced by the usage and options of every subcommand, as ``dpl-aug ... --help``
prints them, so the reference cannot drift from the parser.
"""

from __future__ import annotations

import argparse
import os

MARKER = "<!-- cli-reference -->"
PAGE = "reference/cli.md"
WIDTH = "100"  # the help text's line width [characters], fixed so that builds agree


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Return the parser's subcommands by name, in the order they were registered."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _render(parser: argparse.ArgumentParser, path: str, level: int) -> list[str]:
    """Return Markdown for one parser and, below it, each of its subcommands."""
    lines = [f"{'#' * level} `{path}`", "", "```text", parser.format_help().rstrip(), "```", ""]
    for name, sub in _subcommands(parser).items():
        lines += _render(sub, f"{path} {name}", min(level + 1, 4))
    return lines


def cli_reference() -> str:
    """Return the generated reference of every ``dpl-aug`` subcommand as Markdown."""
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        from dpl_aug_env.cli import build_parser

        parser = build_parser()
        lines: list[str] = []
        for name, sub in _subcommands(parser).items():
            lines += _render(sub, f"dpl-aug {name}", 2)
        usage = ["```text", parser.format_help().rstrip(), "```", ""]
    finally:
        if previous is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = previous
    return "\n".join(usage + lines)


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Replace the marker of the CLI reference page with the generated reference."""
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"{PAGE} has lost its marker {MARKER!r}; the CLI reference goes there")
    return markdown.replace(MARKER, cli_reference())
