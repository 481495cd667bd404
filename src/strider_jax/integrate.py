"""Fixed-step RK4 over the step, with the touchdown event and per-design freezing.

The state ``y = (q, qd)`` (8,) advances by classical RK4 at ``Config.dt``. The derivative
at the step end is carried to the next step (first-same-as-last), so a step costs four
evaluations of the equations of motion and every step has the end derivatives needed for
cubic Hermite interpolation of the state (:mod:`strider_jax.touchdown`).

Steps are grouped in blocks of ``Config.block_size``: a ``lax.scan`` inside each block, and
across blocks either a ``lax.while_loop`` that stops once every design has ended
(``early_exit``; under ``vmap`` it runs until the whole batch is done) or a ``lax.scan``
(reverse-mode differentiable, each block optionally ``jax.checkpoint``-ed). Once a design's
step has ended its state is frozen, so it neither changes nor poisons its neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from strider_jax.config import Config, Contact, ControlHold
from strider_jax.control import generalized_forces, joint_torques
from strider_jax.design import Design
from strider_jax.failure import Failure
from strider_jax.model import ChainConstants, accelerations, chain_constants, foot_position
from strider_jax.start import start_pose
from strider_jax.touchdown import (
    crossing_fraction,
    extremum_fraction,
    hermite_coefficients,
    hermite_interpolate,
    hermite_value,
)

__all__ = ["State", "Trajectory", "integrate", "initial_state", "dynamics"]

RUNNING = -1


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class State:
    """The evolving quantities of one design's step.

    Attributes:
        y: ``(q, qd)``, (8,) [rad, rad/s].
        f: ``dy/dt`` at ``y``, (8,).
        t: time [s], ().
        step: RK4 steps taken, () int32.
        foot: swing-foot height and vertical velocity at ``y``, (2,) [m, m/s].
        armed: the foot has risen above ``arm_height``, () bool.
        failure: :class:`Failure` code, or -1 while running, () int32.
        lowest_unarmed: lowest foot height before arming, () [m].
        clearance: highest foot height so far, () [m].
        clearance_time: time of ``clearance``, () [s].
        peak_speed: max |joint speed| (stance, rotator, flexure, knee), (4,) [rad/s].
        peak_torque: max |torque| (rotator, flexure), (2,) [N m].
    """

    # evolving state
    y: jax.Array
    f: jax.Array
    t: jax.Array
    step: jax.Array
    # event bookkeeping
    foot: jax.Array
    armed: jax.Array
    failure: jax.Array
    # running statistics
    lowest_unarmed: jax.Array
    clearance: jax.Array
    clearance_time: jax.Array
    peak_speed: jax.Array
    peak_torque: jax.Array

    @property
    def done(self) -> jax.Array:
        """Whether the step has ended (any outcome)."""
        return self.failure != RUNNING


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Trajectory:
    """States sampled at every RK4 step, padded after the step ends.

    Attributes:
        t: sample times, (N,) [s]; after the end they repeat the end time.
        q: absolute link angles, (N, 4) [rad].
        qd: angular velocities, (N, 4) [rad/s].
        valid: True up to and including the (interpolated) end sample, (N,) bool.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    valid: jax.Array


def dynamics(design: Design, consts: ChainConstants, y: jax.Array,
             Q: jax.Array | None = None) -> jax.Array:
    """``dy/dt = (qd, qdd)`` at ``y`` (8,); ``Q`` (4,) held, or the controller's if None."""
    q, qd = y[:4], y[4:]
    if Q is None:
        Q = generalized_forces(joint_torques(design, q, qd))
    return jnp.concatenate([qd, accelerations(consts, q, qd, Q)])


def _foot_height_rate(design: Design, y: jax.Array) -> jax.Array:
    q, qd = y[:4], y[4:]
    pos = foot_position(design, q)
    vy = (design.length * qd) @ jnp.sin(q)
    return jnp.stack([pos[1], vy])


def _peaks(design: Design, y: jax.Array) -> tuple[jax.Array, jax.Array]:
    q, qd = y[:4], y[4:]
    speed = jnp.abs(jnp.concatenate([qd[:1], qd[1:] - qd[:-1]]))
    tau = joint_torques(design, q, qd)
    return speed, jnp.abs(jnp.stack([tau.rotator, tau.flexure]))


def initial_state(design: Design, consts: ChainConstants, config: Config) -> State:
    """The state at release: the solved start pose at rest."""
    dtype = config.dtype
    pose = start_pose(design)
    y0 = jnp.concatenate([pose.q, jnp.zeros(4, dtype)])
    foot = _foot_height_rate(design, y0)
    speed, torque = _peaks(design, y0)
    failure = jnp.where(pose.feasible, RUNNING, int(Failure.INFEASIBLE_START))
    return State(
        y=y0, f=dynamics(design, consts, y0), t=jnp.zeros((), dtype),
        step=jnp.zeros((), jnp.int32), foot=foot, armed=jnp.zeros((), bool),
        failure=failure.astype(jnp.int32), lowest_unarmed=foot[0], clearance=foot[0],
        clearance_time=jnp.zeros((), dtype), peak_speed=speed, peak_torque=torque,
    )


def _rk4(design: Design, consts: ChainConstants, state: State,
         config: Config) -> tuple[jax.Array, jax.Array]:
    """One RK4 step from ``state.y``; returns ``y1`` and ``f(y1)`` (controller live)."""
    h = jnp.asarray(config.dt, config.dtype)
    y0, k1 = state.y, state.f
    if config.control_hold is ControlHold.ZOH:
        held = generalized_forces(joint_torques(design, y0[:4], y0[4:]))
        stage = lambda y: dynamics(design, consts, y, held)  # noqa: E731
    else:
        stage = lambda y: dynamics(design, consts, y)  # noqa: E731
    k2 = stage(y0 + 0.5 * h * k1)
    k3 = stage(y0 + 0.5 * h * k2)
    k4 = stage(y0 + h * k3)
    y1 = y0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y1, dynamics(design, consts, y1)


@jax.named_scope("rk4_step")
def _step(design: Design, consts: ChainConstants, state: State, config: Config) -> State:
    """Advance one design by one RK4 step, handle events, freeze if already done."""
    h = jnp.asarray(config.dt, config.dtype)
    y0, f0 = state.y, state.f
    y1, f1 = _rk4(design, consts, state, config)
    finite = (jnp.all(jnp.isfinite(y1)) & jnp.all(jnp.isfinite(f1))
              & jnp.all(jnp.abs(y1[4:]) <= config.max_speed))
    y1 = jnp.where(finite, y1, y0)
    f1 = jnp.where(finite, f1, f0)
    foot1 = _foot_height_rate(design, y1)
    (p0, v0), (p1, v1) = state.foot, foot1

    # touchdown: first downward crossing of y_F = 0 once armed
    crossing = finite & state.armed & (p1 < 0.0)
    s_end = crossing_fraction(p0, v0, p1, v1, h, crossing)
    y_end = jnp.where(crossing, hermite_interpolate(y0, f0, y1, f1, s_end, h), y1)
    f_end = jnp.where(crossing, dynamics(design, consts, y_end), f1)
    t_end = state.t + s_end * h
    foot_end = _foot_height_rate(design, y_end)

    # extrema of the foot height inside the step, by the same cubic
    c = hermite_coefficients(p0, v0, p1, v1, h)
    rising = (v0 > 0.0) & (v1 <= 0.0)
    s_peak = extremum_fraction(p0, v0, p1, v1, h, rising)
    peak = jnp.where(rising & (s_peak <= s_end), hermite_value(c, s_peak), foot_end[0])
    falling = (v0 < 0.0) & (v1 >= 0.0)
    s_low = extremum_fraction(p0, v0, p1, v1, h, falling)
    low = jnp.where(falling, hermite_value(c, s_low), p1)
    peak_time = state.t + jnp.where(rising & (s_peak <= s_end), s_peak, s_end) * h
    higher = peak > state.clearance
    lowest_unarmed = jnp.where(state.armed, state.lowest_unarmed,
                               jnp.minimum(state.lowest_unarmed, low))

    # outcome, by priority
    x_foot = foot_position(design, y_end[:4])[0]
    hip_height = -jnp.cos(y_end[0])
    penetrated = (config.contact is Contact.STRICT) & ~state.armed & (
        lowest_unarmed < -config.penetration_tol)
    last = state.step + 1 >= config.n_steps
    failure = jnp.select(
        [~finite, crossing & (x_foot <= 0.0), crossing, hip_height <= 0.0, penetrated, last],
        [int(Failure.DIVERGED), int(Failure.LANDED_BEHIND), int(Failure.OK),
         int(Failure.FELL), int(Failure.IMMEDIATE_CONTACT), int(Failure.NO_TOUCHDOWN)],
        RUNNING,
    ).astype(jnp.int32)

    speed, torque = _peaks(design, y_end)
    new = State(
        y=y_end, f=f_end, t=jnp.where(finite, t_end, state.t), step=state.step + 1,
        foot=foot_end, armed=state.armed | (p1 > design.arm_height), failure=failure,
        lowest_unarmed=lowest_unarmed,
        clearance=jnp.where(higher, peak, state.clearance),
        clearance_time=jnp.where(higher, peak_time, state.clearance_time),
        peak_speed=jnp.maximum(state.peak_speed, speed),
        peak_torque=jnp.maximum(state.peak_torque, torque),
    )
    done = state.done
    return jax.tree.map(lambda old, nw: jnp.where(done, old, nw), state, new)


def integrate(design: Design, config: Config) -> tuple[State, State, Trajectory | None]:
    """Integrate one design's step from release to its end (or ``t_max``).

    Args:
        design: a single design (no batch axis), in ``config.dtype``.
        config: static settings.

    Returns:
        The release :class:`State`, the final one (at the interpolated touchdown for a
        successful step) and, if ``config.save_trajectory``, the :class:`Trajectory` of
        ``1 + n_blocks * block_size`` samples, else None.
    """
    consts = chain_constants(design)
    state0 = initial_state(design, consts, config)
    step = lambda s, _: (_step(design, consts, s, config), None)  # noqa: E731

    def block(state: State, _: Any) -> tuple[State, Any]:
        if not config.save_trajectory:
            return jax.lax.scan(step, state, None, length=config.block_size)[0], None

        def sample(s: State, _: Any) -> tuple[State, tuple[jax.Array, ...]]:
            s = _step(design, consts, s, config)
            return s, (s.t, s.y, s.step)

        return jax.lax.scan(sample, state, None, length=config.block_size)

    if config.early_exit and not config.save_trajectory:
        def cond(carry: tuple[State, jax.Array]) -> jax.Array:
            state, b = carry
            return ~state.done & (b < config.n_blocks)

        def body(carry: tuple[State, jax.Array]) -> tuple[State, jax.Array]:
            state, b = carry
            return block(state, None)[0], b + 1

        final, _ = jax.lax.while_loop(cond, body, (state0, jnp.zeros((), jnp.int32)))
        return state0, final, None

    blk = jax.checkpoint(block) if config.checkpoint else block
    final, samples = jax.lax.scan(blk, state0, None, length=config.n_blocks)
    if samples is None:
        return state0, final, None
    t, y, _ = (x.reshape(-1, *x.shape[2:]) for x in samples)
    t = jnp.concatenate([state0.t[None], t])
    y = jnp.concatenate([state0.y[None], y])
    end_index = jnp.argmax(t >= final.t)
    valid = jnp.arange(t.shape[0]) <= end_index
    return state0, final, Trajectory(t=t, q=y[:, :4], qd=y[:, 4:], valid=valid)
