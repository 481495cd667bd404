"""The design: every traced physical and controller parameter of one STriDER step.

A :class:`Design` is a frozen dataclass registered as a pytree whose leaves are all arrays,
so it can be stacked along a leading batch axis, swept with ``vmap`` and differentiated.
Each parameter also has a flat public name (``l3``, ``c4``, ``k``, ...) used by the CLI,
spec files, result tables and sensitivity reports: :data:`~strider_jax.core.params.PARAMS`
maps the names to fields, ranges and defaults (the paper's Table 2; see ``docs/model.md``
for the assumptions behind them), and holds every rule on them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.params import (
    PARAM_NAMES,
    PARAMS,
    Param,
    cg_outside,
    check_values,
    param,
    rod_inertia,
)

__all__ = [
    "Design",
    "breaks_a_rule",
    "Param",
    "PARAMS",
    "PARAM_NAMES",
    "default_design",
    "make_design",
    "stack_designs",
    "design_from_columns",
    "design_from_rows",
    "design_to_columns",
    "check_design_shapes",
    "is_traced",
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
        min_clearance: smallest swing-foot clearance of a valid step, () [m]; not used
            by the dynamics.
        max_end_lean_deg: largest |end lean| of a valid step, () [deg]; not used by the
            dynamics.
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
        rod = rod_inertia(self.mass, self.length, self.inertia_scale[..., None])
        return jnp.where(self.inertia_given, self.inertia, rod)

    def get(self, name: str) -> Any:
        """The value of the flat parameter ``name`` (e.g. ``"l3"``), shape ``batch_shape``."""
        spec = param(name)
        value = getattr(self, spec.field)
        return value if spec.index is None else value[..., spec.index]

    def set(self, name: str, value: Any) -> Design:
        """A copy with the flat parameter ``name`` set (broadcast over the batch)."""
        spec = param(name)
        old = getattr(self, spec.field)
        if spec.index is None:
            new = jnp.broadcast_to(jnp.asarray(value, dtype=jnp.result_type(old)), np.shape(old))
        else:
            new = jnp.asarray(old).at[..., spec.index].set(
                jnp.asarray(value, dtype=jnp.result_type(old)))
        changes = {spec.field: new}
        if spec.field == "inertia":
            changes["inertia_given"] = jnp.asarray(self.inertia_given).at[..., spec.index].set(True)
        return dataclasses.replace(self, **changes)

    def astype(self, dtype: Any, host: bool = False) -> Design:
        """Cast every floating field to ``dtype`` (booleans stay boolean).

        With ``host=True`` the leaves are NumPy arrays (no device work).
        """
        xp = np if host else jnp

        def cast(x: Any) -> Any:
            x = xp.asarray(x)
            return x if x.dtype == np.bool_ else x.astype(dtype)

        return jax.tree.map(cast, self)


def _field_defaults() -> dict[str, Any]:
    """Design field -> default value, from the parameter table (link fields as 4-tuples)."""
    out: dict[str, Any] = {}
    for p in PARAMS.values():
        if p.index is None:
            out[p.field] = p.default
        else:
            out.setdefault(p.field, [None] * 4)[p.index] = p.default
    out["inertia_given"] = tuple(d is not None for d in out["inertia"])
    out["inertia"] = tuple(0.0 if d is None else d for d in out["inertia"])
    fields = {f.name for f in dataclasses.fields(Design)}
    if set(out) != fields:
        raise RuntimeError(f"Design fields {sorted(fields)} do not match the parameter table "
                           f"{sorted(out)}: add the field to both")
    return out


_DEFAULTS = _field_defaults()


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
    """Stack single designs along a new leading batch axis.

    Raises:
        ValueError: no designs (a batch of none has no field shapes to stack).
    """
    if not designs:
        raise ValueError("stack_designs needs at least one design")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *designs)


def design_from_columns(columns: Mapping[str, Any], n: int, base: Design | None = None,
                        dtype: Any = None) -> Design:
    """A batch of ``n`` designs from flat-name columns over a base design.

    Args:
        columns: ``{name: array (n,) or a scalar}``; parameters not named keep ``base``
            values.
        n: batch size B.
        base: single design to broadcast (default :func:`default_design`).
        dtype: floating dtype of the result.

    Returns:
        A Design whose fields have a leading axis of size ``n``.

    Raises:
        ValueError: an unknown name, or a column of another shape than ``(n,)`` or ``()``
            (a one-value column would be copied to every design).
    """
    base = base if base is not None else default_design(dtype)
    if dtype is not None:
        base = base.astype(dtype)
    batched = {f.name: np.broadcast_to(np.asarray(getattr(base, f.name)),
                                       (n, *np.shape(getattr(base, f.name)))).copy()
               for f in dataclasses.fields(Design)}
    for name, col in columns.items():
        spec = param(name)
        arr = batched[spec.field]
        col = np.asarray(col)
        if col.shape not in ((n,), ()):
            raise ValueError(f"column {name} has shape {col.shape}; expected ({n},), one "
                             "value for every design (or a scalar for all)")
        if spec.index is None:
            arr[...] = col
        else:
            arr[:, spec.index] = col
        if spec.field == "inertia":
            batched["inertia_given"][:, spec.index] = True
    return Design(**{k: jnp.asarray(v) for k, v in batched.items()})


def design_from_rows(columns: Mapping[str, Any], base: Design | None = None,
                     dtype: Any = None) -> Design:
    """A batch of designs from the flat-name columns of a results table.

    The inverse of :func:`design_to_columns`: a table stores every inertia resolved, so an
    ``I_i`` column is taken as a given inertia only where it differs from the rod formula
    ``inertia_scale m_i l_i^2 / 12`` of its row by more than 1e-6 relative (fp32 rounding),
    so that ``inertia_scale`` stays meaningful and a perturbed copy's rod inertia follows
    its own length and mass.

    Args:
        columns: ``{name: (N,)}``, e.g. a DataFrame; names that are not parameters are
            ignored, parameters not named keep ``base`` values.
        base: single design for the parameters not named (default :func:`default_design`).
        dtype: floating dtype of the result.
    """
    named = [n for n in PARAM_NAMES if n in columns]
    lengths = {name: np.shape(columns[name]) for name in named}
    n = len(np.asarray(columns[named[0]])) if named else 0
    if any(shape != (n,) for shape in lengths.values()):
        raise ValueError(f"columns of unequal shapes {lengths}; a table needs one value a "
                         "row in every column")
    cols = {name: np.asarray(columns[name], float) for name in named
            if PARAMS[name].field != "inertia"}
    design = design_from_columns(cols, n, base=base, dtype=dtype)
    inertia = np.array(design.inertia, dtype=float)
    given = np.array(design.inertia_given, dtype=bool)
    rod = rod_inertia(np.asarray(design.mass), np.asarray(design.length),
                      np.asarray(design.inertia_scale)[:, None])
    for i in range(4):
        name = f"I{i + 1}"
        if name in columns:
            value = np.asarray(columns[name], float)
            # relative 1e-6: an fp32 table rounds the resolved inertia and the lengths and
            # masses apart (and a caller may have cast its columns to float64 since)
            differs = ~given[:, i] & ~np.isclose(value, rod[:, i], rtol=1e-6, atol=0.0)
            inertia[:, i] = np.where(differs | given[:, i], value, inertia[:, i])
            given[:, i] |= differs
    return design.replace(inertia=jnp.asarray(inertia, design.length.dtype),
                          inertia_given=jnp.asarray(given))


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


def is_traced(design: Design) -> bool:
    """Whether any field is a JAX tracer (the design is inside a ``jit``, ``vmap`` or
    ``grad``), so host-side code cannot read its values."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(design))


def check_design_shapes(design: Design) -> None:
    """Check that every field has the design's batch shape in front of its own
    (``length`` ``(*batch_shape, 4)``, ``k`` ``batch_shape``, ...). Shapes are static, so
    this also holds for traced designs.

    Raises:
        ValueError: a field of another shape, named with its shape and the one expected
            (a field with fewer rows than ``length`` would otherwise be broadcast, or its
            missing rows read as its last one where rows are gathered).
    """
    batch = design.batch_shape
    for name, default in _DEFAULTS.items():
        shape, wanted = np.shape(getattr(design, name)), (*batch, *np.shape(default))
        if shape != wanted:
            raise ValueError(f"design field {name} has shape {shape}; expected {wanted} "
                             f"(the batch shape {batch} of length, then "
                             f"{np.shape(default)}): one value for every design")


def breaks_a_rule(design: Design) -> jax.Array:
    """Whether a design breaks a rule of :func:`validate_design` (a value out of its range,
    NaN, inf where not allowed, a given inertia that is not positive, a CG off its link),
    as a traced bool of shape ``batch_shape``: the same rules
    (:meth:`strider_jax.core.params.Param.invalid`, :func:`~strider_jax.core.params.cg_outside`),
    for a design that reaches an engine unvalidated (inside the user's own ``jit``)."""
    shape = design.batch_shape
    inertia = jnp.where(design.inertia_given, design.inertia, 1.0)
    bad = [jnp.broadcast_to(spec.invalid(inertia[..., spec.index] if spec.field == "inertia"
                                         else design.get(name), jnp), shape)
           for name, spec in PARAMS.items()]
    bad.append(jnp.any(cg_outside(design.cg, design.length, jnp), axis=-1))
    return jnp.any(jnp.stack(bad), axis=0)


def validate_design(design: Design) -> None:
    """Check every parameter against its allowed range, on the host, before compiling.

    Works for single and batched designs; the error names the parameter, the allowed
    range, the offending value and (for a batch) the first offending index. Traced
    designs (inside the user's own ``jit``/``grad``) are not checked. The rules are
    :func:`strider_jax.core.params.check_values`'s.

    Raises:
        ValueError: a field whose shape is not the batch's (:func:`check_design_shapes`),
            a non-finite value (NaN, or inf where not allowed), a value out of its range, or
            a CG outside its link (``c_i`` not in ``[0, l_i]``).
    """
    check_design_shapes(design)
    if is_traced(design):
        return
    cols = {name: np.asarray(design.get(name), dtype=float) for name in PARAMS
            if PARAMS[name].field != "inertia"}
    given = np.asarray(design.inertia_given)
    inertia = np.asarray(design.inertia, dtype=float)
    for i in range(4):
        cols[f"I{i + 1}"] = np.where(given[..., i], inertia[..., i], 1.0)
    check_values(cols)
