"""Free-flight contact modes (``contact="lenient"`` and ``"strict"``): the swing foot is
free from release; the step ends at touchdown, the first downward crossing of
``y_F = 0`` once the foot has risen above ``arm_height``.

The state is ``y = (q, qd)`` (8,) with ``dy/dt = (qd, M^{-1}(Q - h - G))``
(:func:`dynamics`). ``strict`` is ``lenient`` plus one outcome: a dip deeper than
``Config.penetration_tol`` before arming is ``immediate_contact``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from strider_jax.core.config import Config, Contact, ControlHold
from strider_jax.core.design import Design
from strider_jax.core.failure import Failure
from strider_jax.core.types import RUNNING, ChainConstants, State
from strider_jax.physics.control import (
    actuator_channels,
    generalized_forces,
    joint_torques,
    saturate_peaks,
)
from strider_jax.physics.hermite import (
    crossing_fraction,
    hermite_coefficients,
    hermite_interpolate,
    hermite_value,
)
from strider_jax.physics.model import accelerations, foot_height_rate, foot_position
from strider_jax.physics.start import start_pose
from strider_jax.physics.stepper import freeze, is_finite, outcome, rk4, running_statistics

__all__ = ["dynamics", "initial_state", "n_steps", "step"]


def dynamics(design: Design, consts: ChainConstants, y: jax.Array,
             Q: jax.Array | None = None) -> jax.Array:
    """``dy/dt = (qd, qdd)`` at ``y`` (8,); ``Q`` (4,) held, or the controller's if None."""
    q, qd = y[:4], y[4:]
    if Q is None:
        Q = generalized_forces(joint_torques(design, q, qd))
    return jnp.concatenate([qd, accelerations(consts, q, qd, Q)])


def n_steps(config: Config) -> int:
    """The most RK4 steps of a design: those of the window ``[0, t_max]``."""
    return config.window_steps


def initial_state(design: Design, consts: ChainConstants, config: Config) -> State:
    """The state at release: the solved start pose at rest."""
    dtype = config.dtype
    pose = start_pose(design)
    y0 = jnp.concatenate([pose.q, jnp.zeros(4, dtype)])
    f0 = dynamics(design, consts, y0)
    foot = foot_height_rate(design, y0[:4], y0[4:])
    values, _ = actuator_channels(design, y0[:4], y0[4:], f0[4:])
    failure = jnp.where(pose.feasible, RUNNING, int(Failure.INFEASIBLE_START))
    return State(
        y=y0, f=f0, t=jnp.zeros((), dtype), step=jnp.zeros((), jnp.int32), foot=foot,
        armed=jnp.zeros((), bool), failure=failure.astype(jnp.int32),
        lowest_unarmed=foot[0], clearance=foot[0], clearance_time=jnp.zeros((), dtype),
        peaks=saturate_peaks(design, jnp.abs(values)),
    )


@jax.named_scope("rk4_step")
def step(design: Design, consts: ChainConstants, state: State, config: Config) -> State:
    """Advance one design by one RK4 step, handle events, freeze if already done."""
    h = jnp.asarray(config.dt, config.dtype)
    y0, f0 = state.y, state.f
    held = None
    if config.control_hold is ControlHold.ZOH:
        held = generalized_forces(joint_torques(design, y0[:4], y0[4:]))
    y1, _ = rk4(lambda y: (dynamics(design, consts, y, held), None), y0, f0, h)
    f1 = dynamics(design, consts, y1)
    finite = is_finite(y1, f1, config.max_speed)
    y1 = jnp.where(finite, y1, y0)
    f1 = jnp.where(finite, f1, f0)
    (p0, v0), (p1, v1) = state.foot, foot_height_rate(design, y1[:4], y1[4:])
    foot = hermite_coefficients(p0, v0, p1, v1, h)

    # touchdown: first downward crossing of y_F = 0 once armed
    crossing = finite & state.armed & (p1 < 0.0)
    s_end = crossing_fraction(p0, v0, p1, v1, h, crossing)
    y_end = jnp.where(crossing, hermite_interpolate(y0, f0, y1, f1, s_end, h), y1)
    foot_end = jnp.where(crossing, jnp.stack([hermite_value(foot, s_end), v1]),
                         jnp.stack([p1, v1]))

    stats = running_statistics(design, state, y0, f0, y1, f1, (p1, v1), foot_end[0], s_end,
                               h)

    x_foot = foot_position(design, y_end[:4])[0]
    hip_height = -jnp.cos(y_end[0])
    penetrated = (config.contact is Contact.STRICT) & ~state.armed & (
        stats["lowest_unarmed"] < -config.resolved_penetration_tol)
    failure = outcome([
        (~finite, Failure.DIVERGED),
        (crossing & (x_foot <= 0.0), Failure.LANDED_BEHIND),
        (crossing, Failure.OK),
        (hip_height <= 0.0, Failure.FELL),
        (penetrated, Failure.IMMEDIATE_CONTACT),
        (state.step + 1 >= n_steps(config), Failure.NO_TOUCHDOWN),
    ])

    new = State(
        y=y_end, f=f1, t=jnp.where(finite, state.t + s_end * h, state.t),
        step=state.step + 1, foot=foot_end, armed=state.armed | (p1 > design.arm_height),
        failure=failure, **stats,
    )
    return freeze(state.done, state, new)
