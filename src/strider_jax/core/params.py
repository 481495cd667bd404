"""The design-parameter space: one table of flat names, and every rule on it.

Each traced design parameter has a flat public name (``l3``, ``c4``, ``k``, ...) used by
the CLI, spec files, result tables, sensitivity reports and refinement boxes. :data:`PARAMS`
holds one :class:`Param` row per name: the :class:`~strider_jax.core.design.Design` field it
lives in, its unit, its allowed range and its default (the paper's Table 2). Adding a
parameter is one row here and one field on ``Design``.

The rules, each written once:

- a value lies in its parameter's range (:meth:`Param.invalid`), an interval too
  (:meth:`Param.leaves`);
- the CG lies on its link, ``0 <= c_i <= l_i`` (:data:`CG_LINKS`, :func:`cg_outside`), the
  only rule that couples two parameters;
- a name is known (:func:`param`, :func:`check_names`, :func:`parse_names`);
- rod inertias ``I_i = s m_i l_i^2 / 12`` (:func:`rod_inertia`);
- a box of parameter ranges (:class:`Box`), for refinement and Sobol sampling.

Host-only (NumPy, no JAX): spec parsing, the CLI and plots use it without loading JAX.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from strider_jax.core.config import is_integer

__all__ = [
    "Param",
    "PARAMS",
    "PARAM_NAMES",
    "CG_LINKS",
    "PAPER_BOX",
    "Box",
    "param",
    "check_names",
    "parse_names",
    "rod_inertia",
    "cg_outside",
    "check_values",
    "check_sobol_n",
    "invalid_rows",
]


class Param(NamedTuple):
    """A flat, public design-parameter name.

    Attributes:
        name: public name (CLI ``--set``, spec files, result columns).
        field: the :class:`~strider_jax.core.design.Design` field holding it.
        index: link index (0-based) within a (4,) field, or None for a scalar field.
        unit: SI unit of the value as stored.
        low: smallest allowed value.
        high: largest allowed value.
        low_open: True if ``low`` itself is excluded.
        doc: one-line description.
        default: the paper's value (Table 2), or None for an inertia (rod formula).
        allow_inf: True if ``+inf`` is a value (a torque limit that is off).
    """

    name: str
    field: str
    index: int | None
    unit: str
    low: float
    high: float
    low_open: bool
    doc: str
    default: float | None = None
    allow_inf: bool = False

    def range_text(self) -> str:
        """The allowed range with its unit, e.g. ``(0, inf) m``; an infinite end is open
        unless infinity is a value (``allow_inf``: ``(0, inf] N m``)."""
        left = "(" if self.low_open or math.isinf(self.low) else "["
        right = "]" if math.isfinite(self.high) or self.allow_inf else ")"
        return f"{left}{self.low:g}, {self.high:g}{right} {self.unit}".rstrip()

    def below(self, value: Any) -> Any:
        """``value`` is under the lower bound (``<=`` for an open bound), elementwise."""
        return value <= self.low if self.low_open else value < self.low

    def invalid(self, value: Any, xp: Any = np) -> Any:
        """Which values are not allowed: NaN, inf (unless ``allow_inf``) or out of range
        (elementwise); ``xp`` is the array module, ``jax.numpy`` for a traced value."""
        value = np.asarray(value, dtype=float) if xp is np else xp.asarray(value)
        finite_ok = xp.isfinite(value) | (self.allow_inf & ~xp.isnan(value))
        return ~finite_ok | self.below(value) | (value > self.high)

    def leaves(self, low: float, high: float) -> bool:
        """The interval ``[low, high]`` reaches outside the allowed range."""
        return bool(self.below(low) or high > self.high)


_INF = math.inf
_LINK = ("stance triangle", "pelvis", "thigh", "shank")
_LENGTH = (1.87, 0.187, 0.50, 1.3)
_CG = (0.898, 0.0935, 0.1, 0.42)
_MASS = (2.05, 5.0, 0.75, 1.30)


def _link_params() -> list[Param]:
    out: list[Param] = []
    for i, link in enumerate(_LINK):
        n = i + 1
        out += [
            Param(f"l{n}", "length", i, "m", 0.0, _INF, True, f"{link} length", _LENGTH[i]),
            Param(f"c{n}", "cg", i, "m", 0.0, _INF, False,
                  f"{link} CG distance from its proximal joint, in [0, l{n}]", _CG[i]),
            Param(f"m{n}", "mass", i, "kg", 0.0, _INF, True, f"{link} mass", _MASS[i]),
            Param(f"I{n}", "inertia", i, "kg m^2", 0.0, _INF, True,
                  f"{link} inertia about its CG (overrides the rod formula)"),
        ]
    return out


PARAMS: dict[str, Param] = {
    p.name: p
    for p in [
        *_link_params(),
        Param("inertia_scale", "inertia_scale", None, "-", 0.0, _INF, True,
              "scale s of the rod inertias I_i = s m_i l_i^2 / 12", 1.0),
        Param("k", "k", None, "N m/rad", -_INF, _INF, False, "self-excited rotator gain", 5.0),
        Param("kp", "kp", None, "N m/rad", 0.0, _INF, False, "flexure PD stiffness", 200.0),
        Param("kd", "kd", None, "N m s/rad", 0.0, _INF, False, "flexure PD damping", 5.0),
        Param("phi0", "phi0", None, "rad", -math.pi, math.pi, False, "flexure set point", 0.0),
        Param("b_knee", "b_knee", None, "N m s/rad", 0.0, _INF, False, "knee viscous damping",
              0.0),
        Param("tau_max_rotator", "tau_max_rotator", None, "N m", 0.0, _INF, True,
              "rotator torque limit (inf = off)", _INF, allow_inf=True),
        Param("tau_max_flexure", "tau_max_flexure", None, "N m", 0.0, _INF, True,
              "flexure torque limit (inf = off)", _INF, allow_inf=True),
        Param("shank_angle0_deg", "shank_angle0_deg", None, "deg", -90.0, 90.0, False,
              "initial shank angle from the downward vertical (> 0: foot ahead of knee)", 0.0),
        Param("cg_offset", "cg_offset", None, "m", -_INF, _INF, False,
              "robot CG ahead of the stance pin O at release", 0.01),
        Param("arm_height", "arm_height", None, "m", 0.0, _INF, True,
              "foot height that arms touchdown", 0.01),
        Param("g", "gravity", None, "m/s^2", 0.0, _INF, True, "gravitational acceleration", 9.81),
        *[Param(f"w{n}", "cost_weights", n - 1, "-", 0.0, _INF, False,
                f"weight of cost term {n}", 1.0) for n in range(1, 5)],
        Param("mu", "mu", None, "-", 0.0, _INF, False,
              "swing-foot Coulomb friction coefficient (contact=liftoff)", 0.8),
        Param("min_clearance", "min_clearance", None, "m", 0.0, _INF, False,
              "smallest swing-foot clearance of a valid step", 0.02),
        Param("max_end_lean_deg", "max_end_lean_deg", None, "deg", 0.0, 90.0, True,
              "largest |end lean| of a valid step", 10.0),
    ]
}
PARAM_NAMES: tuple[str, ...] = tuple(PARAMS)

CG_LINKS: tuple[tuple[str, str], ...] = tuple((f"c{i}", f"l{i}") for i in range(1, 5))
"""``(c_i, l_i)`` name pairs of the CG-inside-link rule ``c_i <= l_i``."""

PAPER_BOX: dict[str, tuple[float, float]] = {
    "l3": (0.5, 1.5),
    "l4": (0.5, 1.5),
    "c4": (0.0, 0.75),
}
"""The ranges [m] of the paper's grid optimisation of l3, l4, c4 (its "Parametric Study")."""


def param(name: str) -> Param:
    """The row of flat parameter ``name``.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    try:
        return PARAMS[name]
    except KeyError:
        raise ValueError(
            f"unknown design parameter {name!r}; known parameters: {', '.join(PARAM_NAMES)}"
        ) from None


def check_names(names: Iterable[str]) -> tuple[str, ...]:
    """``names`` as a tuple, each known and none repeated.

    Raises:
        ValueError: an unknown or repeated name, or no name at all.
    """
    names = tuple(names)
    for name in names:
        param(name)
    if not names:
        raise ValueError("no parameters given: name at least one")
    if len(set(names)) != len(names):
        raise ValueError(f"parameters repeat a name: {', '.join(names)}")
    return names


def parse_names(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"l3,l4,c4,k"`` -> ``("l3", "l4", "c4", "k")`` (checked by :func:`check_names`)."""
    items = text.split(",") if isinstance(text, str) else list(text)
    return check_names(n.strip() for n in items if n.strip())


def rod_inertia(mass: Any, length: Any, scale: Any = 1.0) -> Any:
    """The slender-rod inertia about the CG, ``I = s m l^2 / 12`` [kg m^2].

    Elementwise on NumPy or JAX arrays (or pandas columns) of any matching shapes.
    """
    return scale * mass * length**2 / 12.0


def cg_outside(cg: Any, length: Any, xp: Any = np) -> Any:
    """Where the CG lies beyond the end of its link, ``c_i > l_i`` (elementwise; ``xp`` the
    array module, ``jax.numpy`` for traced values)."""
    return xp.asarray(cg) > xp.asarray(length)


def _first(mask: np.ndarray) -> int | None:
    return None if mask.ndim == 0 else int(np.flatnonzero(mask)[0])


def check_values(columns: Mapping[str, Any]) -> None:
    """Raise for the first value outside its range, then for the first CG off its link.

    Args:
        columns: ``{name: value () or (B,)}``; the CG rule is checked for each link whose
            ``c_i`` and ``l_i`` are both given.

    Raises:
        ValueError: naming the parameter, the value, (for a batch) the first offending
            design and the allowed range.
    """
    for name, value in columns.items():
        spec = param(name)
        value = np.asarray(value, dtype=float)
        bad = spec.invalid(value)
        if np.any(bad):
            idx = _first(bad)
            where = "" if idx is None else f" (design {idx})"
            what = ("inertia must be positive and finite" if spec.field == "inertia"
                    else f"allowed range {spec.range_text()}")
            raise ValueError(f"{name} = {float(np.ravel(value)[idx or 0])!r}{where} is invalid: "
                             f"{spec.doc}; {what}")
    for c, length in CG_LINKS:
        if c not in columns or length not in columns:
            continue
        cv, lv = np.asarray(columns[c], float), np.asarray(columns[length], float)
        bad = cg_outside(cv, lv)
        if np.any(bad):
            idx = _first(bad)
            where = "" if idx is None else f" (design {idx})"
            raise ValueError(
                f"{c} = {np.ravel(cv)[idx or 0]:g} m lies outside its link{where}: "
                f"the CG must satisfy 0 <= {c} <= {length} = {np.ravel(lv)[idx or 0]:g} m"
            )


def check_sobol_n(n: Any, name: str = "n") -> None:
    """Saltelli's Sobol sample takes ``n`` base samples, a power of two >= 2.

    Raises:
        ValueError: otherwise, naming ``name``.
    """
    if not (is_integer(n) and n >= 2 and n & (n - 1) == 0):
        raise ValueError(f"{name} = {n!r} is invalid; Sobol sampling needs a power of two "
                         ">= 2 (e.g. 64, 128, 256)")


def invalid_rows(columns: Mapping[str, Any], fixed: Callable[[str], Any]
                 ) -> tuple[np.ndarray, dict[str, int]]:
    """Which rows of swept values break a rule, and how many break each rule first.

    Args:
        columns: swept values ``{name: (R,)}``.
        fixed: the value of a parameter that is not swept (e.g. ``base.get``).

    Returns:
        ``bad`` (R,) bool and ``{rule: count}`` (``"k range"``, ``"c4 > l4"``), each row
        counted under the first rule it breaks.
    """
    n = len(next(iter(columns.values()))) if columns else 0
    bad = np.zeros(n, bool)
    reasons: dict[str, int] = {}

    def note(mask: np.ndarray, rule: str) -> None:
        nonlocal bad
        new = mask & ~bad
        if new.any():
            reasons[rule] = reasons.get(rule, 0) + int(new.sum())
        bad |= mask

    for name, col in columns.items():
        note(param(name).invalid(col), f"{name} range")
    for c, length in CG_LINKS:
        if c in columns or length in columns:
            cv = np.asarray(columns[c]) if c in columns else float(fixed(c))
            lv = np.asarray(columns[length]) if length in columns else float(fixed(length))
            note(np.broadcast_to(cg_outside(cv, lv), (n,)), f"{c} > {length}")
    return bad, reasons


@dataclass(frozen=True)
class Box:
    """Independent ranges of some design parameters (static, hashable).

    Refinement optimises in normalised coordinates ``u = (theta - low) / (high - low)``
    (:meth:`to_unit`, :meth:`from_unit`); Sobol sampling draws ``ln p`` uniformly where
    ``log`` (:meth:`problem`, :meth:`to_params`).

    Attributes:
        names: parameter names, (P,).
        low: lower bounds, (P,) [unit of each parameter].
        high: upper bounds, (P,).
        log: sample ``ln p`` uniformly on ``[ln low, ln high]`` where True, (P,).

    Raises:
        ValueError: no or a repeated or unknown name, unequal lengths, an empty, inverted
            or infinite range, a log range with ``low <= 0``, or a range that leaves the
            parameter's allowed range.
    """

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    log: tuple[bool, ...] = field(default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "low", tuple(float(x) for x in self.low))
        object.__setattr__(self, "high", tuple(float(x) for x in self.high))
        d = len(self.names)
        object.__setattr__(self, "log", tuple(bool(x) for x in self.log) or (False,) * d)
        if d == 0:
            raise ValueError("the box has no parameters; give at least one range")
        if not (len(self.low) == len(self.high) == len(self.log) == d):
            raise ValueError("box names, low, high and log must have the same length")
        if len(set(self.names)) != d:
            raise ValueError(f"box parameters repeated: {self.names}")
        for name, lo, hi, lg in zip(self.names, self.low, self.high, self.log, strict=True):
            spec = param(name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name}: the range [{lo:g}, {hi:g}] is empty or inverted; "
                                 "a box needs finite low < high")
            if lg and lo <= 0.0:
                raise ValueError(f"{name}: a log-uniform range needs low > 0, got {lo:g}")
            if spec.leaves(lo, hi):
                raise ValueError(f"{name}: the range [{lo:g}, {hi:g}] leaves the allowed range "
                                 f"{spec.range_text()}")

    @property
    def size(self) -> int:
        """Number of parameters P."""
        return len(self.names)

    def width(self) -> np.ndarray:
        """``high - low``, (P,)."""
        return np.asarray(self.high) - np.asarray(self.low)

    def bounds(self) -> dict[str, list[float]]:
        """``{name: [low, high]}``, JSON-ready (the ``bounds`` a refinement records)."""
        return {n: [lo, hi] for n, lo, hi in zip(self.names, self.low, self.high, strict=True)}

    def _check_points(self, x: Any, name: str) -> None:
        """``x`` has the box's P coordinates on its last axis (a point of fewer would be
        broadcast over every parameter)."""
        shape = np.shape(x)
        if not shape or shape[-1] != self.size:
            raise ValueError(f"{name} has shape {shape}; expected (..., {self.size}), one "
                             f"coordinate for each of {', '.join(self.names)}")

    def to_unit(self, theta: Any) -> np.ndarray:
        """``u = (theta - low) / (high - low)``, (..., P), not clipped."""
        self._check_points(theta, "theta")
        return (np.asarray(theta, float) - np.asarray(self.low)) / self.width()

    def from_unit(self, u: Any) -> Any:
        """``theta = low + u (high - low)``, (..., P), in the dtype of ``u`` (JAX or NumPy)."""
        self._check_points(u, "u")
        dtype = getattr(u, "dtype", np.float64)
        return np.asarray(self.low, dtype) + u * np.asarray(self.width(), dtype)

    def values(self, design: Any) -> np.ndarray:
        """The box parameters of a :class:`~strider_jax.core.design.Design`, (..., P)."""
        return np.stack([np.asarray(design.get(n), float) for n in self.names], axis=-1)

    def apply(self, design: Any, u: Any) -> Any:
        """``design`` with the box parameters set from normalised ``u``: (P,) for every
        design, or ``(*design.batch_shape, P)``, one point a design."""
        batch, points = design.batch_shape, np.shape(u)[:-1]
        if points and points != batch:
            raise ValueError(f"u has shape {np.shape(u)}; expected ({self.size},) or "
                             f"{(*batch, self.size)} for designs of batch shape {batch}")
        theta = self.from_unit(u)
        for j, name in enumerate(self.names):
            design = design.set(name, theta[..., j])
        return design

    def problem(self) -> dict[str, Any]:
        """The SALib problem (in ``ln p`` for log-uniform axes)."""
        bounds = [[math.log(lo), math.log(hi)] if lg else [lo, hi]
                  for lo, hi, lg in zip(self.low, self.high, self.log, strict=True)]
        return {"num_vars": len(self.names), "names": list(self.names), "bounds": bounds}

    def to_params(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """SALib sample rows (N, P) -> parameter columns ``{name: (N,)}``."""
        return {n: (np.exp(x[:, j]) if lg else x[:, j])
                for j, (n, lg) in enumerate(zip(self.names, self.log, strict=True))}

    def to_json(self) -> dict[str, dict[str, Any]]:
        """``{name: {"low", "high", "log"}}``."""
        return {n: {"low": lo, "high": hi, "log": lg}
                for n, lo, hi, lg in zip(self.names, self.low, self.high, self.log, strict=True)}
