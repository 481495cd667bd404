"""Value checks shared by the spec parser: every failure is a :class:`SpecError` naming the key."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from strider_jax.core.config import is_integer, is_real

__all__ = ["SpecError", "check_keys", "number", "integer", "choice", "boolean"]


class SpecError(ValueError):
    """A sweep spec is invalid; the message names the offending key (``axes.l3.num``)."""


def check_keys(table: Any, where: str, allowed: Iterable[str],
               required: Iterable[str] = ()) -> Mapping[str, Any]:
    """Check that ``table`` is a TOML table with only ``allowed`` keys and every ``required`` one.

    Raises:
        SpecError: not a table, an unknown key (the allowed ones are listed) or a missing key.
    """
    allowed = tuple(allowed)
    if not isinstance(table, Mapping):
        raise SpecError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    for key in table:
        if key not in allowed:
            raise SpecError(f"{where}: unknown key {key!r}; allowed keys: {', '.join(allowed)}")
    for key in required:
        if key not in table:
            raise SpecError(f"{where}: missing key {key!r}")
    return table


def number(value: Any, where: str, allow_inf: bool = False) -> float:
    """A real number (TOML int or float, not a bool), finite unless ``allow_inf``."""
    ok = is_real(value)
    if ok and (math.isnan(value) or (math.isinf(value) and not allow_inf)):
        ok = False
    if not ok:
        what = "a number" if allow_inf else "a finite number"
        raise SpecError(f"{where} = {value!r} is invalid; expected {what}")
    return float(value)


def integer(value: Any, where: str, low: int, high: int | None = None) -> int:
    """An integer in ``[low, high]`` (a TOML integer, not a float or a bool)."""
    if not is_integer(value):
        raise SpecError(f"{where} = {value!r} is invalid; expected an integer")
    if value < low or (high is not None and value > high):
        rng = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise SpecError(f"{where} = {value!r} is invalid; allowed: integer {rng}")
    return int(value)


def choice(value: Any, where: str, allowed: Iterable[str]) -> str:
    """One of the ``allowed`` strings."""
    allowed = tuple(allowed)
    if value not in allowed:
        raise SpecError(f"{where} = {value!r} is invalid; allowed: {' | '.join(allowed)}")
    return value


def boolean(value: Any, where: str) -> bool:
    """A TOML boolean."""
    if not isinstance(value, bool):
        raise SpecError(f"{where} = {value!r} is invalid; expected true or false")
    return value
