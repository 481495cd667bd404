"""The step physics as scalar code, once, for the kernel engine's two targets.

A second implementation of what :mod:`strider_jax.physics.modes` computes with JAX (as MuJoCo keeps
its C, MJX and Warp physics), written for one design at a time: floats and tuples of floats
only, no arrays, so under ``numba.njit`` (CPU) and ``numba.cuda.jit(device=True)`` (GPU)
the whole state lives in registers. Every function is ``numba.extending.register_jitable``,
so the same source compiles for whichever target calls it.

It restates, operation for operation, in the same order of evaluation (so fp64 agrees with
the XLA engine to rounding):

- :mod:`strider_jax.physics.model`: ``M_jk = A_jk cos(q_j - q_k)``, ``b = Q - h - G`` and the
  unrolled LDL^T solve (:func:`ldl4`, :func:`solve4`);
- :mod:`strider_jax.physics.control`: the saturated hip torques, the knee damper, ``Q`` and the
  actuator channels;
- :mod:`strider_jax.physics.contact`: stick / slide / free with Baumgarte drift control and the
  Painleve (jam) check;
- :mod:`strider_jax.physics.hermite`: cubic Hermite values, crossings and extrema;
- :mod:`strider_jax.physics.stepper`: RK4, the finite check, the outcome table, the running
  statistics;
- :mod:`strider_jax.physics.modes.free` and :mod:`strider_jax.physics.modes.liftoff`: one
  step of each mode, with the lift-off step's ``REFINE_MARGIN`` shrinking and its switch location.

One deliberate departure from the operation order: ``(cos q, sin q)`` at the RK4 stages and
at points within a step come from the step's start by the angle sum (:func:`trig_near`, a
series in ``q - q_0``) instead of libm, which agrees to a few ulp and saves three quarters
of the ``sincos`` calls.

Each mode's step is three functions (:func:`free_start`, :func:`free_stages`,
:func:`free_finish`; :func:`liftoff_start`, :func:`liftoff_stages`, :func:`liftoff_finish`):
the CPU's SIMD lanes (:mod:`~strider_jax.engines.kernel.lanes`) run the start and the
finish per lane and restate only the stages, vectorised. A step that is not taken (not
finite) keeps the state's foot height and rate.

A physics change lands in the JAX modes, here and in the reference (``docs/architecture.md``).

Typing: every float literal is written ``T(value)`` with ``T`` the precision's NumPy scalar
type (``numpy.float32`` or ``numpy.float64``, passed down from the kernel), because numba
types a bare literal as float64 and would promote fp32 arithmetic. Comparisons and
``max``/``min`` propagate NaN as ``jnp.maximum`` does.

Layouts (:mod:`strider_jax.engines.kernel.layout` packs and unpacks them):

- design ``p`` (tuple of :data:`N_PARAMS` floats): ``l_1..l_4`` [m], ``A`` (4 x 4, row-major)
  [kg m^2], ``B`` (4,) [kg m], ``g`` [m/s^2], ``k``, ``K_p``, ``K_d``, ``phi_0``, ``b_knee``,
  ``tau_max_rotator``, ``tau_max_flexure``, ``arm_height``, ``mu``;
- state (:data:`N_STATE` floats a design, integers and booleans as exact floats): ``y`` (10,),
  ``f`` (10,), ``t``, ``step``, foot height and rate, ``armed``, ``failure``,
  ``lowest_unarmed``, ``clearance``, ``clearance_time``, ``peaks`` (6,), and the lift-off
  contact: ``phase``, ``anchor``, ``signals`` (3,), ``a_x``, ``liftoff_time``,
  ``slide_distance``, ``slide_margin``. The free modes carry ``y[8:10] = f[8:10] = 0``.
- settings ``c`` (tuple): ``dt``, ``t_max``, ``t_last = t_max - 1e-3 dt``,
  ``penetration_tol``, ``-2 omega``, ``omega^2``, ``max_speed`` (floats of the precision),
  then ``n_steps``, ``mode`` (0 lenient, 1 strict, 2 liftoff), ``zoh`` (0/1) as integers.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from strider_jax.engines.kernel.constants import MODE_STRICT

__all__ = ["read_design", "run_free", "run_liftoff"]

# failure codes (strider_jax.core.failure.Failure) and contact phases
# (strider_jax.physics.contact.Phase), restated as plain ints for the kernel;
# tests/test_kernel.py checks them against the enums
RUNNING = -1
OK, INFEASIBLE_START, IMMEDIATE_CONTACT, NO_TOUCHDOWN = 0, 1, 2, 3
FELL, LANDED_BEHIND, DIVERGED, NO_LIFTOFF = 4, 5, 6, 7
FREE, STICK, SLIDE_FORWARD, SLIDE_BACKWARD = 0, 1, 2, 3

# strider_jax.physics.modes.liftoff.REFINE_MARGIN, MIN_STEP_FRACTION and
# strider_jax.physics.contact.JAM_FRACTION, checked against those constants by tests/test_kernel.py
REFINE_MARGIN = 0.05
MIN_STEP_FRACTION = 1.0 / 64.0
JAM_FRACTION = 1e-3
NEWTON_STEPS = 4


# ---------------------------------------------------------------- NaN-propagating helpers
@register_jitable
def fmax(a, b):
    """``jnp.maximum``: NaN if either is NaN."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


@register_jitable
def fmin(a, b):
    """``jnp.minimum``: NaN if either is NaN."""
    if a != a or b != b:
        return a + b
    return a if a <= b else b


@register_jitable
def clip(x, lo, hi):
    """``jnp.clip``: ``min(max(x, lo), hi)``."""
    return fmin(fmax(x, lo), hi)


# ---------------------------------------------------------------- hermite
@register_jitable
def hermite_coefficients(p0, dp0, p1, dp1, h, T):
    """``(c0, c1, c2, c3)`` of the cubic Hermite in the step fraction ``s``."""
    m0 = h * dp0
    m1 = h * dp1
    return (p0, m0, T(3.0) * (p1 - p0) - T(2.0) * m0 - m1,
            T(2.0) * (p0 - p1) + m0 + m1)


@register_jitable
def hermite_value(c, s):
    """``p(s) = c0 + s (c1 + s (c2 + s c3))``."""
    return c[0] + s * (c[1] + s * (c[2] + s * c[3]))


@register_jitable
def _slope(c, s, T):
    return c[1] + s * (T(2.0) * c[2] + s * T(3.0) * c[3])


@register_jitable
def _curvature(c, s, T):
    return T(2.0) * c[2] + T(6.0) * c[3] * s


@register_jitable
def _safe_ratio(num, den, T):
    """``num / den`` where ``|den| > 0``, else 0 (the caller has checked ``active``)."""
    if abs(den) > T(0.0):
        return num / den
    return T(0.0)


@register_jitable
def crossing_fraction(p0, dp0, p1, dp1, h, active, T):
    """Step fraction where the Hermite cubic crosses zero; 1 where not ``active``."""
    if not active:
        return T(1.0)
    c = hermite_coefficients(p0, dp0, p1, dp1, h, T)
    s = clip(_safe_ratio(p0, p0 - p1, T), T(0.0), T(1.0))
    for _ in range(NEWTON_STEPS):
        s = clip(s - _safe_ratio(hermite_value(c, s), _slope(c, s, T), T), T(0.0), T(1.0))
    return s


@register_jitable
def extremum_fraction(p0, dp0, p1, dp1, h, active, T):
    """Step fraction of the Hermite cubic's extremum; 1 where not ``active``."""
    if not active:
        return T(1.0)
    c = hermite_coefficients(p0, dp0, p1, dp1, h, T)
    s = clip(_safe_ratio(dp0, dp0 - dp1, T), T(0.0), T(1.0))
    for _ in range(NEWTON_STEPS):
        s = clip(s - _safe_ratio(_slope(c, s, T), _curvature(c, s, T), T), T(0.0), T(1.0))
    return s


@register_jitable
def interpolate10(y0, f0, y1, f1, s, h, T):
    """The state (10,) at fraction ``s`` of a step, component by component."""
    return (
        hermite_value(hermite_coefficients(y0[0], f0[0], y1[0], f1[0], h, T), s),
        hermite_value(hermite_coefficients(y0[1], f0[1], y1[1], f1[1], h, T), s),
        hermite_value(hermite_coefficients(y0[2], f0[2], y1[2], f1[2], h, T), s),
        hermite_value(hermite_coefficients(y0[3], f0[3], y1[3], f1[3], h, T), s),
        hermite_value(hermite_coefficients(y0[4], f0[4], y1[4], f1[4], h, T), s),
        hermite_value(hermite_coefficients(y0[5], f0[5], y1[5], f1[5], h, T), s),
        hermite_value(hermite_coefficients(y0[6], f0[6], y1[6], f1[6], h, T), s),
        hermite_value(hermite_coefficients(y0[7], f0[7], y1[7], f1[7], h, T), s),
        hermite_value(hermite_coefficients(y0[8], f0[8], y1[8], f1[8], h, T), s),
        hermite_value(hermite_coefficients(y0[9], f0[9], y1[9], f1[9], h, T), s),
    )


# ---------------------------------------------------------------- tuple arithmetic
@register_jitable
def axpy10(y, a, f):
    """``y + a f`` for 10-tuples."""
    return (y[0] + a * f[0], y[1] + a * f[1], y[2] + a * f[2], y[3] + a * f[3],
            y[4] + a * f[4], y[5] + a * f[5], y[6] + a * f[6], y[7] + a * f[7],
            y[8] + a * f[8], y[9] + a * f[9])


@register_jitable
def rk4_combine(y0, f0, k2, k3, k4, h, T):
    """``y0 + (h / 6) (f0 + 2 k2 + 2 k3 + k4)`` (:func:`strider_jax.physics.stepper.rk4`)."""
    a = h / T(6.0)
    two = T(2.0)
    return (
        y0[0] + a * (f0[0] + two * k2[0] + two * k3[0] + k4[0]),
        y0[1] + a * (f0[1] + two * k2[1] + two * k3[1] + k4[1]),
        y0[2] + a * (f0[2] + two * k2[2] + two * k3[2] + k4[2]),
        y0[3] + a * (f0[3] + two * k2[3] + two * k3[3] + k4[3]),
        y0[4] + a * (f0[4] + two * k2[4] + two * k3[4] + k4[4]),
        y0[5] + a * (f0[5] + two * k2[5] + two * k3[5] + k4[5]),
        y0[6] + a * (f0[6] + two * k2[6] + two * k3[6] + k4[6]),
        y0[7] + a * (f0[7] + two * k2[7] + two * k3[7] + k4[7]),
        y0[8] + a * (f0[8] + two * k2[8] + two * k3[8] + k4[8]),
        y0[9] + a * (f0[9] + two * k2[9] + two * k3[9] + k4[9]),
    )


@register_jitable
def is_finite(y, f, max_speed):
    """:func:`~strider_jax.physics.stepper.is_finite`: ``y``, ``f`` finite, ``|qd| <= v_max``."""
    ok = (math.isfinite(y[0]) and math.isfinite(y[1]) and math.isfinite(y[2])
          and math.isfinite(y[3]) and math.isfinite(y[4]) and math.isfinite(y[5])
          and math.isfinite(y[6]) and math.isfinite(y[7]) and math.isfinite(y[8])
          and math.isfinite(y[9]) and math.isfinite(f[0]) and math.isfinite(f[1])
          and math.isfinite(f[2]) and math.isfinite(f[3]) and math.isfinite(f[4])
          and math.isfinite(f[5]) and math.isfinite(f[6]) and math.isfinite(f[7])
          and math.isfinite(f[8]) and math.isfinite(f[9]))
    return ok and (abs(y[4]) <= max_speed and abs(y[5]) <= max_speed and abs(y[6]) <= max_speed
            and abs(y[7]) <= max_speed)


# ---------------------------------------------------------------- control
@register_jitable
def hip_torques(p, y):
    """Unsaturated rotator and flexure torques [N m]
    (:func:`strider_jax.physics.control.hip_torques`)."""
    rotator = -p[25] * y[3]
    flexure = -p[26] * (y[2] - y[1] - p[28]) - p[27] * (y[6] - y[5])
    return rotator, flexure


@register_jitable
def generalized_forces(p, y):
    """``Q = (-tau_r, tau_r - tau_f, tau_f - tau_k, tau_k)`` [N m] of the saturated
    controller at ``y`` (:func:`strider_jax.physics.control.joint_torques`)."""
    rotator, flexure = hip_torques(p, y)
    rotator = clip(rotator, -p[30], p[30])
    flexure = clip(flexure, -p[31], p[31])
    knee = -p[29] * (y[7] - y[6])
    return (-rotator, rotator - flexure, flexure - knee, knee)


@register_jitable
def actuator_channels(p, y, f):
    """Joint speeds and unsaturated hip torques (6,) and their rates (6,) at ``(y, f)``
    (:func:`strider_jax.physics.control.actuator_channels`)."""
    rotator, flexure = hip_torques(p, y)
    d_rotator = -p[25] * y[7]
    d_flexure = -p[26] * (y[6] - y[5]) - p[27] * (f[6] - f[5])
    values = (y[4], y[5] - y[4], y[6] - y[5], y[7] - y[6], rotator, flexure)
    rates = (f[4], f[5] - f[4], f[6] - f[5], f[7] - f[6], d_rotator, d_flexure)
    return values, rates


# ---------------------------------------------------------------- model
@register_jitable
def trig(y):
    """``(cos q_i, sin q_i)``, two 4-tuples."""
    return ((math.cos(y[0]), math.cos(y[1]), math.cos(y[2]), math.cos(y[3])),
            (math.sin(y[0]), math.sin(y[1]), math.sin(y[2]), math.sin(y[3])))


NEAR_ANGLE = 0.1
"""Largest ``|q - q_0|`` [rad] for which :func:`trig_near` uses its series (beyond, libm)."""


@register_jitable
def rotate_series(c0, s0, q0, q, T):
    """``(cos q, sin q)`` from ``(cos q0, sin q0)`` by the angle sum with ``d = q - q0``:
    ``cos d`` and ``sin d`` from their Taylor series to ``d^10`` and ``d^9`` (truncation below
    ``3e-19`` for ``|d| <= NEAR_ANGLE``, under fp64 rounding). No branch: the SIMD lanes
    (:mod:`~strider_jax.engines.kernel.lanes`) check :func:`far_from` instead."""
    d = q - q0
    d2 = d * d
    sd = d * (T(1.0) + d2 * (T(-1.0 / 6.0) + d2 * (T(1.0 / 120.0) + d2 * (
        T(-1.0 / 5040.0) + d2 * T(1.0 / 362880.0)))))
    cd = T(1.0) + d2 * (T(-0.5) + d2 * (T(1.0 / 24.0) + d2 * (T(-1.0 / 720.0) + d2 * (
        T(1.0 / 40320.0) + d2 * T(-1.0 / 3628800.0)))))
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


@register_jitable
def _rotate(c0, s0, q0, q, T):
    """:func:`rotate_series`, or libm where ``|q - q0| > NEAR_ANGLE`` or not finite."""
    if not abs(q - q0) <= T(NEAR_ANGLE):
        return math.cos(q), math.sin(q)
    return rotate_series(c0, s0, q0, q, T)


@register_jitable
def far_from(y0, y, T):
    """Whether an angle of ``y`` is beyond :data:`NEAR_ANGLE` of ``y0``'s (or not finite):
    where :func:`trig_near` takes libm (no short circuit, for SIMD lanes)."""
    near = T(NEAR_ANGLE)
    return not ((abs(y[0] - y0[0]) <= near) & (abs(y[1] - y0[1]) <= near)
                & (abs(y[2] - y0[2]) <= near) & (abs(y[3] - y0[3]) <= near))


@register_jitable
def trig_series(c0, s0, y0, y, T):
    """:func:`trig_near` without its libm branch (valid where not :func:`far_from`)."""
    a0, b0 = rotate_series(c0[0], s0[0], y0[0], y[0], T)
    a1, b1 = rotate_series(c0[1], s0[1], y0[1], y[1], T)
    a2, b2 = rotate_series(c0[2], s0[2], y0[2], y[2], T)
    a3, b3 = rotate_series(c0[3], s0[3], y0[3], y[3], T)
    return (a0, a1, a2, a3), (b0, b1, b2, b3)


@register_jitable
def trig_near(c0, s0, y0, y, T):
    """:func:`trig` of ``y`` from ``(c0, s0) = trig(y0)`` for a state ``y`` near ``y0`` (the
    RK4 stages and the points within a step): four angle sums (:func:`_rotate`) in place of
    four libm ``sincos`` calls, which took a third of the CPU kernel's time. Agrees with
    :func:`trig` to a few ulp."""
    a0, b0 = _rotate(c0[0], s0[0], y0[0], y[0], T)
    a1, b1 = _rotate(c0[1], s0[1], y0[1], y[1], T)
    a2, b2 = _rotate(c0[2], s0[2], y0[2], y[2], T)
    a3, b3 = _rotate(c0[3], s0[3], y0[3], y[3], T)
    return (a0, a1, a2, a3), (b0, b1, b2, b3)


@register_jitable
def _bias_row(a0, a1, a2, a3, sj, cj, c, s, y):
    """``h_j = sum_k A_jk sin(q_j - q_k) qd_k^2`` for row ``j`` (``A_j.``, ``sin q_j``,
    ``cos q_j``)."""
    h = a0 * (sj * c[0] - cj * s[0]) * (y[4] * y[4])
    h = h + a1 * (sj * c[1] - cj * s[1]) * (y[5] * y[5])
    h = h + a2 * (sj * c[2] - cj * s[2]) * (y[6] * y[6])
    return h + a3 * (sj * c[3] - cj * s[3]) * (y[7] * y[7])


@register_jitable
def equation_terms(p, c, s, y, Q):
    """The lower triangle of ``M(q)`` (10,) and ``b = Q - h - G`` (4,)
    (:func:`strider_jax.physics.model.equation_terms`)."""
    c0, c1, c2, c3 = c
    s0, s1, s2, s3 = s
    M = (p[4] * (c0 * c0 + s0 * s0), p[8] * (c1 * c0 + s1 * s0), p[9] * (c1 * c1 + s1 * s1),
         p[12] * (c2 * c0 + s2 * s0), p[13] * (c2 * c1 + s2 * s1),
         p[14] * (c2 * c2 + s2 * s2), p[16] * (c3 * c0 + s3 * s0),
         p[17] * (c3 * c1 + s3 * s1), p[18] * (c3 * c2 + s3 * s2),
         p[19] * (c3 * c3 + s3 * s3))
    g = p[24]
    b = (Q[0] - _bias_row(p[4], p[5], p[6], p[7], s0, c0, c, s, y) - g * p[20] * s0,
         Q[1] - _bias_row(p[8], p[9], p[10], p[11], s1, c1, c, s, y) - g * p[21] * s1,
         Q[2] - _bias_row(p[12], p[13], p[14], p[15], s2, c2, c, s, y) - g * p[22] * s2,
         Q[3] - _bias_row(p[16], p[17], p[18], p[19], s3, c3, c, s, y) - g * p[23] * s3)
    return M, b


@register_jitable
def ldl4(M, T):
    """Unrolled LDL^T of the SPD 4x4 ``M`` (lower triangle ``m00 m10 m11 m20 m21 m22 m30
    m31 m32 m33``): ``L`` (6,) ``(L10, L20, L30, L21, L31, L32)`` and ``D`` (4,)
    (:func:`strider_jax.physics.model.solve_spd4`)."""
    m00, m10, m11, m20, m21, m22, m30, m31, m32, m33 = M
    one = T(1.0)
    D0 = m00
    inv = one / D0
    L10 = m10 * inv
    L20 = m20 * inv
    L30 = m30 * inv
    D1 = m11 - L10 * L10 * D0
    inv = one / D1
    L21 = (m21 - L20 * L10 * D0) * inv
    L31 = (m31 - L30 * L10 * D0) * inv
    D2 = m22 - L20 * L20 * D0 - L21 * L21 * D1
    inv = one / D2
    L32 = (m32 - L30 * L20 * D0 - L31 * L21 * D1) * inv
    D3 = m33 - L30 * L30 * D0 - L31 * L31 * D1 - L32 * L32 * D2
    return (L10, L20, L30, L21, L31, L32), (D0, D1, D2, D3)


@register_jitable
def solve4(L, D, b):
    """``x = M^{-1} b`` from :func:`ldl4`, (4,)."""
    L10, L20, L30, L21, L31, L32 = L
    z0 = b[0]
    z1 = b[1] - L10 * z0
    z2 = b[2] - L20 * z0 - L21 * z1
    z3 = b[3] - L30 * z0 - L31 * z1 - L32 * z2
    x3 = z3 / D[3]
    x2 = z2 / D[2] - L32 * x3
    x1 = z1 / D[1] - L21 * x2 - L31 * x3
    x0 = z0 / D[0] - L10 * x1 - L20 * x2 - L30 * x3
    return (x0, x1, x2, x3)


@register_jitable
def foot_height_rate(p, c, s, y):
    """Foot height ``y_F = -sum l_i cos q_i`` [m] and its rate [m/s]."""
    height = p[0] * -c[0] + p[1] * -c[1] + p[2] * -c[2] + p[3] * -c[3]
    rate = (p[0] * y[4]) * s[0] + (p[1] * y[5]) * s[1] + (p[2] * y[6]) * s[2] \
        + (p[3] * y[7]) * s[3]
    return height, rate


@register_jitable
def foot_at_end(p, c1, s1, y1, finite, foot0):
    """Foot height and rate at a step's end ``y1``: :func:`foot_height_rate`, but a step not
    taken (not ``finite``) ends where it started, with the foot ``foot0`` as the state holds
    it (recomputing it from ``y0`` would differ by the libm's rounding, which the running
    statistics can see)."""
    return foot_height_rate(p, c1, s1, y1) if finite else foot0


@register_jitable
def foot_x(p, s):
    """Foot position along x, ``sum l_i sin q_i`` [m]."""
    return p[0] * s[0] + p[1] * s[1] + p[2] * s[2] + p[3] * s[3]


@register_jitable
def free_dynamics_cs(p, y, c, s, Q, held, T):
    """``dy/dt = (qd, M^{-1}(Q - h - G), 0, 0)`` (10,) at ``y`` with ``(c, s) = trig(y)``;
    ``Q`` held where ``held``, else the controller's at ``y``
    (:func:`strider_jax.physics.modes.free.dynamics`)."""
    if not held:
        Q = generalized_forces(p, y)
    M, b = equation_terms(p, c, s, y, Q)
    L, D = ldl4(M, T)
    a = solve4(L, D, b)
    zero = T(0.0)
    return (y[4], y[5], y[6], y[7], a[0], a[1], a[2], a[3], zero, zero)


# ---------------------------------------------------------------- contact
@register_jitable
def _dot4(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


@register_jitable
def _sum4(a):
    return a[0] + a[1] + a[2] + a[3]


@register_jitable
def _slide_direction(phase, T):
    return T(1.0) if phase == SLIDE_FORWARD else T(-1.0)


@register_jitable
def _flight(p, y, c, s, Q, J0, J1, a0, T):
    """:func:`liftoff_dynamics_cs` in the free phase, which stays free: no contact force, so
    ``qdd = a0`` and the constraint solves (``W = M^{-1} J^T``) are skipped."""
    zero = T(0.0)
    qd = (y[4], y[5], y[6], y[7])
    qd2 = (y[4] * y[4], y[5] * y[5], y[6] * y[6], y[7] * y[7])
    jb0 = -_dot4(J1, qd2)
    v0, v1 = _dot4(J0, qd), _dot4(J1, qd)
    a_x = _dot4(J0, a0) + jb0
    f = (y[4], y[5], y[6], y[7], a0[0], a0[1], a0[2], a0[3], _dot4(Q, qd),
         zero * v0 + zero * v1)
    return f, (zero, zero, v0), a_x, (zero, zero), FREE, T(1.0), True


@register_jitable
def free_dynamics_near(p, y, start, Q, held, T):
    """:func:`free_dynamics_cs` at ``y`` near the step's start ``start = (c0, s0, y0)``
    (:func:`trig_near`)."""
    c, s = trig_near(start[0], start[1], start[2], y, T)
    return free_dynamics_cs(p, y, c, s, Q, held, T)


@register_jitable
def liftoff_dynamics_cs(p, cfg, y, c, s, phase, anchor, Q, held, redecide, slip, T):
    """The lift-off dynamics at ``y`` (``(c, s) = trig(y)``) in ``phase`` (or a phase decided
    there) (:func:`strider_jax.physics.modes.liftoff.liftoff_dynamics` on
    :func:`strider_jax.physics.contact.contact_dynamics`).

    Returns:
        ``(f (10,), signals (lambda_t, lambda_n, v_x), a_x, stick_force (2,), phase,
        slide_margin, consistent)``.
    """
    if not held:
        Q = generalized_forces(p, y)
    M, b = equation_terms(p, c, s, y, Q)
    J0 = (p[0] * c[0], p[1] * c[1], p[2] * c[2], p[3] * c[3])
    J1 = (p[0] * s[0], p[1] * s[1], p[2] * s[2], p[3] * s[3])
    L, D = ldl4(M, T)
    a0 = solve4(L, D, b)
    if phase == FREE and not redecide:
        return _flight(p, y, c, s, Q, J0, J1, a0, T)
    W0 = solve4(L, D, J0)
    W1 = solve4(L, D, J1)
    D00, D01, D10, D11 = _dot4(J0, W0), _dot4(J0, W1), _dot4(J1, W0), _dot4(J1, W1)
    qd = (y[4], y[5], y[6], y[7])
    qd2 = (y[4] * y[4], y[5] * y[5], y[6] * y[6], y[7] * y[7])
    jb0, jb1 = -_dot4(J1, qd2), _dot4(J0, qd2)
    v0, v1 = _dot4(J0, qd), _dot4(J1, qd)
    e0, e1 = _sum4(J1) - anchor, -_sum4(J0)
    two_omega, omega2 = cfg[4], cfg[5]  # -2 omega and omega^2
    r0 = two_omega * v0 - omega2 * e0 - _dot4(J0, a0) - jb0
    r1 = two_omega * v1 - omega2 * e1 - _dot4(J1, a0) - jb1
    zero = T(0.0)
    det = D00 * D11 - D01 * D10
    if abs(det) > zero:
        stick0 = (D11 * r0 - D01 * r1) / det
        stick1 = (D00 * r1 - D10 * r0) / det
    else:
        stick0 = zero
        stick1 = zero
    lifts = r1 <= zero
    mu = p[33]
    if slip and lifts:
        phase = FREE
    if redecide:
        if stick1 > zero and abs(stick0) <= mu * stick1:
            phase = STICK
        elif lifts:
            phase = FREE
        elif stick0 > zero:
            phase = SLIDE_BACKWARD
        else:
            phase = SLIDE_FORWARD
    sd = _slide_direction(phase, T)
    den = D11 - mu * sd * D10
    in_slide = phase >= SLIDE_FORWARD
    margin = den / D11 if in_slide else T(1.0)
    consistent = margin > T(JAM_FRACTION)
    normal = r1 / den if den > zero else zero
    if phase == STICK:
        force0, force1 = stick0, stick1
    elif in_slide:
        force0, force1 = -mu * sd * normal, normal
    else:
        force0, force1 = zero, zero
    qdd = (a0[0] + (W0[0] * force0 + W1[0] * force1),
           a0[1] + (W0[1] * force0 + W1[1] * force1),
           a0[2] + (W0[2] * force0 + W1[2] * force1),
           a0[3] + (W0[3] * force0 + W1[3] * force1))
    a_x = _dot4(J0, qdd) + jb0
    f = (y[4], y[5], y[6], y[7], qdd[0], qdd[1], qdd[2], qdd[3], _dot4(Q, qd),
         force0 * v0 + force1 * v1)
    return f, (force0, force1, v0), a_x, (stick0, stick1), phase, margin, consistent


@register_jitable
def liftoff_dynamics_near(p, cfg, y, start, phase, anchor, Q, held, T):
    """:func:`liftoff_dynamics_cs` in ``phase`` (no re-decision, no slip) at ``y`` near the
    step's start ``start = (c0, s0, y0)`` (:func:`trig_near`)."""
    c, s = trig_near(start[0], start[1], start[2], y, T)
    return liftoff_dynamics_cs(p, cfg, y, c, s, phase, anchor, Q, held, False, False, T)


# ---------------------------------------------------------------- running statistics
@register_jitable
def _channel_peak(v0, r0, v1, r1, s_end, h, T):
    turning = r0 * r1 < T(0.0)
    s_turn = extremum_fraction(v0, r0, v1, r1, h, turning, T)
    cubic = hermite_coefficients(v0, r0, v1, r1, h, T)
    turn = hermite_value(cubic, s_turn) if turning and s_turn <= s_end else T(0.0)
    return fmax(abs(turn), abs(hermite_value(cubic, s_end)))


@register_jitable
def running_statistics(p, foot0, armed, t, lowest, clearance, clearance_time, peaks,
                       y0, f0, y1, f1, foot1, foot_end, s_end, h, T):
    """:func:`strider_jax.physics.stepper.running_statistics`: ``(lowest_unarmed, clearance,
    clearance_time, peaks (6,))`` after ``[t, t + s_end h]``."""
    p0, v0 = foot0
    p1, v1 = foot1
    zero = T(0.0)
    foot = hermite_coefficients(p0, v0, p1, v1, h, T)
    rising = v0 > zero and v1 <= zero
    s_peak = extremum_fraction(p0, v0, p1, v1, h, rising, T)
    in_step = rising and s_peak <= s_end
    peak = hermite_value(foot, s_peak) if in_step else foot_end
    peak_time = t + (s_peak if in_step else s_end) * h
    falling = v0 < zero and v1 >= zero
    s_low = extremum_fraction(p0, v0, p1, v1, h, falling, T)
    low = hermite_value(foot, s_low) if falling and s_low <= s_end else foot_end
    a0, r0 = actuator_channels(p, y0, f0)
    a1, r1 = actuator_channels(p, y1, f1)
    k0 = _channel_peak(a0[0], r0[0], a1[0], r1[0], s_end, h, T)
    k1 = _channel_peak(a0[1], r0[1], a1[1], r1[1], s_end, h, T)
    k2 = _channel_peak(a0[2], r0[2], a1[2], r1[2], s_end, h, T)
    k3 = _channel_peak(a0[3], r0[3], a1[3], r1[3], s_end, h, T)
    k4 = fmin(_channel_peak(a0[4], r0[4], a1[4], r1[4], s_end, h, T), p[30])
    k5 = fmin(_channel_peak(a0[5], r0[5], a1[5], r1[5], s_end, h, T), p[31])
    new_peaks = (fmax(peaks[0], k0), fmax(peaks[1], k1), fmax(peaks[2], k2),
                 fmax(peaks[3], k3), fmax(peaks[4], k4), fmax(peaks[5], k5))
    if not armed:
        lowest = fmin(lowest, low)
    if peak > clearance:
        clearance = peak
        clearance_time = peak_time
    return lowest, clearance, clearance_time, new_peaks


# ---------------------------------------------------------------- one step of each mode
@register_jitable
def free_start(p, cfg, state, T):
    """The free step's size and what it holds from its start: ``(h, Q, c0, s0)`` with
    ``(c0, s0) = trig(y0)``."""
    c0, s0 = trig(state[0])
    return cfg[0], generalized_forces(p, state[0]), c0, s0


@register_jitable
def free_stages(p, cfg, state, h, Q, c0, s0, T):
    """The RK4 stages of a free step and its end point: ``(y1, c1, s1, f1)`` with ``f1`` the
    dynamics at ``y1``. The SIMD lanes compute the same
    (:mod:`~strider_jax.engines.kernel.lanes`)."""
    y0, f0 = state[0], state[1]
    zoh = cfg[9] != 0
    half_h = T(0.5) * h
    start = (c0, s0, y0)
    k2 = free_dynamics_near(p, axpy10(y0, half_h, f0), start, Q, zoh, T)
    k3 = free_dynamics_near(p, axpy10(y0, half_h, k2), start, Q, zoh, T)
    k4 = free_dynamics_near(p, axpy10(y0, h, k3), start, Q, zoh, T)
    y1 = rk4_combine(y0, f0, k2, k3, k4, h, T)
    c1, s1 = trig_near(c0, s0, y0, y1, T)
    return y1, c1, s1, free_dynamics_cs(p, y1, c1, s1, Q, False, T)


@register_jitable
def free_step(p, cfg, state, T):
    """One RK4 step of the free modes (:func:`strider_jax.physics.modes.free.step`) on a running
    state; returns the new state tuple."""
    h, Q, c0, s0 = free_start(p, cfg, state, T)
    y1, c1, s1, f1 = free_stages(p, cfg, state, h, Q, c0, s0, T)
    return free_finish(p, cfg, state, h, c0, s0, y1, c1, s1, f1, T)


@register_jitable
def free_finish(p, cfg, state, h, c0, s0, y1, c1, s1, f1, T):
    """The rest of :func:`free_step` from :func:`free_start` and :func:`free_stages`: the
    finite check, the touchdown, the outcome, the statistics."""
    (y0, f0, t, step, foot0, armed, failure, lowest, clearance, clearance_time, peaks,
     contact) = state
    tol = cfg[3]
    finite = is_finite(y1, f1, cfg[6])
    if not finite:
        y1, f1 = y0, f0
        c1, s1 = c0, s0
    p0, v0 = foot0
    p1, v1 = foot_at_end(p, c1, s1, y1, finite, foot0)
    foot = hermite_coefficients(p0, v0, p1, v1, h, T)
    zero = T(0.0)
    crossing = finite and armed and p1 < zero
    s_end = crossing_fraction(p0, v0, p1, v1, h, crossing, T)
    if crossing:
        y_end = interpolate10(y0, f0, y1, f1, s_end, h, T)
        foot_end = (hermite_value(foot, s_end), v1)
        c_end, s_end_q = trig_near(c0, s0, y0, y_end, T)
    else:
        y_end = y1
        foot_end = (p1, v1)
        c_end, s_end_q = c1, s1
    lowest, clearance, clearance_time, peaks = running_statistics(
        p, foot0, armed, t, lowest, clearance, clearance_time, peaks, y0, f0, y1, f1,
        (p1, v1), foot_end[0], s_end, h, T)
    x_foot = foot_x(p, s_end_q)
    hip_height = -c_end[0]
    penetrated = cfg[8] == MODE_STRICT and not armed and lowest < -tol
    if not finite:
        failure = DIVERGED
    elif crossing and x_foot <= zero:
        failure = LANDED_BEHIND
    elif crossing:
        failure = OK
    elif hip_height <= zero:
        failure = FELL
    elif penetrated:
        failure = IMMEDIATE_CONTACT
    elif step + 1 >= cfg[7]:
        failure = NO_TOUCHDOWN
    if finite:
        t = t + s_end * h
    armed = armed or p1 > p[32]
    return (y_end, f1, t, step + 1, foot_end, armed, failure, lowest, clearance,
            clearance_time, peaks, contact)


@register_jitable
def _forces(sig, mu):
    return sig[1], mu * sig[1] - sig[0], mu * sig[1] + sig[0]


@register_jitable
def _switch_fraction(active, g0, dg0, g1, dg1, h, inv_h, T):
    """Crossing fraction of one lift-off switch function ``g`` over the step (1 where it
    is not ``active`` or does not fall below zero). The start value is clipped at zero
    (rounding); a function that starts at zero crosses where ``g(s) / s`` does, a Hermite
    of degree 2 (:func:`strider_jax.physics.modes.liftoff.step`)."""
    zero = T(0.0)
    if not (active and g1 < zero):
        return T(1.0)
    g0 = fmax(g0, zero)
    if g0 <= zero:
        _, c1, c2, c3 = hermite_coefficients(g0, dg0, g1, dg1, h, T)
        return crossing_fraction(c1, c2 * inv_h, c1 + c2 + c3, (c2 + T(2.0) * c3) * inv_h,
                                 h, True, T)
    return crossing_fraction(g0, dg0, g1, dg1, h, True, T)


@register_jitable
def liftoff_start(p, cfg, state, T):
    """The lift-off step's size and what it holds from its start: ``(h, Q, c0, s0)``, with
    ``h`` shrunk near a jam (``REFINE_MARGIN``) and ``(c0, s0) = trig(y0)``."""
    y0, t, contact = state[0], state[2], state[11]
    ratio = contact[6] / T(REFINE_MARGIN)
    refine = clip(ratio * ratio, T(MIN_STEP_FRACTION), T(1.0))
    h = fmin(cfg[0] * refine, cfg[1] - t)
    c0, s0 = trig(y0)
    return h, generalized_forces(p, y0), c0, s0


@register_jitable
def liftoff_stages(p, cfg, state, h, Q, c0, s0, T):
    """The RK4 stages of a lift-off step in its phase, its end point and, in contact, its
    midpoint's contact signals: ``(stages_consistent, y1, c1, s1, e1, sig_mid)`` with ``e1``
    the dynamics at ``y1`` (:func:`liftoff_dynamics_cs`). The SIMD lanes compute the same
    (:mod:`~strider_jax.engines.kernel.lanes`)."""
    y0, f0, contact = state[0], state[1], state[11]
    phase, anchor = contact[0], contact[1]
    zoh = cfg[9] != 0
    half_h = T(0.5) * h
    start = (c0, s0, y0)
    e2 = liftoff_dynamics_near(p, cfg, axpy10(y0, half_h, f0), start, phase, anchor, Q, zoh, T)
    e3 = liftoff_dynamics_near(p, cfg, axpy10(y0, half_h, e2[0]), start, phase, anchor, Q, zoh,
                               T)
    e4 = liftoff_dynamics_near(p, cfg, axpy10(y0, h, e3[0]), start, phase, anchor, Q, zoh, T)
    y1 = rk4_combine(y0, f0, e2[0], e3[0], e4[0], h, T)
    c1, s1 = trig_near(c0, s0, y0, y1, T)
    e1 = liftoff_dynamics_cs(p, cfg, y1, c1, s1, phase, anchor, Q, False, False, False, T)
    sig_mid = contact[2]  # the mid-step signals enter only the contact switches' slopes
    if phase != FREE:
        y_mid = interpolate10(y0, f0, y1, e1[0], T(0.5), h, T)
        sig_mid = liftoff_dynamics_near(p, cfg, y_mid, start, phase, anchor, Q, zoh, T)[1]
    return e2[6] and e3[6] and e4[6], y1, c1, s1, e1, sig_mid


@register_jitable
def liftoff_step(p, cfg, state, T):
    """One RK4 step of lift-off mode in the current contact phase, ending at a switch
    (:func:`strider_jax.physics.modes.liftoff.step`); returns the new state tuple."""
    h, Q, c0, s0 = liftoff_start(p, cfg, state, T)
    consistent, y1, c1, s1, e1, sig_mid = liftoff_stages(p, cfg, state, h, Q, c0, s0, T)
    return liftoff_finish(p, cfg, state, h, Q, c0, s0, consistent, y1, c1, s1, e1, sig_mid, T)


@register_jitable
def liftoff_finish(p, cfg, state, h, Q, c0, s0, consistent, y1, c1, s1, e1, sig_mid, T):
    """The rest of :func:`liftoff_step` from :func:`liftoff_start` and
    :func:`liftoff_stages`: the finite check, the switches, the outcome, the statistics."""
    (y0, f0, t, step, foot0, armed, failure, lowest, clearance, clearance_time, peaks,
     contact) = state
    phase, anchor, sig0, a_x0, liftoff_time, slide_distance, slide_margin = contact
    t_last, tol = cfg[2], cfg[3]
    zero, one = T(0.0), T(1.0)
    consistent = consistent and e1[6]
    finite = is_finite(y1, e1[0], cfg[6]) and consistent
    f1 = e1[0]
    if not finite:
        y1, f1 = y0, f0
        c1, s1 = c0, s0
    sig1 = e1[1] if finite else sig0
    in_contact = phase != FREE
    if not (finite and in_contact):
        sig_mid = sig0

    sliding = phase >= SLIDE_FORWARD
    sticking = phase == STICK
    s_dir = _slide_direction(phase, T)
    mu = p[33]
    p0, v0 = foot0
    p1, v1 = foot_at_end(p, c1, s1, y1, finite, foot0)
    inv_h = one / (h if h > zero else one)
    q0, qm, q1 = _forces(sig0, mu), _forces(sig_mid, mu), _forces(sig1, mu)
    four, three = T(4.0), T(3.0)
    g0 = (q0[0], q0[1], q0[2], s_dir * sig0[2], p0, p0 + tol)
    dg0 = ((four * qm[0] - three * q0[0] - q1[0]) * inv_h,
           (four * qm[1] - three * q0[1] - q1[1]) * inv_h,
           (four * qm[2] - three * q0[2] - q1[2]) * inv_h,
           s_dir * a_x0, v0, v0)
    g1 = (q1[0], q1[1], q1[2], s_dir * sig1[2], p1, p1 + tol)
    dg1 = ((q0[0] - four * qm[0] + three * q1[0]) * inv_h,
           (q0[1] - four * qm[1] + three * q1[1]) * inv_h,
           (q0[2] - four * qm[2] + three * q1[2]) * inv_h,
           s_dir * e1[2], v1, v1)
    active = (finite and in_contact, finite and sticking, finite and sticking,
              finite and sliding, finite and not in_contact and armed,
              finite and not in_contact and not armed)
    # each switch function's crossing fraction (1 where it does not cross); the step ends
    # at the lowest, and the first function (in table order) reaching it is the switch
    fr0 = _switch_fraction(active[0], g0[0], dg0[0], g1[0], dg1[0], h, inv_h, T)
    fr1 = _switch_fraction(active[1], g0[1], dg0[1], g1[1], dg1[1], h, inv_h, T)
    fr2 = _switch_fraction(active[2], g0[2], dg0[2], g1[2], dg1[2], h, inv_h, T)
    fr3 = _switch_fraction(active[3], g0[3], dg0[3], g1[3], dg1[3], h, inv_h, T)
    fr4 = _switch_fraction(active[4], g0[4], dg0[4], g1[4], dg1[4], h, inv_h, T)
    fr5 = _switch_fraction(active[5], g0[5], dg0[5], g1[5], dg1[5], h, inv_h, T)
    s_end = fmin(fmin(fmin(fmin(fmin(fr0, fr1), fr2), fr3), fr4), fr5)
    if active[0] and g1[0] < zero and fr0 <= s_end:
        first = 0
    elif active[1] and g1[1] < zero and fr1 <= s_end:
        first = 1
    elif active[2] and g1[2] < zero and fr2 <= s_end:
        first = 2
    elif active[3] and g1[3] < zero and fr3 <= s_end:
        first = 3
    elif active[4] and g1[4] < zero and fr4 <= s_end:
        first = 4
    elif active[5] and g1[5] < zero and fr5 <= s_end:
        first = 5
    else:
        first = -1
    lift, slip_back, slip_fwd = first == 0, first == 1, first == 2
    stop, touch, back = first == 3, first == 4, first == 5
    slip = slip_back or slip_fwd
    switch = lift or slip or stop
    if first >= 0:
        y_end = interpolate10(y0, f0, y1, f1, s_end, h, T)
        c_end, s_end_q = trig_near(c0, s0, y0, y_end, T)
    else:
        y_end = y1
        c_end, s_end_q = c1, s1
    t_end = t + s_end * h
    x_end = foot_x(p, s_end_q)
    if lift:
        hint = FREE
    elif slip_back:
        hint = SLIDE_BACKWARD
    elif slip_fwd:
        hint = SLIDE_FORWARD
    else:
        hint = phase
    if switch:
        anchor = x_end
    if first >= 0 or not finite:
        e_end = liftoff_dynamics_cs(p, cfg, y_end, c_end, s_end_q, hint, anchor, Q, False,
                                    stop, slip, T)
    else:  # no switch: the step ends at y1 in the same phase, where e1 was evaluated
        e_end = e1
    jam = switch and not e_end[6]

    foot_end = foot_at_end(p, c_end, s_end_q, y_end, finite, foot0)
    lowest, flown, flown_time, peaks = running_statistics(
        p, foot0, armed, t, lowest, clearance, clearance_time, peaks, y0, f0, y1, f1,
        (p1, v1), foot_end[0], s_end, h, T)
    if not in_contact:  # the clearance counts the flight only
        clearance, clearance_time = flown, flown_time
    slid = zero
    if sliding and finite:
        x0 = foot_x(p, s0)
        slid = s_dir * (x_end - x0)

    hip_height = -c_end[0]
    last = t_end >= t_last or step + 1 >= cfg[7]
    lifted = e_end[4] == FREE
    if sliding and not consistent:
        failure = NO_LIFTOFF
    elif not finite:
        failure = DIVERGED
    elif touch and x_end <= zero:
        failure = LANDED_BEHIND
    elif touch:
        failure = OK
    elif hip_height <= zero:
        failure = FELL
    elif back:
        failure = IMMEDIATE_CONTACT
    elif jam:  # noqa: SIM114 (one branch per row of the jax outcome table)
        failure = NO_LIFTOFF
    elif last and not lifted:
        failure = NO_LIFTOFF
    elif last:
        failure = NO_TOUCHDOWN

    if jam:
        contact = (STICK, anchor, (e_end[3][0], e_end[3][1], e_end[1][2]), e1[2])
        f_end = f1
    else:
        contact = (e_end[4], anchor, e_end[1], e_end[2])
        f_end = e_end[0]
    if in_contact and finite:
        liftoff_time = t_end
    new_contact = (contact[0], contact[1], contact[2], contact[3], liftoff_time,
                   slide_distance + slid, e_end[5])
    if finite:
        t = t_end
    armed = armed or (not in_contact and foot_end[0] > p[32])
    return (y_end, f_end, t, step + 1, foot_end, armed, failure, lowest, clearance,
            clearance_time, peaks, new_contact)


# ---------------------------------------------------------------- one design's loop
@register_jitable
def read_design(P, i):
    """Row ``i`` of the designs ``P`` (B, N_PARAMS) as the tuple ``p``."""
    return (P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4], P[i, 5], P[i, 6], P[i, 7], P[i, 8],
        P[i, 9],
        P[i, 10], P[i, 11], P[i, 12], P[i, 13], P[i, 14], P[i, 15], P[i, 16], P[i, 17], P[i, 18],
        P[i, 19], P[i, 20], P[i, 21], P[i, 22], P[i, 23], P[i, 24], P[i, 25], P[i, 26], P[i, 27],
        P[i, 28], P[i, 29], P[i, 30], P[i, 31], P[i, 32], P[i, 33])


@register_jitable
def read_state(S, i):
    """Row ``i`` of the states ``S`` (B, N_STATE) as the state tuple ``(y, f, t, step,
    foot, armed, failure, lowest_unarmed, clearance, clearance_time, peaks, contact)``."""
    y = (S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5], S[i, 6], S[i, 7], S[i, 8], S[i, 9])
    f = (S[i, 10], S[i, 11], S[i, 12], S[i, 13], S[i, 14], S[i, 15], S[i, 16], S[i, 17], S[i, 18],
        S[i, 19])
    peaks = (S[i, 29], S[i, 30], S[i, 31], S[i, 32], S[i, 33], S[i, 34])
    contact = (int(S[i, 35]), S[i, 36], (S[i, 37], S[i, 38], S[i, 39]), S[i, 40], S[i, 41],
               S[i, 42], S[i, 43])
    return (y, f, S[i, 20], int(S[i, 21]), (S[i, 22], S[i, 23]), S[i, 24] != 0,
            int(S[i, 25]), S[i, 26], S[i, 27], S[i, 28], peaks, contact)


@register_jitable
def write_state(S, i, state, T):
    """Write the state tuple to row ``i`` of ``S``."""
    (y, f, t, step, foot, armed, failure, lowest, clearance, clearance_time, peaks,
     contact) = state
    (S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5], S[i, 6], S[i, 7], S[i, 8],
     S[i, 9]) = y
    (S[i, 10], S[i, 11], S[i, 12], S[i, 13], S[i, 14], S[i, 15], S[i, 16], S[i, 17],
     S[i, 18], S[i, 19]) = f
    S[i, 20] = t
    S[i, 21] = step
    S[i, 22] = foot[0]
    S[i, 23] = foot[1]
    S[i, 24] = T(1.0) if armed else T(0.0)
    S[i, 25] = failure
    S[i, 26] = lowest
    S[i, 27] = clearance
    S[i, 28] = clearance_time
    S[i, 29], S[i, 30], S[i, 31], S[i, 32], S[i, 33], S[i, 34] = peaks
    S[i, 35] = contact[0]
    S[i, 36] = contact[1]
    S[i, 37] = contact[2][0]
    S[i, 38] = contact[2][1]
    S[i, 39] = contact[2][2]
    S[i, 40] = contact[3]
    S[i, 41] = contact[4]
    S[i, 42] = contact[5]
    S[i, 43] = contact[6]


@register_jitable
def run_free(p, S, i, cfg, T):
    """Run design ``p`` of a free mode (lenient, strict) from its release state ``S[i]``
    until its step has ended (at most ``n_steps``), writing the final state to ``S[i]``.

    Args:
        p: the design's :data:`N_PARAMS` floats in the precision ``T``, the tuple of
            :func:`read_design` (held in registers).
        S: states, (B, N_STATE): the release state in, the final state out.
        i: the design's row of ``S``.
        cfg: the settings tuple (module docstring).
        T: ``numpy.float32`` or ``numpy.float64``.
    """
    state = read_state(S, i)
    while state[6] == RUNNING and state[3] < cfg[7]:
        state = free_step(p, cfg, state, T)
    write_state(S, i, state, T)


@register_jitable
def run_liftoff(p, S, i, cfg, T):
    """:func:`run_free` for lift-off mode."""
    state = read_state(S, i)
    while state[6] == RUNNING and state[3] < cfg[7]:
        state = liftoff_step(p, cfg, state, T)
    write_state(S, i, state, T)
