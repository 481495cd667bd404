"""Flat ``NAME=VALUE`` settings (CLI ``--set``, design and spec files) to Design and Config.

Design parameters use the names of :data:`~strider_jax.design.PARAM_NAMES`; the static
settings ``contact``, ``control_hold``, ``dt``, ``t_max`` and ``precision`` go to
:class:`~strider_jax.config.Config`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from strider_jax.config import Config
from strider_jax.design import PARAM_NAMES, Design, make_design

__all__ = [
    "CONFIG_KEYS",
    "SETTING_NAMES",
    "split_settings",
    "parse_assignments",
    "read_design_file",
    "design_and_config",
]

CONFIG_KEYS: tuple[str, ...] = ("contact", "control_hold", "dt", "t_max", "precision", "engine")
SETTING_NAMES: tuple[str, ...] = (*PARAM_NAMES, *CONFIG_KEYS)
_STRING_KEYS = ("contact", "control_hold", "precision", "engine")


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


def _parse_value(name: str, text: str) -> Any:
    if name in _STRING_KEYS:
        return text
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{name} = {text!r} is not a number") from None
    if math.isnan(value):
        raise ValueError(f"{name} = {text!r} is not a number (NaN is not allowed)")
    return value


def parse_assignments(items: Iterable[str]) -> dict[str, Any]:
    """``["l3=0.6", "contact=strict"]`` -> ``{"l3": 0.6, "contact": "strict"}``.

    Raises:
        ValueError: a malformed item, an unknown name or a non-numeric value.
    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--set {item!r}: expected NAME=VALUE")
        split_settings({name: None})
        out[name] = _parse_value(name, text.strip())
    return out


def read_design_file(path: str | Path) -> dict[str, Any]:
    """Flat settings from a TOML file of ``name = value`` lines (top level only).

    Raises:
        ValueError: the file is missing, not TOML, or has an unknown key.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"design file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"design file {str(path)!r} is not valid TOML: {err}") from None
    for name, value in data.items():
        split_settings({name: None})
        if isinstance(value, dict):
            raise ValueError(f"design file {str(path)!r}: {name} must be a value, not a table")
    return dict(data)


def design_and_config(settings: Mapping[str, Any], base: Config | None = None,
                      **config_changes: Any) -> tuple[Design, Config]:
    """A validated single :class:`Design` and a :class:`Config` from flat settings.

    The design is built in the configured precision.
    """
    design_over, config_over = split_settings(settings)
    config = (base or Config()).replace(**config_over, **config_changes)
    return make_design(design_over, dtype=config.dtype), config
