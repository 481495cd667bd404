"""Independent sympy derivation of the planar four-link STriDER model.

Geometry (x forward, y up, gravity ``-g`` along y). Link ``i`` has the absolute angle
``theta_i`` measured counter-clockwise from the downward vertical, so its unit axis is

    e(theta) = (sin theta, -cos theta).

Chain: ``O -> H`` (stance triangle, ``theta_1`` near pi), ``H -> P`` (pelvis), ``P -> K``
(thigh), ``K -> F`` (shank, ``theta_4`` is the shank angle ``theta_sh``). Joint positions are
``H = l1 e1``, ``P = H + l2 e2``, ``K = P + l3 e3``, ``F = K + l4 e4``; the CG of link ``i`` lies
at ``c_i`` along ``e_i`` from its proximal joint.

Generalized coordinates of the derivation are RELATIVE joint angles

    q1 = theta_1,  q_i = theta_i - theta_{i-1}  (i = 2, 3, 4),

so that a joint torque ``tau_i`` acting ``+tau_i`` on link ``i`` and ``-tau_i`` on link ``i-1``
does the virtual work ``tau_i dq_i``, i.e. the generalized force is ``Q = (0, tau_r, tau_f,
tau_k)``. The Euler-Lagrange equations of ``L = T - V`` are written as

    M(q) q'' + h(q, q') + G(q) = Q,

with ``M = d^2 T / dq'^2``, ``h = (d/dq (dL/dq')) q' - dT/dq`` and ``G = dV/dq``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from functools import lru_cache
from types import MappingProxyType
from typing import Any

import numpy as np
import sympy as sp
from sympy.simplify.fu import TR10i

__all__ = [
    "DEFAULT_PARAMS",
    "PHYSICAL_PARAM_NAMES",
    "DynamicsFunctions",
    "absolute_to_relative",
    "dynamics_functions",
    "energy",
    "foot_position",
    "foot_velocity",
    "hip_position",
    "physical_vector",
    "relative_to_absolute",
    "resolve_params",
    "robot_cg",
    "spring_energy",
]

DEFAULT_PARAMS: Mapping[str, float | str | None] = MappingProxyType(
    {
        "l1": 1.87,
        "l2": 0.187,
        "l3": 0.50,
        "l4": 1.3,
        "c1": 0.898,
        "c2": 0.0935,
        "c3": 0.1,
        "c4": 0.42,
        "m1": 2.05,
        "m2": 5.0,
        "m3": 0.75,
        "m4": 1.30,
        "I1": None,
        "I2": None,
        "I3": None,
        "I4": None,
        "inertia_scale": 1.0,
        "k": 5.0,
        "kp": 200.0,
        "kd": 5.0,
        "phi0": 0.0,
        "b_knee": 0.0,
        "tau_max_rotator": math.inf,
        "tau_max_flexure": math.inf,
        "shank_angle0_deg": 0.0,
        "cg_offset": 0.01,
        "arm_height": 0.01,
        "g": 9.81,
        "t_max": 2.5,
        "w1": 1.0,
        "w2": 1.0,
        "w3": 1.0,
        "w4": 1.0,
        "mu": 0.8,
        "min_clearance": 0.02,
        "max_end_lean_deg": 10.0,
        "contact": "lenient",
    }
)
"""Default design (Table 2 of the paper) and simulation settings, SI units."""

PHYSICAL_PARAM_NAMES: tuple[str, ...] = (
    "l1", "l2", "l3", "l4",
    "c1", "c2", "c3", "c4",
    "m1", "m2", "m3", "m4",
    "I1", "I2", "I3", "I4",
    "g",
)  # fmt: skip
"""Order of the parameter vector consumed by the lambdified dynamics."""

_CONTACT_MODES = ("lenient", "strict", "liftoff")


def _as_real(name: str, value: Any) -> float:
    """Convert ``value`` to float, rejecting bools, strings and non-numbers."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return float(value)


def _check(name: str, value: float, ok: bool, allowed: str) -> None:
    """Raise a ValueError naming the field and its allowed range unless ``ok``."""
    if not ok:
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


def resolve_params(params: Mapping[str, float | str | None] | None = None) -> dict[str, Any]:
    """Validate a parameter mapping and fill defaults.

    Missing keys take :data:`DEFAULT_PARAMS`; ``I_i = None`` becomes the slender-rod value
    ``inertia_scale * m_i * l_i**2 / 12`` (kg m^2). An explicit ``I_i`` is used unscaled.

    Args:
        params: Mapping of parameter name to value, or None for all defaults.

    Returns:
        Dict with every key of :data:`DEFAULT_PARAMS`; numeric fields as float, ``I1..I4``
        resolved to floats and ``contact`` a string.

    Raises:
        ValueError: Unknown key, or a value outside its allowed range (message names the field).
    """
    given = dict(params or {})
    unknown = sorted(set(given) - set(DEFAULT_PARAMS))
    if unknown:
        raise ValueError(f"unknown parameter(s): {', '.join(unknown)}")
    raw = {**DEFAULT_PARAMS, **given}
    out: dict[str, Any] = {}

    contact = raw["contact"]
    _check("contact", contact, contact in _CONTACT_MODES, "one of 'lenient', 'strict', 'liftoff'")
    out["contact"] = contact

    for key, value in raw.items():
        if key == "contact" or (key in ("I1", "I2", "I3", "I4") and value is None):
            continue
        v = _as_real(key, value)
        if key.startswith("tau_max"):
            _check(key, v, v > 0 and not math.isnan(v), "a number > 0 (inf = no limit)")
        else:
            _check(key, v, math.isfinite(v), "a finite number")
        out[key] = v

    for i in range(1, 5):
        li, ci, mi = f"l{i}", f"c{i}", f"m{i}"
        _check(li, out[li], out[li] > 0, "a finite number > 0 (m)")
        _check(mi, out[mi], out[mi] > 0, "a finite number > 0 (kg)")
        _check(ci, out[ci], 0 <= out[ci] <= out[li], f"in [0, {li}] = [0, {out[li]}] (m)")
    _check("inertia_scale", out["inertia_scale"], out["inertia_scale"] > 0, "a finite number > 0")
    for i in range(1, 5):
        key = f"I{i}"
        if raw[key] is None:
            out[key] = out["inertia_scale"] * out[f"m{i}"] * out[f"l{i}"] ** 2 / 12.0
        else:
            _check(key, out[key], out[key] > 0, "None or a finite number > 0 (kg m^2)")
    for key in ("kp", "kd", "b_knee"):
        _check(key, out[key], out[key] >= 0, "a finite number >= 0")
    _check("phi0", out["phi0"], abs(out["phi0"]) <= math.pi, "a finite number in [-pi, pi]")
    _check("arm_height", out["arm_height"], out["arm_height"] > 0, "a finite number > 0 (m)")
    _check("g", out["g"], out["g"] > 0, "a finite number > 0 (m/s^2)")
    _check("t_max", out["t_max"], out["t_max"] > 0, "a finite number > 0 (s)")
    _check(
        "shank_angle0_deg",
        out["shank_angle0_deg"],
        abs(out["shank_angle0_deg"]) <= 90,
        "a finite number in [-90, 90] (deg)",
    )
    for key in ("w1", "w2", "w3", "w4", "mu", "min_clearance"):
        _check(key, out[key], out[key] >= 0, "a finite number >= 0")
    _check("max_end_lean_deg", out["max_end_lean_deg"], 0 < out["max_end_lean_deg"] <= 90,
           "a finite number in (0, 90] (deg)")
    return out


def physical_vector(p: Mapping[str, Any]) -> np.ndarray:
    """Parameter vector in :data:`PHYSICAL_PARAM_NAMES` order.

    Args:
        p: Resolved parameters (see :func:`resolve_params`).

    Returns:
        Array (17,) of floats.
    """
    return np.array([float(p[name]) for name in PHYSICAL_PARAM_NAMES])


class DynamicsFunctions:
    """Lambdified model functions of the relative coordinates ``q``, rates ``u`` and params.

    Attributes:
        dyn: ``dyn(q1..q4, u1..u4, *pvec) -> (M (4, 4), h (4,), G (4,))``.
        kinetic: ``kinetic(q1..q4, u1..u4, *pvec) -> T`` (J), broadcasts over arrays.
        potential: ``potential(q1..q4, *pvec) -> V`` (J), ``V = g sum m_i y_i``.
    """

    def __init__(self, dyn: Callable, kinetic: Callable, potential: Callable) -> None:
        """Store the lambdified callables."""
        self.dyn = dyn
        self.kinetic = kinetic
        self.potential = potential


@lru_cache(maxsize=1)
def dynamics_functions() -> DynamicsFunctions:
    """Derive ``M``, ``h``, ``G``, ``T``, ``V`` symbolically (once per process) and lambdify.

    Returns:
        The lambdified :class:`DynamicsFunctions`.
    """
    q = sp.symbols("q1:5")
    u = sp.symbols("u1:5")
    l = sp.symbols("l1:5", positive=True)
    c = sp.symbols("c1:5", nonnegative=True)
    m = sp.symbols("m1:5", positive=True)
    inertia = sp.symbols("I1:5", positive=True)
    g = sp.Symbol("g", positive=True)

    # Build T and V with independent absolute angles/rates, collapse sin^2 + cos^2 = 1 and
    # products into cos(theta_j - theta_k), then substitute the relative coordinates.
    th = sp.symbols("th1:5")
    w = sp.symbols("w1:5")
    axes = [sp.Matrix([sp.sin(a), -sp.cos(a)]) for a in th]
    pythagoras = {sp.sin(a) ** 2: 1 - sp.cos(a) ** 2 for a in th}
    kinetic_abs = sp.Integer(0)
    potential_abs = sp.Integer(0)
    joint = sp.zeros(2, 1)
    for i in range(4):
        cg = joint + c[i] * axes[i]
        v_cg = cg.jacobian(sp.Matrix(th)) * sp.Matrix(w)
        speed2 = TR10i(sp.expand(sp.expand((v_cg.T * v_cg)[0, 0]).subs(pythagoras)))
        kinetic_abs += sp.Rational(1, 2) * (m[i] * speed2 + inertia[i] * w[i] ** 2)
        potential_abs += m[i] * g * cg[1]
        joint = joint + l[i] * axes[i]
    to_relative = {th[i]: sum(q[: i + 1]) for i in range(4)}
    to_relative.update({w[i]: sum(u[: i + 1]) for i in range(4)})
    kinetic = kinetic_abs.subs(to_relative)
    potential = potential_abs.subs(to_relative)
    qvec = sp.Matrix(q)
    uvec = sp.Matrix(u)
    lagrangian = kinetic - potential

    momentum = sp.Matrix([sp.diff(lagrangian, ui) for ui in u])
    mass = momentum.jacobian(uvec)
    velocity_terms = momentum.jacobian(qvec) * uvec - sp.Matrix([sp.diff(kinetic, qi) for qi in q])
    gravity = sp.Matrix([sp.diff(potential, qi) for qi in q])

    params = (*l, *c, *m, *inertia, g)
    args = (*q, *u, *params)
    dyn = sp.lambdify(args, (mass, velocity_terms, gravity), modules="numpy", cse=True)
    kin = sp.lambdify(args, kinetic, modules="numpy", cse=True)
    pot = sp.lambdify((*q, *params), potential, modules="numpy", cse=True)
    return DynamicsFunctions(dyn, kin, pot)


def absolute_to_relative(theta: np.ndarray) -> np.ndarray:
    """Absolute link angles ``theta (..., 4)`` -> relative coordinates ``q (..., 4)``."""
    theta = np.asarray(theta, dtype=float)
    return np.diff(theta, axis=-1, prepend=np.zeros_like(theta[..., :1]))


def relative_to_absolute(q: np.ndarray) -> np.ndarray:
    """Relative coordinates ``q (..., 4)`` -> absolute link angles ``theta (..., 4)``."""
    return np.cumsum(np.asarray(q, dtype=float), axis=-1)


def _lengths(p: Mapping[str, Any]) -> np.ndarray:
    return np.array([p["l1"], p["l2"], p["l3"], p["l4"]], dtype=float)


def hip_position(p: Mapping[str, Any], theta: np.ndarray) -> np.ndarray:
    """Hip ``H = l1 (sin theta1, -cos theta1)``.

    Args:
        p: Resolved parameters.
        theta: Absolute angles (..., 4), rad.

    Returns:
        Array (..., 2), m.
    """
    th1 = np.asarray(theta)[..., 0]
    return p["l1"] * np.stack([np.sin(th1), -np.cos(th1)], axis=-1)


def foot_position(p: Mapping[str, Any], theta: np.ndarray) -> np.ndarray:
    """Swing foot ``F = sum_i l_i e(theta_i)``.

    Args:
        p: Resolved parameters.
        theta: Absolute angles (..., 4), rad.

    Returns:
        Array (..., 2) with ``(x_F, y_F)``, m.
    """
    theta = np.asarray(theta, dtype=float)
    lens = _lengths(p)
    return np.stack(
        [np.sum(lens * np.sin(theta), axis=-1), -np.sum(lens * np.cos(theta), axis=-1)], axis=-1
    )


def foot_velocity(p: Mapping[str, Any], theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Swing-foot velocity ``dF/dt = sum_i l_i omega_i (cos theta_i, sin theta_i)``.

    Args:
        p: Resolved parameters.
        theta: Absolute angles (..., 4), rad.
        omega: Absolute angular velocities (..., 4), rad/s.

    Returns:
        Array (..., 2) with ``(vx_F, vy_F)``, m/s.
    """
    theta = np.asarray(theta, dtype=float)
    lw = _lengths(p) * np.asarray(omega, dtype=float)
    return np.stack(
        [np.sum(lw * np.cos(theta), axis=-1), np.sum(lw * np.sin(theta), axis=-1)], axis=-1
    )


def robot_cg(p: Mapping[str, Any], theta: np.ndarray) -> np.ndarray:
    """Whole-robot centre of gravity ``sum_i m_i r_i / sum_i m_i``.

    Args:
        p: Resolved parameters.
        theta: Absolute angles (..., 4), rad.

    Returns:
        Array (..., 2) with ``(x_CG, y_CG)``, m.
    """
    theta = np.asarray(theta, dtype=float)
    lens = _lengths(p)
    cs = np.array([p["c1"], p["c2"], p["c3"], p["c4"]], dtype=float)
    ms = np.array([p["m1"], p["m2"], p["m3"], p["m4"]], dtype=float)
    axes = np.stack([np.sin(theta), -np.cos(theta)], axis=-1)  # (..., 4, 2)
    proximal = np.cumsum(lens[:, None] * axes, axis=-2) - lens[:, None] * axes
    cgs = proximal + cs[:, None] * axes
    return np.sum(ms[:, None] * cgs, axis=-2) / np.sum(ms)


def energy(
    params: Mapping[str, float | str | None] | None, q: np.ndarray, qd: np.ndarray
) -> float | np.ndarray:
    """Total mechanical energy ``E = T + V`` (J), ``V = g sum_i m_i y_i`` (zero at y = 0).

    Excludes the flexure spring energy (see :func:`spring_energy`).

    Args:
        params: Parameter mapping (None = defaults).
        q: Absolute link angles (4,) or (N, 4), counter-clockwise from the downward vertical, rad.
        qd: Absolute angular velocities, same shape as ``q``, rad/s.

    Returns:
        Float for (4,) input, array (N,) for (N, 4) input.
    """
    p = resolve_params(params)
    pvec = physical_vector(p)
    qr = absolute_to_relative(q)
    ur = absolute_to_relative(qd)
    fns = dynamics_functions()
    qs = [qr[..., i] for i in range(4)]
    us = [ur[..., i] for i in range(4)]
    total = fns.kinetic(*qs, *us, *pvec) + fns.potential(*qs, *pvec)
    total = np.asarray(total, dtype=float) * np.ones(qr.shape[:-1])
    return float(total) if total.ndim == 0 else total


def spring_energy(
    params: Mapping[str, float | str | None] | None, q: np.ndarray
) -> float | np.ndarray:
    """Flexure PD spring energy ``0.5 kp (phi - phi0)^2``, ``phi = theta_3 - theta_2`` (J).

    Args:
        params: Parameter mapping (None = defaults).
        q: Absolute link angles (4,) or (N, 4), rad.

    Returns:
        Float for (4,) input, array (N,) for (N, 4) input.
    """
    p = resolve_params(params)
    q = np.asarray(q, dtype=float)
    value = 0.5 * p["kp"] * (q[..., 2] - q[..., 1] - p["phi0"]) ** 2
    return float(value) if np.ndim(value) == 0 else value
