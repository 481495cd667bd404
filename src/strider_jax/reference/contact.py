"""Unilateral Coulomb contact of the swing foot for the reference (``contact="liftoff"``).

Derived here from its own sympy kinematics, in the RELATIVE coordinates ``q`` of
:mod:`.equations` (``theta_i = q_1 + ... + q_i``, ``u = dq/dt``). The foot ``F(q)`` has the
Jacobian ``J = dF/dq`` (2, 4) and the velocity-product term ``(dJ/dt) u = d(J u)/dq u``; the
ground force ``lambda = (lambda_t, lambda_n)`` (N, along +x and +y) enters as ``J^T lambda``:

    M(q) u' + h(q, u) + G(q) = Q + J^T lambda.

Each phase is one linear (KKT) solve for accelerations and multipliers together:

    stick:  [[M, -J^T], [J, 0]] (u', lambda) = (Q - h - G, a* - Jdot u),
    slide:  [[M, -(J_n - mu s J_t)^T], [J_n, 0]] (u', lambda_n) = (Q - h - G, a*_n - Jdot_n u),
            lambda_t = -mu s lambda_n   (s = +1 sliding forward, -1 backward),
    free:   M u' = Q - h - G,

with Baumgarte drift control ``a* = -2 w dF/dt - w^2 (F - F_anchor)`` (w = :data:`BAUMGARTE`,
1/s; only the normal row while sliding). A foot that cannot stick lifts where the free foot's
normal acceleration reaches the target (``normal_residual <= 0``), else it slides; such a
slide exists when ``J_n M^-1 (J_n - mu s J_t)^T > 0``; otherwise (Painleve) it has no
solution, and as it goes to zero the normal force grows without bound: below
:data:`JAM_FRACTION` of ``J_n M^-1 J_n^T`` the foot jams.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp

__all__ = [
    "BAUMGARTE",
    "JAM_FRACTION",
    "PHASES",
    "ContactSolution",
    "decide_phase",
    "foot_kinematics_functions",
    "release_phase",
    "slide_sign",
    "solve_contact",
]

BAUMGARTE = 20.0
"""Natural frequency of the reference's critically damped constraint stabilisation, 1/s."""

JAM_FRACTION = 1e-3
"""A slide jams once its denominator ``J_n M^-1 (J_n - mu s J_t)^T`` falls to this fraction of
``J_n M^-1 J_n^T``: on the way to Painleve's singularity its normal force ``~ 1 / denominator``
is then a thousand times the force the same contact would carry without friction."""

PHASES = ("free", "stick", "slide_forward", "slide_backward")
"""Contact phases of the swing foot."""


@lru_cache(maxsize=1)
def foot_kinematics_functions() -> Callable:
    """Lambdified ``(q1..q4, u1..u4, l1..l4) -> (F (2, 1), J (2, 4), Jdot_u (2, 1))``."""
    q = sp.symbols("q1:5")
    u = sp.symbols("u1:5")
    lengths = sp.symbols("l1:5", positive=True)
    theta = [sum(q[: i + 1]) for i in range(4)]
    foot = sp.Matrix([
        sum(lengths[i] * sp.sin(theta[i]) for i in range(4)),
        -sum(lengths[i] * sp.cos(theta[i]) for i in range(4)),
    ])
    qvec, uvec = sp.Matrix(q), sp.Matrix(u)
    jac = foot.jacobian(qvec)
    jdot_u = (jac * uvec).jacobian(qvec) * uvec
    return sp.lambdify((*q, *u, *lengths), (foot, jac, jdot_u), modules="numpy", cse=True)


@dataclass(frozen=True)
class ContactSolution:
    """Accelerations and ground force in one contact phase.

    Attributes:
        acc: relative accelerations ``u'`` (4,), rad/s^2.
        force: ``(lambda_t, lambda_n)`` in that phase (2,), N.
        stick_force: the force that would hold the foot at rest (2,), N.
        foot_velocity: ``dF/dt`` (2,), m/s.
        slide_denominator: ``J_n M^-1 (J_n - mu s J_t)^T`` of that phase's slide, 1/kg
            (``inf`` outside a slide); <= 0 means the slide has no solution.
        jam_margin: ``slide_denominator - JAM_FRACTION J_n M^-1 J_n^T`` (``inf`` outside a
            slide); <= 0: the slide jams.
        normal_residual: ``a*_n - (J_n M^-1 (Q - h - G) + (Jdot u)_n)``, m/s^2: the normal
            acceleration the contact must add to the free foot's (<= 0: lifting is
            consistent).
    """

    acc: np.ndarray
    force: np.ndarray
    stick_force: np.ndarray
    foot_velocity: np.ndarray
    slide_denominator: float
    normal_residual: float
    jam_margin: float


def slide_sign(phase: str) -> float:
    """``s = +1`` for ``"slide_forward"``, ``-1`` for ``"slide_backward"``."""
    return 1.0 if phase == "slide_forward" else -1.0


def solve_contact(
    mass: np.ndarray,
    rhs: np.ndarray,
    jac: np.ndarray,
    jdot_u: np.ndarray,
    foot: np.ndarray,
    u: np.ndarray,
    phase: str,
    anchor: float,
    mu: float,
) -> ContactSolution:
    """Solve the constrained dynamics of one phase (see the module docstring).

    Args:
        mass: ``M`` (4, 4), relative coordinates.
        rhs: ``Q - h - G`` (4,), N m.
        jac: foot Jacobian ``J`` (2, 4), m.
        jdot_u: ``(dJ/dt) u`` (2,), m/s^2.
        foot: foot position (2,), m.
        u: relative rates (4,), rad/s.
        phase: one of :data:`PHASES`.
        anchor: x of the sticking point, m.
        mu: friction coefficient.

    Returns:
        The :class:`ContactSolution`.
    """
    vel = jac @ u
    target = -2.0 * BAUMGARTE * vel - BAUMGARTE**2 * (foot - np.array([anchor, 0.0]))
    kkt = np.zeros((6, 6))
    kkt[:4, :4] = mass
    kkt[:4, 4:] = -jac.T
    kkt[4:, :4] = jac
    sol = np.linalg.solve(kkt, np.concatenate([rhs, target - jdot_u]))
    stick_force = sol[4:]
    free_acc = np.linalg.solve(mass, rhs)
    residual = float(target[1] - (jac[1] @ free_acc + jdot_u[1]))
    den = margin = math.inf
    if phase == "stick":
        acc, force = sol[:4], stick_force
    elif phase in ("slide_forward", "slide_backward"):
        s = slide_sign(phase)
        direction = jac[1] - mu * s * jac[0]
        den = float(jac[1] @ np.linalg.solve(mass, direction))
        margin = den - JAM_FRACTION * float(jac[1] @ np.linalg.solve(mass, jac[1]))
        kkt5 = np.zeros((5, 5))
        kkt5[:4, :4] = mass
        kkt5[:4, 4] = -direction
        kkt5[4, :4] = jac[1]
        sol5 = np.linalg.solve(kkt5, np.concatenate([rhs, [target[1] - jdot_u[1]]]))
        acc, force = sol5[:4], np.array([-mu * s * sol5[4], sol5[4]])
    else:
        acc, force = free_acc, np.zeros(2)
    return ContactSolution(acc, force, stick_force, vel, den, residual, margin)


def release_phase(sol: ContactSolution, slide: str) -> str:
    """Phase of a foot that cannot stick: ``"free"`` where lifting is consistent (the free
    foot's normal acceleration is not below the target, ``normal_residual <= 0``), else
    ``slide`` (``"slide_forward"`` or ``"slide_backward"``: the way the face of the friction
    cone it left points)."""
    return "free" if sol.normal_residual <= 0.0 else slide


def decide_phase(sol: ContactSolution, mu: float) -> str:
    """Phase of a foot at rest on the ground, from a :class:`ContactSolution` there.

    ``"stick"`` if the force that would hold it is compressive and inside the friction cone
    (``lambda_n > 0``, ``|lambda_t| <= mu lambda_n``), else :func:`release_phase` with the
    slide against the friction that sticking would need (``s = -sign lambda_t``).
    """
    lam_t, lam_n = float(sol.stick_force[0]), float(sol.stick_force[1])
    if lam_n > 0.0 and abs(lam_t) <= mu * lam_n:
        return "stick"
    return release_phase(sol, "slide_backward" if lam_t > 0.0 else "slide_forward")
