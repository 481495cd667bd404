"""Manufacturing and set-up tolerances: how far a built robot may differ from its design
(host only, no JAX on import; the perturbed copies are :mod:`strider_jax.robust.perturb`).

Every perturbation is **uniform** over its band: a tolerance is quoted as a bound (a part
outside ``+-2 mm`` is out of spec and rejected), and the uniform law is the
least-informative law on a bounded interval; a normal law would need a standard deviation
nobody quoted and its tails would cross the bounds that keep a design physical (lengths and
masses > 0, the CG on its link). The ground friction is uniform over the range of floors
the robot should walk on, for the same reason.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from strider_jax.core.config import is_real

__all__ = ["Tolerances"]


@dataclass(frozen=True)
class Tolerances:
    """Half-widths of the uniform perturbation bands (see the module doc).

    Attributes:
        length: link lengths ``l1..l4``, absolute, default 0.002 [m] (+-2 mm).
        cg: CG positions ``c1..c4`` along their links, absolute, default 0.005 [m] (+-5 mm).
        mass: link masses, relative, default 0.03 [-] (+-3 %), in [0, 1).
        inertia: link inertias about their CGs, relative, default 0.10 [-] (+-10 %), in
            [0, 1).
        k: rotator gain, relative, default 0.05 [-] (+-5 %).
        shank_angle0_deg: release shank angle, absolute, default 0.5 [deg].
        phi0_deg: hip-flexure set point ``phi0``, absolute, default 0.5 [deg].
        mu_low: lowest ground friction coefficient, default 0.5 [-].
        mu_high: highest ground friction coefficient, default 1.0 [-]; ``mu_low ==
            mu_high`` fixes the friction.

    Every width is finite and >= 0; 0 switches that perturbation off (:meth:`none`).

    Raises:
        ValueError: a negative or non-finite width, a relative width >= 1, or
            ``mu_low > mu_high`` (the message names the field).
    """

    length: float = 0.002
    cg: float = 0.005
    mass: float = 0.03
    inertia: float = 0.10
    k: float = 0.05
    shank_angle0_deg: float = 0.5
    phi0_deg: float = 0.5
    mu_low: float = 0.5
    mu_high: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (is_real(value) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"tolerances.{f.name} = {value!r} is invalid; allowed: a "
                                 f"finite number >= 0 ({_UNITS[f.name]})")
            object.__setattr__(self, f.name, float(value))
        for name in ("mass", "inertia"):
            if getattr(self, name) >= 1.0:
                raise ValueError(f"tolerances.{name} = {getattr(self, name)!r} is invalid; "
                                 f"allowed range [0, 1) (relative, keeps {name} > 0)")
        if self.mu_low > self.mu_high:
            raise ValueError(f"tolerances.mu_low = {self.mu_low!r} is above tolerances.mu_high "
                             f"= {self.mu_high!r}; allowed: mu_low <= mu_high")

    @classmethod
    def none(cls) -> Tolerances:
        """No perturbation of the geometry, masses, gain or pose; ``mu`` in [0.5, 1.0]."""
        zero = {f.name: 0.0 for f in dataclasses.fields(cls) if not f.name.startswith("mu")}
        return cls(**zero)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> Tolerances:
        """Tolerances from ``{field: value}`` (a spec's ``[tolerances]`` table).

        ``mu = [low, high]`` is accepted for ``mu_low``/``mu_high``; fields not given keep
        their defaults.

        Raises:
            ValueError: an unknown key (the message lists the known ones) or a bad value.
        """
        if not isinstance(mapping, Mapping | None):
            raise ValueError(f"tolerances must be a table, got {mapping!r}")
        values = dict(mapping or {})
        if "mu" in values:
            mu = values.pop("mu")
            if not (isinstance(mu, list | tuple) and len(mu) == 2):
                raise ValueError(f"tolerances.mu = {mu!r} is invalid; expected [low, high]")
            values.setdefault("mu_low", mu[0])
            values.setdefault("mu_high", mu[1])
        known = [f.name for f in dataclasses.fields(cls)]
        for key in values:
            if key not in known:
                raise ValueError(f"unknown tolerance {key!r}; known: {', '.join(known)}, mu")
        return cls(**values)

    def to_dict(self) -> dict[str, float]:
        """``{field: value}``, JSON-ready."""
        return dataclasses.asdict(self)


_UNITS = {"length": "m", "cg": "m", "mass": "relative", "inertia": "relative", "k": "relative",
          "shank_angle0_deg": "deg", "phi0_deg": "deg", "mu_low": "-", "mu_high": "-"}
