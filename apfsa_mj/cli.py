"""The ``apfsa-mj`` command line: ``scene``, ``plan``, ``fly``, ``bench``, ``robustness``, ...

Each sub-command is a module of :mod:`apfsa_mj.commands` (``evaluate-policy`` too).

Every user error (bad file, bad argument, bad setting) ends in one line on stderr that
names the problem and exit status 2, with no traceback and nothing half-written.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from apfsa_mj.commands import bench, evaluate_policy, fly, plan, robustness, scene
from apfsa_mj.exceptions import ApfsaError, ConfigError

# The sub-commands, in the order of ``--help``; each module defines register(subparsers).
COMMANDS = (scene, plan, fly, bench, robustness, evaluate_policy)


class UsageError(ConfigError):
    """A command-line argument that argparse rejected."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors raised as :class:`UsageError` instead of exiting."""

    def error(self, message: str) -> NoReturn:
        """Raise instead of printing the usage block."""
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> ArgumentParser:
    """The full parser with every available sub-command."""
    parser = ArgumentParser(
        prog="apfsa-mj",
        description="APF-SA UAV path planning, flown by a quadrotor in MuJoCo.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    for command in COMMANDS:
        command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        if not args_list:
            args_list = ["fly"]  # the main job on the built-in default
        args = parser.parse_args(args_list)
        handler = getattr(args, "handler", None)
        if handler is None:
            parser.print_help()
            return 2
        status: int = handler(args)
        return status
    except ApfsaError as err:
        print(f"apfsa-mj: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        # A file the user named that the commands' own checks did not catch (a full
        # disk, a name too long, ...): still one line, never a traceback.
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        print(f"apfsa-mj: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("apfsa-mj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
