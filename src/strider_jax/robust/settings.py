"""The settings of the robust objective, and their checks (host only, no JAX on import: the
sweep spec parses its ``[robust]`` table into a :class:`RobustSettings`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from strider_jax.core.config import check_count, is_real, plain_numbers

__all__ = ["RobustSettings", "check_cvar", "check_weight"]


def check_cvar(cvar_alpha: Any) -> float:
    """``cvar_alpha`` as a float in (0, 1].

    Raises:
        ValueError: outside (0, 1] (names ``cvar_alpha``).
    """
    if not (is_real(cvar_alpha) and math.isfinite(cvar_alpha) and 0.0 < cvar_alpha <= 1.0):
        raise ValueError(f"cvar_alpha = {cvar_alpha!r} is invalid; allowed range (0, 1] "
                         "(1 = the mean over the copies)")
    return float(cvar_alpha)


def check_weight(weight: Any) -> float:
    """``weight`` as a float, finite and >= 0 (the margin-penalty weight ``w``)."""
    if not (is_real(weight) and math.isfinite(weight) and weight >= 0.0):
        raise ValueError(f"weight = {weight!r} is invalid; allowed: a finite number >= 0 "
                         "(the margin-penalty weight)")
    return float(weight)


@dataclass(frozen=True)
class RobustSettings:
    """How the robust objective is taken: copies, their draws, the CVaR level, the penalty.

    The sweep spec's ``[robust]`` table parses to one (its ``cvar`` key is ``cvar_alpha``);
    :class:`strider_jax.refine.robust.RobustSettings` extends it with the refinement's own.

    Attributes:
        samples: perturbed copies ``S`` per design (common random numbers), >= 1.
        seed: seed of the unit draws.
        cvar_alpha: CVaR level of ``robust_cost`` in (0, 1] (1 = the mean).
        weight: margin-penalty weight ``w`` of ``robust_cost`` (>= 0).
    """

    samples: int = 16
    seed: int = 0
    cvar_alpha: float = 1.0
    weight: float = 1.0

    def __post_init__(self) -> None:
        check_count(self.samples, "samples")
        check_cvar(self.cvar_alpha)
        check_weight(self.weight)
        plain_numbers(self)  # a subclass's float fields too

    @property
    def cvar(self) -> float:
        """``cvar_alpha`` under the sweep spec's name (``[robust] cvar``)."""
        return self.cvar_alpha
