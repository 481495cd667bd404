"""Flat ``NAME=VALUE`` settings (CLI ``--set``, design and spec files) to Design and Config.

The one ``NAME=VALUE`` layer: every ``NAME=VALUE`` or ``NAME=LO:HI`` item of the CLI is
split by :func:`split_assignment`. Design parameters use the names of
:data:`~strider_jax.core.params.PARAM_NAMES`; the static settings ``contact``,
``control_hold``, ``dt``, ``t_max`` and ``precision`` go to
:class:`~strider_jax.core.config.Config`. Importing this module loads no JAX.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from strider_jax.core.config import SETTING_KEYS, is_real
from strider_jax.core.params import PARAM_NAMES, param

if TYPE_CHECKING:
    from strider_jax.core.config import Config
    from strider_jax.core.design import Design

__all__ = [
    "CONFIG_KEYS",
    "SETTING_NAMES",
    "STRING_SETTINGS",
    "split_settings",
    "split_assignment",
    "parse_number",
    "parse_assignments",
    "parse_bounds",
    "read_design_file",
    "design_and_config",
]

CONFIG_KEYS: tuple[str, ...] = SETTING_KEYS
"""The static settings (:data:`strider_jax.core.config.SETTING_KEYS`)."""
SETTING_NAMES: tuple[str, ...] = (*PARAM_NAMES, *CONFIG_KEYS)
STRING_SETTINGS: tuple[str, ...] = tuple(k for k in SETTING_KEYS if k not in ("dt", "t_max"))
"""The settings whose values are strings (every other one is a number)."""


def split_settings(settings: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split flat settings into ``(design_overrides, config_overrides)``.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    design, config = {}, {}
    for name, value in settings.items():
        if name in CONFIG_KEYS:
            config[name] = value
        elif name in PARAM_NAMES:
            design[name] = value
        else:
            raise ValueError(
                f"unknown setting {name!r}; known settings: {', '.join(SETTING_NAMES)}"
            )
    return design, config


def split_assignment(item: str, flag: str = "--set", form: str = "NAME=VALUE"
                     ) -> tuple[str, str]:
    """``"l3 = 0.6"`` -> ``("l3", "0.6")`` (both stripped).

    Raises:
        ValueError: no ``=`` or an empty name; the message names ``flag`` and ``form``.
    """
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"{flag} {item!r}: expected {form}")
    return name, text.strip()


def parse_number(text: str, where: str) -> float:
    """``text`` as a float (inf allowed, NaN not).

    Raises:
        ValueError: ``"{where} = 'text' is not a number"``.
    """
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{where} = {text!r} is not a number") from None
    if math.isnan(value):
        raise ValueError(f"{where} = {text!r} is not a number (NaN is not allowed)")
    return value


def parse_assignments(items: Iterable[str]) -> dict[str, Any]:
    """``["l3=0.6", "contact=strict"]`` -> ``{"l3": 0.6, "contact": "strict"}``.

    Raises:
        ValueError: a malformed item, an unknown name or a non-numeric value.
    """
    out: dict[str, Any] = {}
    for item in items:
        name, text = split_assignment(item)
        split_settings({name: None})
        out[name] = text if name in STRING_SETTINGS else parse_number(text, name)
    return out


def parse_bounds(items: Iterable[str], flag: str = "--bounds") -> dict[str, tuple[float, float]]:
    """``["l3=0.4:0.8"]`` -> ``{"l3": (0.4, 0.8)}`` (design-parameter names only).

    Raises:
        ValueError: a malformed item, an unknown name or a non-numeric bound.
    """
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        name, rest = split_assignment(item, flag, "NAME=LO:HI")
        lo_text, colon, hi_text = rest.partition(":")
        if not colon:
            raise ValueError(f"{flag} {item!r}: expected NAME=LO:HI")
        try:
            param(name)
        except ValueError as err:
            raise ValueError(f"{flag} {item!r}: {err}") from None
        try:
            out[name] = (float(lo_text), float(hi_text))
        except ValueError:
            raise ValueError(f"{flag} {item!r}: LO and HI must be numbers") from None
    return out


def read_design_file(path: str | Path) -> dict[str, Any]:
    """Flat settings from a TOML file of ``name = value`` lines (top level only).

    Raises:
        ValueError: the file is missing, not TOML, has an unknown key, a table, or a design
            parameter that is not a number (named with the file).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"design file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"design file {str(path)!r} is not valid TOML: {err}") from None
    for name, value in data.items():
        if isinstance(value, dict):
            raise ValueError(f"design file {str(path)!r}: {name} must be a value, not a table "
                             "(the file holds name = value lines only)")
        design, _ = split_settings({name: value})
        if design and not is_real(value):
            raise ValueError(f"design file {str(path)!r}: {name} = {value!r} is not a number")
    return dict(data)


def check_settings(settings: Mapping[str, Any]) -> None:
    """Check flat settings on the host before anything loads JAX: every name known, every
    design value in its range and every CG on its link (the links not given at their Table
    2 lengths), every setting accepted by :class:`~strider_jax.core.config.Config`.
    :func:`design_and_config` checks all of it again.

    Raises:
        ValueError: the first bad name or value, named with its allowed range.
    """
    from strider_jax.core.config import Config
    from strider_jax.core.params import check_values

    design, config = split_settings(settings)
    links = {p.name: p.default for p in map(param, PARAM_NAMES)
             if p.field in ("length", "cg") and p.default is not None}
    check_values({**links, **design})
    Config().replace(**config)


def design_and_config(settings: Mapping[str, Any], base: Config | None = None,
                      **config_changes: Any) -> tuple[Design, Config]:
    """A validated single :class:`Design` and a :class:`Config` from flat settings.

    The design is built in the configured precision.
    """
    from strider_jax.core.config import Config
    from strider_jax.core.design import make_design

    design_over, config_over = split_settings(settings)
    config = (base or Config()).replace(**config_over, **config_changes)
    return make_design(design_over, dtype=config.dtype), config
