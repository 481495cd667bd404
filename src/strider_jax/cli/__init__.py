"""The ``strider`` command line: a thin shell over the Python API.

Each subcommand lives in its own module exposing ``add_parser(subparsers)`` and
``run(args) -> int``; heavy imports (JAX model, matplotlib, mujoco) happen inside ``run``,
after the input is checked, so a bad argument is answered without loading JAX. Errors in
user input print ``strider: error: ...`` and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from strider_jax.core.compile_cache import CACHE_ENV as CACHE_ENV
from strider_jax.core.compile_cache import compilation_cache_dir as compilation_cache_dir
from strider_jax.core.compile_cache import enable_compilation_cache as enable_compilation_cache

__all__ = ["main"]

_COMMANDS = (
    "simulate",
    "sweep",
    "top",
    "front",
    "info",
    "plot",
    "sensitivity",
    "report",
    "refine",
    "robust",
    "calibrate",
    "crosscheck",
    "view3d",
    "walk",
)


def _available_commands() -> list[tuple[str, object]]:
    modules = []
    for name in _COMMANDS:
        try:
            modules.append((name, importlib.import_module(f"strider_jax.cli.{name}")))
        except ModuleNotFoundError as err:
            if err.name != f"strider_jax.cli.{name}":
                raise
    return modules


class _Version(argparse.Action):
    """``--version``: asks git for the commit only when given."""

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        from strider_jax.core.provenance import version_line

        print(version_line())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="strider", description="STriDER single-step design-space explorer (JAX)."
    )
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="print the version and, in a git checkout, the commit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for _, module in _available_commands():
        module.add_parser(sub)
    return parser


SETTING_FLAGS = {"cvar_alpha": "cvar"}
"""Settings whose flag's ``dest`` has another name (``RobustSettings.cvar_alpha``: ``--cvar``)."""


def named_by_flag(message: str, parser: argparse.ArgumentParser,
                  args: argparse.Namespace) -> str:
    """A library error ``NAME = value is invalid ...`` about a setting that the command took
    from a flag (its value is the flag's, ``repr`` for ``repr``), with the flag in place of
    ``NAME`` (``--rel-tol = -1.0 is invalid ...``): the user reads the name they typed.
    Other messages (a ``--set NAME=...`` value, a spec key) are returned as they are."""
    name, sep, rest = message.partition(" = ")
    if not sep or not name.isidentifier():
        return message
    dest = SETTING_FLAGS.get(name, name)
    if not (hasattr(args, dest) and rest.startswith(repr(getattr(args, dest)))):
        return message
    for group in parser._subparsers._group_actions if parser._subparsers else ():
        sub = group.choices.get(args.command)
        for action in sub._actions if sub is not None else ():
            if action.dest == dest and action.option_strings:
                return f"{max(action.option_strings, key=len)} = {rest}"
    return message


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``strider`` console script."""
    try:
        return _run(argv)
    except BrokenPipeError:
        # the reader left (`strider top DIR | head`): no traceback, and nothing more to the
        # closed pipe at exit (Python's documented recipe); 141 = 128 + SIGPIPE, as a shell
        # reports a command that the signal stopped
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit:  # --help, --version or a usage error, printed: flush it here
        sys.stdout.flush()
        raise
    try:
        from strider_jax.cli._common import claim_outputs

        claim_outputs(args)
        enable_compilation_cache()
        code = int(args.run(args) or 0)
        sys.stdout.flush()  # here, so that a closed pipe is caught in main
        return code
    except ValueError as err:
        print(f"strider: error: {named_by_flag(str(err), parser, args)}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("strider: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
