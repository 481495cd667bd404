"""Helpers shared by the subcommands: ``--set``/``--design`` parsing, JSON output, and the
output options (:func:`add_output`), which :func:`claim_outputs` checks before any work."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from strider_jax.core.settings import SETTING_NAMES, parse_assignments, read_design_file

__all__ = ["Output", "add_design_arguments", "add_output", "claim_outputs", "output_options",
           "settings_from_args", "enable_x64", "print_json", "jsonable"]

_OUTPUTS = "_strider_outputs"
"""The attribute of a parser (and the default of its namespace) listing its outputs."""


@dataclass(frozen=True)
class Output:
    """One output option of a command.

    Attributes:
        flag: the option, e.g. ``"--out"``.
        dest: its attribute on the parsed namespace.
        files: the names the command writes inside the folder the option names (None:
            the option names one file).
        companions: files written beside it, as ``str.format`` templates of the path's
            ``stem`` and ``suffix`` (``"{stem}_contact{suffix}"``).
        folder: the option names a folder that must not exist (without ``--force``).
        claimed: False where the command claims the output itself (``sweep --out``, a
            resumable results folder with its own ``--force-new``).
    """

    flag: str
    dest: str
    files: tuple[str, ...] | None = None
    companions: tuple[str, ...] = ()
    folder: bool = False
    claimed: bool = True

    def paths(self, value: str) -> list[Path]:
        path = Path(value)
        return [path, *(path.with_name(c.format(stem=path.stem, suffix=path.suffix))
                        for c in self.companions)]


def add_output(parser: argparse.ArgumentParser, flag: str, *, files: Sequence[str] | None = None,
               companions: Sequence[str] = (), folder: bool = False, claimed: bool = True,
               force: bool = True, force_help: str = "overwrite existing output files",
               **kwargs: Any) -> None:
    """Add the output option ``flag`` (``kwargs`` go to ``add_argument``) and ``--force``.

    Every option of the CLI that names a file or folder it writes is added here, so that
    :func:`claim_outputs` refuses an existing one before the command runs (and
    ``tests/test_reliability.py`` finds them all); ``claimed=False``: the command claims it
    itself, first thing in ``run``; ``force=False``: no ``--force`` (``sweep`` has
    ``--force-new``).
    """
    action = parser.add_argument(flag, **kwargs)
    if force and "--force" not in parser._option_string_actions:
        parser.add_argument("--force", action="store_true", help=force_help)
    outputs = (*getattr(parser, _OUTPUTS, ()),
               Output(flag, action.dest, tuple(files) if files is not None else None,
                      tuple(companions), folder, claimed))
    setattr(parser, _OUTPUTS, outputs)
    parser.set_defaults(**{_OUTPUTS: outputs})


def output_options(parser: argparse.ArgumentParser) -> tuple[Output, ...]:
    """The outputs registered on ``parser`` with :func:`add_output`."""
    return getattr(parser, _OUTPUTS, ())


def claim_outputs(args: argparse.Namespace) -> None:
    """Refuse to overwrite any existing output of the parsed command (unless ``--force``):
    the one check, run by ``main`` before the command imports anything heavy.

    Raises:
        ValueError: an output (or a companion file, or one of a folder's ``files``) exists,
            naming it and ``--force``.
    """
    from strider_jax.sweep.output import claim_output

    force = bool(getattr(args, "force", False))
    resume = bool(getattr(args, "resume", False))
    for out in getattr(args, _OUTPUTS, ()):
        value = getattr(args, out.dest, None)
        if not value or not out.claimed:
            continue
        if out.folder:
            path = Path(value)
            if path.exists() and not path.is_dir():
                raise ValueError(f"{out.flag} {str(path)!r} is a file, not a directory")
            if path.exists() and not force:
                raise ValueError(f"{out.flag} {str(path)!r} exists; pass --force to "
                                 f"overwrite it, or choose another {out.flag}")
            continue
        if out.files is not None:
            claim_output(value, force=force, resume=resume, files=out.files, flag=out.flag)
            continue
        for path in out.paths(value):
            claim_output(path, force=force, flag=out.flag)



def add_design_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--set NAME=VALUE`` (repeatable) and ``--design FILE.toml``."""
    parser.add_argument(
        "--set", dest="settings", action="append", default=[], metavar="NAME=VALUE",
        help="override a design parameter or setting; names: " + ", ".join(SETTING_NAMES),
    )
    parser.add_argument("--design", metavar="FILE.toml",
                        help="TOML file of NAME = VALUE settings (--set wins)")


def settings_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Merged flat settings: the ``--design`` file, then every ``--set``."""
    settings = read_design_file(args.design) if getattr(args, "design", None) else {}
    settings.update(parse_assignments(getattr(args, "settings", [])))
    return settings


_TRIPOD_FLAGS = {"dt": "--dt-3d", "t_max": "--t-max-3d"}
"""The 3D model's settings whose flags carry another name than the planar ``--set`` ones."""


def tripod_options(options_class: Any, **values: Any) -> Any:
    """``options_class(**values)`` (the 3D tripod's options from the flags), its errors
    naming the flag: ``--dt-3d = 0.1 is invalid`` (not ``dt``, a planar setting's name)."""
    try:
        return options_class(**values)
    except ValueError as error:
        name, sep, rest = str(error).partition(" = ")
        if sep and name in _TRIPOD_FLAGS:
            raise ValueError(f"{_TRIPOD_FLAGS[name]} = {rest}") from None
        raise


def enable_x64() -> None:
    """Turn on 64-bit JAX (the CLI is the only place that does)."""
    import jax

    jax.config.update("jax_enable_x64", True)


def jsonable(value: Any) -> Any:
    """Convert NumPy/JAX scalars and arrays to JSON types (non-finite floats -> None)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def print_json(obj: Any) -> None:
    """Print ``obj`` as one JSON object on stdout; a dict gets a ``provenance`` key
    (:func:`strider_jax.core.provenance.provenance`: version and commit) unless it has one."""
    if isinstance(obj, dict) and "provenance" not in obj:
        from strider_jax.core.provenance import provenance

        obj = {**obj, "provenance": provenance()}
    print(json.dumps(jsonable(obj), indent=2))
