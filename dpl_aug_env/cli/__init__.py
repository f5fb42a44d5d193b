"""The ``dpl-aug`` command: it parses arguments and calls the library; it holds no logic of its own.

One module per command group (:mod:`.evaluation`, :mod:`.backends`, :mod:`.continual`, :mod:`.data`,
:mod:`.policies`, :mod:`.bench`, :mod:`.rl`), the shared argument types and options in
:mod:`.args`. No library module imports this package. Every subcommand has ``--help`` (each
option with its default); those that report figures accept ``--json PATH``. A user error (a bad
value, a missing file, a missing optional dependency) ends the command with one line on stderr
and exit status 2, before anything is run or written.
"""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

from dpl_aug_env.cli import backends, bench, continual, data, evaluation, policies, rl
from dpl_aug_env.cli import recipe as recipe_cli
from dpl_aug_env.cli.args import HelpFormatter


class _Parser(argparse.ArgumentParser):
    """An argument error is one line (and a pointer to ``--help``), not the usage text."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``dpl-aug``."""
    parser = _Parser(
        prog="dpl-aug",
        description="Fast, smooth imitation motions by MPC data augmentation (MuJoCo).",
        formatter_class=HelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    evaluation.register(sub)  # evaluate, table1, video, attention, demo, rooms
    backends.register(sub)  # backends
    continual.register(sub)
    bench_parser = sub.add_parser(
        "bench", help="benchmarks (ratios measured in one run)", formatter_class=HelpFormatter
    )
    bench_sub = bench_parser.add_subparsers(dest="bench", required=True, metavar="WHAT")
    bench.register(bench_sub)  # bench env, bench mpc
    data.register(sub, bench_sub)  # demos, augment, bench collect
    policies.register(sub, bench_sub)  # train, bench policy
    rl.register(sub)  # rl train, rl evaluate, rl study
    recipe_cli.register(sub)  # recipe
    return parser


def _user_errors() -> tuple[type[BaseException], ...]:
    from dpl_aug_env.smoothing.base import MissingDependencyError

    return (ValueError, FileNotFoundError, MissingDependencyError)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``dpl-aug``; returns the exit status (2 for a user error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from dpl_aug_env.provenance import record_command

    record_command(argv)  # the command in every result's provenance block
    try:
        return int(args.func(args))
    except _user_errors() as error:
        message = str(error).strip().splitlines()
        text = message[0] if message else type(error).__name__
        print(f"dpl-aug: error: {text}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
