"""The release pose: three feet on the ground, CG pushed just past the stance line.

With the shank at ``q_4 = theta_sh0`` and pelvis and thigh collinear (``q_2 = q_3``),
putting the swing foot on the ground fixes the pelvis angle for a given stance lean
``lambda`` (``q_1 = pi - lambda``):

$$\\cos q_2 = a(\\lambda) = \\frac{l_1 \\cos\\lambda - l_4 \\cos\\theta_{sh0}}{l_2 + l_3},
\\qquad q_2 = -\\arccos a \\in (-\\pi/2, 0)\\ \\text{(down and backward)}.$$

The lean then solves ``x_CG(lambda) = cg_offset`` by a fixed number of Newton steps,
inside the jitted code and differentiable. A start is feasible when ``0 < a < 1`` and
the Newton residual is small.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from strider_jax.design import Design
from strider_jax.model import com_position
from strider_jax.types import StartPose

__all__ = ["StartPose", "start_pose"]

_NEWTON_STEPS = 12


def _pose(design: Design, lean: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Angles for a given lean with the foot on the ground, and the raw ``a``."""
    l1, l2, l3, l4 = design.length
    shank = jnp.deg2rad(design.shank_angle0_deg)
    a = (l1 * jnp.cos(lean) - l4 * jnp.cos(shank)) / (l2 + l3)
    eps = 1e-6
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
    feasible = (a > 1e-6) & (a < 1.0 - 1e-6) & (jnp.abs(residual(lean)) < tol)
    return StartPose(q=q, feasible=feasible)
