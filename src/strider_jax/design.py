"""The design: every traced physical and controller parameter of one STriDER step.

A :class:`Design` is a frozen dataclass registered as a pytree whose leaves are all arrays,
so it can be stacked along a leading batch axis, swept with ``vmap`` and differentiated.
Each parameter also has a flat public name (``l3``, ``c4``, ``k``, ...) used by the CLI,
spec files, result tables and sensitivity reports: :data:`PARAMS` maps the names to fields.

Defaults are the paper's Table 2 (see ``docs/model.md`` for the assumptions behind them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Design",
    "Param",
    "PARAMS",
    "PARAM_NAMES",
    "default_design",
    "make_design",
    "stack_designs",
    "design_from_columns",
    "design_to_columns",
    "validate_design",
]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Design:
    """Physical and controller parameters of the planar four-link STriDER model.

    Links are 1 stance triangle O->H, 2 pelvis H->P, 3 thigh P->K, 4 shank K->F.
    Every field is an array; a batch of designs has a leading axis ``B`` on every field.

    Attributes:
        length: link lengths ``l_i``, (4,) [m].
        cg: CG distance from the proximal joint along the link ``c_i``, (4,) [m].
        mass: link masses ``m_i``, (4,) [kg].
        inertia: inertias about the CG, used where ``inertia_given``, (4,) [kg m^2].
        inertia_given: True where ``inertia`` overrides the rod formula, (4,) bool.
        inertia_scale: ``s`` in the rod formula ``I_i = s m_i l_i^2 / 12``, () [-].
        k: self-excited hip-rotator gain, ``tau_r = -k theta_sh``, () [N m/rad].
        kp: hip-flexure PD stiffness, () [N m/rad].
        kd: hip-flexure PD damping, () [N m s/rad].
        phi0: hip-flexure set point (thigh minus pelvis angle), () [rad].
        b_knee: knee viscous damping, () [N m s/rad].
        tau_max_rotator: symmetric rotator torque limit (inf = off), () [N m].
        tau_max_flexure: symmetric flexure torque limit (inf = off), () [N m].
        shank_angle0_deg: initial shank angle from the downward vertical, () [deg].
        cg_offset: horizontal distance of the robot CG ahead of O at release, () [m].
        arm_height: foot height that arms the touchdown event, () [m].
        gravity: gravitational acceleration along -y, () [m/s^2].
        cost_weights: weights ``w1..w4`` of the Table 1 cost terms, (4,) [-].
        mu: Coulomb friction coefficient of the swing foot on the ground, used by
            ``contact="liftoff"`` only, () [-].
        min_clearance: least swing-foot clearance of a valid step
            (``margin_clearance``), () [m].
        max_end_lean_deg: largest |stance lean| at touchdown of a valid step
            (``margin_upright``), () [deg].
    """

    length: jax.Array
    cg: jax.Array
    mass: jax.Array
    inertia: jax.Array
    inertia_given: jax.Array
    inertia_scale: jax.Array
    k: jax.Array
    kp: jax.Array
    kd: jax.Array
    phi0: jax.Array
    b_knee: jax.Array
    tau_max_rotator: jax.Array
    tau_max_flexure: jax.Array
    shank_angle0_deg: jax.Array
    cg_offset: jax.Array
    arm_height: jax.Array
    gravity: jax.Array
    cost_weights: jax.Array
    mu: jax.Array
    min_clearance: jax.Array
    max_end_lean_deg: jax.Array

    def replace(self, **changes: Any) -> Design:
        """Return a copy with the given fields replaced."""
        return dataclasses.replace(self, **changes)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch shape: ``()`` for one design, ``(B,)`` for a batch."""
        return tuple(np.shape(self.length)[:-1])

    def link_inertias(self) -> jax.Array:
        """Inertias about each CG, ``I_i`` or ``s m_i l_i^2 / 12``, (..., 4) [kg m^2]."""
        rod = self.inertia_scale[..., None] * self.mass * self.length**2 / 12.0
        return jnp.where(self.inertia_given, self.inertia, rod)

    def get(self, name: str) -> Any:
        """The value of the flat parameter ``name`` (e.g. ``"l3"``), shape ``batch_shape``."""
        spec = _param(name)
        value = getattr(self, spec.field)
        return value if spec.index is None else value[..., spec.index]

    def set(self, name: str, value: Any) -> Design:
        """A copy with the flat parameter ``name`` set (broadcast over the batch)."""
        spec = _param(name)
        old = getattr(self, spec.field)
        if spec.index is None:
            new = jnp.broadcast_to(jnp.asarray(value, dtype=jnp.result_type(old)), np.shape(old))
        else:
            new = jnp.asarray(old).at[..., spec.index].set(value)
        changes = {spec.field: new}
        if spec.field == "inertia":
            changes["inertia_given"] = jnp.asarray(self.inertia_given).at[..., spec.index].set(True)
        return dataclasses.replace(self, **changes)

    def astype(self, dtype: Any) -> Design:
        """Cast every floating field to ``dtype`` (booleans stay boolean)."""
        def cast(x: Any) -> Any:
            x = jnp.asarray(x)
            return x if x.dtype == jnp.bool_ else x.astype(dtype)

        return jax.tree.map(cast, self)


class Param(NamedTuple):
    """A flat, public design-parameter name.

    Attributes:
        name: public name (CLI ``--set``, spec files, result columns).
        field: the :class:`Design` field holding it.
        index: link index (0-based) within a (4,) field, or None for a scalar field.
        unit: SI unit of the value as stored.
        low: smallest allowed value.
        high: largest allowed value.
        low_open: True if ``low`` itself is excluded.
        doc: one-line description.
    """

    name: str
    field: str
    index: int | None
    unit: str
    low: float
    high: float
    low_open: bool
    doc: str


_INF = math.inf
_LINK = ("stance triangle", "pelvis", "thigh", "shank")


def _link_params() -> list[Param]:
    out: list[Param] = []
    for i, link in enumerate(_LINK):
        n = i + 1
        out.append(Param(f"l{n}", "length", i, "m", 0.0, _INF, True, f"{link} length"))
        out.append(Param(f"c{n}", "cg", i, "m", 0.0, _INF, False,
                         f"{link} CG distance from its proximal joint, in [0, l{n}]"))
        out.append(Param(f"m{n}", "mass", i, "kg", 0.0, _INF, True, f"{link} mass"))
        out.append(Param(f"I{n}", "inertia", i, "kg m^2", 0.0, _INF, True,
                         f"{link} inertia about its CG (overrides the rod formula)"))
    return out


PARAMS: dict[str, Param] = {
    p.name: p
    for p in [
        *_link_params(),
        Param("inertia_scale", "inertia_scale", None, "-", 0.0, _INF, True,
              "scale s of the rod inertias I_i = s m_i l_i^2 / 12"),
        Param("k", "k", None, "N m/rad", -_INF, _INF, False, "self-excited rotator gain"),
        Param("kp", "kp", None, "N m/rad", 0.0, _INF, False, "flexure PD stiffness"),
        Param("kd", "kd", None, "N m s/rad", 0.0, _INF, False, "flexure PD damping"),
        Param("phi0", "phi0", None, "rad", -math.pi, math.pi, False, "flexure set point"),
        Param("b_knee", "b_knee", None, "N m s/rad", 0.0, _INF, False, "knee viscous damping"),
        Param("tau_max_rotator", "tau_max_rotator", None, "N m", 0.0, _INF, True,
              "rotator torque limit (inf = off)"),
        Param("tau_max_flexure", "tau_max_flexure", None, "N m", 0.0, _INF, True,
              "flexure torque limit (inf = off)"),
        Param("shank_angle0_deg", "shank_angle0_deg", None, "deg", -90.0, 90.0, False,
              "initial shank angle from the downward vertical (> 0: foot ahead of knee)"),
        Param("cg_offset", "cg_offset", None, "m", -_INF, _INF, False,
              "robot CG ahead of the stance pin O at release"),
        Param("arm_height", "arm_height", None, "m", 0.0, _INF, True,
              "foot height that arms touchdown"),
        Param("g", "gravity", None, "m/s^2", 0.0, _INF, True, "gravitational acceleration"),
        *[Param(f"w{n}", "cost_weights", n - 1, "-", 0.0, _INF, False,
                f"weight of cost term {n}") for n in range(1, 5)],
        Param("mu", "mu", None, "-", 0.0, _INF, False,
              "swing-foot Coulomb friction coefficient (contact=liftoff)"),
        Param("min_clearance", "min_clearance", None, "m", 0.0, _INF, False,
              "least swing-foot clearance of a valid step"),
        Param("max_end_lean_deg", "max_end_lean_deg", None, "deg", 0.0, 90.0, True,
              "largest |stance lean| at touchdown of a valid step"),
    ]
}
PARAM_NAMES: tuple[str, ...] = tuple(PARAMS)

_DEFAULTS: dict[str, Any] = {
    "length": (1.87, 0.187, 0.50, 1.3),
    "cg": (0.898, 0.0935, 0.1, 0.42),
    "mass": (2.05, 5.0, 0.75, 1.30),
    "inertia": (0.0, 0.0, 0.0, 0.0),
    "inertia_given": (False, False, False, False),
    "inertia_scale": 1.0,
    "k": 5.0,
    "kp": 200.0,
    "kd": 5.0,
    "phi0": 0.0,
    "b_knee": 0.0,
    "tau_max_rotator": _INF,
    "tau_max_flexure": _INF,
    "shank_angle0_deg": 0.0,
    "cg_offset": 0.01,
    "arm_height": 0.01,
    "gravity": 9.81,
    "cost_weights": (1.0, 1.0, 1.0, 1.0),
    "mu": 0.8,
    "min_clearance": 0.02,
    "max_end_lean_deg": 10.0,
}


def _param(name: str) -> Param:
    try:
        return PARAMS[name]
    except KeyError:
        raise ValueError(
            f"unknown design parameter {name!r}; known parameters: {', '.join(PARAM_NAMES)}"
        ) from None


def default_design(dtype: Any = None) -> Design:
    """The paper's Table 2 design with the documented defaults, as a single design."""
    dtype = dtype or jnp.result_type(float)
    fields = {
        name: jnp.asarray(value, dtype=jnp.bool_ if name == "inertia_given" else dtype)
        for name, value in _DEFAULTS.items()
    }
    return Design(**fields)


def make_design(overrides: Mapping[str, Any] | None = None, dtype: Any = None,
                **kwargs: Any) -> Design:
    """The default design with flat-name overrides, validated.

    Args:
        overrides: ``{name: value}`` with names from :data:`PARAM_NAMES`.
        dtype: floating dtype of the result (default: JAX's default float).
        **kwargs: more overrides, e.g. ``make_design(l3=0.6, c4=0.3)``.

    Raises:
        ValueError: an unknown name, or a value outside its allowed range.
    """
    values = {**(overrides or {}), **kwargs}
    design = default_design(dtype)
    for name, value in values.items():
        design = design.set(name, value)
    validate_design(design)
    return design


def stack_designs(designs: list[Design]) -> Design:
    """Stack single designs along a new leading batch axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *designs)


def design_from_columns(columns: Mapping[str, Any], n: int, base: Design | None = None,
                        dtype: Any = None) -> Design:
    """A batch of ``n`` designs from flat-name columns over a base design.

    Args:
        columns: ``{name: array (n,)}``; parameters not named keep ``base`` values.
        n: batch size B.
        base: single design to broadcast (default :func:`default_design`).
        dtype: floating dtype of the result.

    Returns:
        A Design whose fields have a leading axis of size ``n``.
    """
    base = base if base is not None else default_design(dtype)
    if dtype is not None:
        base = base.astype(dtype)
    batched = {f.name: np.broadcast_to(np.asarray(getattr(base, f.name)),
                                       (n, *np.shape(getattr(base, f.name)))).copy()
               for f in dataclasses.fields(Design)}
    for name, col in columns.items():
        spec = _param(name)
        arr = batched[spec.field]
        col = np.asarray(col)
        if spec.index is None:
            arr[...] = col
        else:
            arr[:, spec.index] = col
        if spec.field == "inertia":
            batched["inertia_given"][:, spec.index] = True
    return Design(**{k: jnp.asarray(v) for k, v in batched.items()})


def design_to_columns(design: Design) -> dict[str, np.ndarray]:
    """Flat-name columns ``{name: (B,) or ()}`` of a design (inertias resolved)."""
    inertias = np.asarray(design.link_inertias())
    cols: dict[str, np.ndarray] = {}
    for name, spec in PARAMS.items():
        if spec.field == "inertia":
            cols[name] = inertias[..., spec.index]
        else:
            cols[name] = np.asarray(design.get(name))
    return cols


def _is_concrete(design: Design) -> bool:
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(design))


def validate_design(design: Design) -> None:
    """Check every parameter against its allowed range, on the host, before compiling.

    Works for single and batched designs; the error names the parameter, the allowed
    range, the offending value and (for a batch) the first offending index. Traced
    designs (inside the user's own ``jit``/``grad``) are not checked.

    Raises:
        ValueError: a non-finite value (NaN, or inf where not allowed), a value out of its
            range, or a CG outside its link (``c_i`` not in ``[0, l_i]``).
    """
    if not _is_concrete(design):
        return
    cols = {name: np.asarray(design.get(name), dtype=float) for name in PARAMS
            if PARAMS[name].field != "inertia"}
    given = np.asarray(design.inertia_given)
    for i in range(4):
        inertia = np.asarray(design.inertia, dtype=float)[..., i]
        cols[f"I{i + 1}"] = np.where(given[..., i], inertia, 1.0)
    for name, value in cols.items():
        spec = PARAMS[name]
        allow_inf = name.startswith("tau_max")
        bad_nan = np.isnan(value) | (np.isinf(value) & (not allow_inf))
        bad_range = value <= spec.low if spec.low_open else value < spec.low
        bad_range |= value > spec.high
        bad = bad_nan | bad_range
        if np.any(bad):
            _raise_bad(name, value, bad, spec)
    for i in range(4):
        c, length = cols[f"c{i + 1}"], cols[f"l{i + 1}"]
        bad = c > length
        if np.any(bad):
            idx = _first(bad)
            where = "" if idx is None else f" (design {idx})"
            raise ValueError(
                f"c{i + 1} = {np.ravel(c)[idx or 0]:g} m lies outside its link{where}: "
                f"the CG must satisfy 0 <= c{i + 1} <= l{i + 1} = {np.ravel(length)[idx or 0]:g} m"
            )


def _first(mask: np.ndarray) -> int | None:
    return None if mask.ndim == 0 else int(np.flatnonzero(mask)[0])


def _raise_bad(name: str, value: np.ndarray, bad: np.ndarray, spec: Param) -> None:
    idx = _first(bad)
    v = float(np.ravel(value)[idx or 0])
    lo = "(" if spec.low_open else "["
    rng = f"{lo}{spec.low:g}, {spec.high:g}]"
    where = "" if idx is None else f" (design {idx})"
    if name.startswith("I"):
        what = "inertia must be positive and finite"
    else:
        what = f"allowed range {rng} {spec.unit}"
    raise ValueError(f"{name} = {v!r}{where} is invalid: {spec.doc}; {what}")
