"""The step controller: Ono's self-excited hip torque, the flexure PD and the passive knee.

Joint torques (``docs/model.md``, paper section "Self-Excited Control Model"):

$$\\tau_r = \\mathrm{sat}(-k\\,\\theta_{sh}),\\quad \\theta_{sh} = q_4,$$
$$\\tau_f = \\mathrm{sat}(-K_p(\\phi - \\phi_0) - K_d\\dot\\phi),\\quad \\phi = q_3 - q_2,$$
$$\\tau_k = -b_{knee}(\\dot q_4 - \\dot q_3).$$

A joint torque acts with + on its distal link and - on its proximal link, so the
generalised forces on the absolute angles are
``Q = (-tau_r, tau_r - tau_f, tau_f - tau_k, tau_k)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from strider_jax.design import Design

__all__ = ["JointTorques", "joint_torques", "generalized_forces"]


class JointTorques(NamedTuple):
    """Torques of the three swing-side joints, each () [N m].

    Attributes:
        rotator: hip rotator (stance link -> pelvis).
        flexure: hip flexure (pelvis -> thigh).
        knee: knee (thigh -> shank).
    """

    rotator: jax.Array
    flexure: jax.Array
    knee: jax.Array


@jax.named_scope("joint_torques")
def joint_torques(design: Design, q: jax.Array, qd: jax.Array) -> JointTorques:
    """Controller torques at state ``(q (4,) [rad], qd (4,) [rad/s])``."""
    rotator = -design.k * q[3]
    rotator = jnp.clip(rotator, -design.tau_max_rotator, design.tau_max_rotator)
    flexure = -design.kp * (q[2] - q[1] - design.phi0) - design.kd * (qd[2] - qd[1])
    flexure = jnp.clip(flexure, -design.tau_max_flexure, design.tau_max_flexure)
    knee = -design.b_knee * (qd[3] - qd[2])
    return JointTorques(rotator, flexure, knee)


def generalized_forces(tau: JointTorques) -> jax.Array:
    """Generalised forces on the absolute link angles, (4,) [N m]."""
    return jnp.stack([
        -tau.rotator,
        tau.rotator - tau.flexure,
        tau.flexure - tau.knee,
        tau.knee,
    ])
