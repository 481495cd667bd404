"""The release pose: three feet on the ground, CG pushed just past the stance line.

With the shank at ``q_4 = theta_sh0`` and pelvis and thigh collinear (``q_2 = q_3``),
putting the swing foot on the ground fixes the pelvis angle for a given stance lean
``lambda`` (``q_1 = pi - lambda``):

$$\\cos q_2 = a(\\lambda) = \\frac{l_1 \\cos\\lambda - l_4 \\cos\\theta_{sh0}}{l_2 + l_3},
\\qquad q_2 = -\\arccos a \\in (-\\pi/2, 0)\\ \\text{(down and backward)}.$$

The lean then solves ``x_CG(lambda) = cg_offset`` by a fixed number of Newton steps,
inside the jitted code and differentiable. A start is feasible when ``0 < a < 1``, the
Newton residual is small and the swing foot lies behind the stance pin (``x_F < 0``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from strider_jax.core.design import Design
from strider_jax.core.types import StartPose
from strider_jax.physics.model import com_position, foot_position

__all__ = ["StartPose", "start_pose", "release_margin"]

_NEWTON_STEPS = 12
_A_EPS = 1e-6  # a must lie in (eps, 1 - eps)


def _pose(design: Design, lean: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Angles for a given lean with the foot on the ground, and the raw ``a``."""
    l1, l2, l3, l4 = design.length
    shank = jnp.deg2rad(design.shank_angle0_deg)
    a = (l1 * jnp.cos(lean) - l4 * jnp.cos(shank)) / (l2 + l3)
    eps = _A_EPS
    valid = (a > eps) & (a < 1.0 - eps)
    a_safe = jnp.where(valid, a, 0.5)
    pelvis = -jnp.arccos(a_safe)
    q = jnp.stack([jnp.pi - lean, pelvis, pelvis, shank])
    return q, a


@jax.named_scope("start_pose")
def start_pose(design: Design) -> StartPose:
    """Solve the release pose of one design (all velocities zero).

    Returns:
        A :class:`StartPose`; where ``feasible`` is False the angles are finite but
        meaningless, and the step is reported as ``infeasible_start``.
    """
    def residual(lean: jax.Array) -> jax.Array:
        q, _ = _pose(design, lean)
        return com_position(design, q)[0] - design.cg_offset

    def newton(_: int, lean: jax.Array) -> jax.Array:
        r, dr = jax.value_and_grad(residual)(lean)
        ok = jnp.abs(dr) > 1e-12
        step = jnp.where(ok, r / jnp.where(ok, dr, 1.0), 0.0)
        return jnp.clip(lean - step, -1.2, 1.2)

    lean = jax.lax.fori_loop(0, _NEWTON_STEPS, newton, jnp.zeros_like(design.cg_offset))
    q, a = _pose(design, lean)
    tol = 1e-4 if lean.dtype == jnp.float32 else 1e-9
    behind = foot_position(design, q)[0] < 0.0  # the swing foot on the ground behind O
    feasible = (a > _A_EPS) & (a < 1.0 - _A_EPS) & (jnp.abs(residual(lean)) < tol) & behind
    return StartPose(q=q, feasible=feasible)


def _newton(residual: Any, lean0: jax.Array) -> jax.Array:
    def step(_: int, lean: jax.Array) -> jax.Array:
        r, dr = jax.value_and_grad(residual)(lean)
        ok = jnp.abs(dr) > 1e-12
        return jnp.clip(lean - jnp.where(ok, r / jnp.where(ok, dr, 1.0), 0.0), -1.2, 1.2)

    return jax.lax.fori_loop(0, _NEWTON_STEPS, step, lean0)


@jax.named_scope("release_margin")
def release_margin(design: Design) -> jax.Array:
    """Signed distance of the release-pose equation from infeasibility, () [m].

    The pose exists while ``a = cos q_2`` lies in ``(eps, 1 - eps)``, ``eps = 1e-6``;
    ``(l_2 + l_3) a = l_1 cos(lambda) - l_4 cos(theta_sh0)`` is the drop from the hip to the
    knee, so

    m = min((l_2 + l_3) min(a - eps, 1 - eps - a), -x_F)   [m]

    is how far the drop is from zero (pelvis horizontal, knee level with the hip) and from
    the full pelvis-plus-thigh length (the leg just reaches the ground), and how far the
    released swing foot lies behind the stance pin ``O``. ``a`` is taken at
    the solved lean where the pose exists, else at the lean that solves ``x_CG = cg_offset``
    with ``a`` clamped into the interval (pelvis at its limit): the same lean on the
    boundary, so ``m`` is continuous and changes sign where the pose stops existing. A pose
    whose CG equation has no root while ``a`` is in range (the Newton residual test of
    :func:`start_pose`) gets no sign of its own here;
    :mod:`strider_jax.physics.metrics` makes the margin of every ``infeasible_start``
    negative.
    """
    l1, l2, l3, l4 = design.length
    drop = l4 * jnp.cos(jnp.deg2rad(design.shank_angle0_deg))
    a_of = lambda lean: (l1 * jnp.cos(lean) - drop) / (l2 + l3)  # noqa: E731

    def clamped_residual(lean: jax.Array) -> jax.Array:
        pelvis = -jnp.arccos(jnp.clip(a_of(lean), _A_EPS, 1.0 - _A_EPS))
        q = jnp.stack([jnp.pi - lean, pelvis, pelvis,
                       jnp.deg2rad(design.shank_angle0_deg)])
        return com_position(design, q)[0] - design.cg_offset

    pose = start_pose(design)
    lean = jnp.where(pose.feasible, jnp.pi - pose.q[0],
                     _newton(clamped_residual, jnp.zeros_like(design.cg_offset)))
    a = a_of(lean)
    pelvis = -jnp.arccos(jnp.clip(a, _A_EPS, 1.0 - _A_EPS))
    q = jnp.stack([jnp.pi - lean, pelvis, pelvis, jnp.deg2rad(design.shank_angle0_deg)])
    behind = -foot_position(design, q)[0]  # the swing foot's distance behind O
    return jnp.minimum((l2 + l3) * jnp.minimum(a - _A_EPS, 1.0 - _A_EPS - a), behind)
