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
        peaks: max |value| so far of the stance, rotator, flexure and knee joint speeds
            [rad/s] and the rotator and flexure torques [N m], (6,).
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
    peaks: jax.Array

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


def _channels(design: Design, y: jax.Array, f: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Quantities whose peak |value| is reported, and their time derivatives, (6,) each.

    Stance, rotator, flexure and knee joint speeds [rad/s], then the unsaturated rotator
    and flexure torques [N m] (their peaks are saturated afterwards).
    """
    q, qd, qdd = y[:4], y[4:], f[4:]
    speed = jnp.concatenate([qd[:1], qd[1:] - qd[:-1]])
    accel = jnp.concatenate([qdd[:1], qdd[1:] - qdd[:-1]])
    rotator, d_rotator = -design.k * q[3], -design.k * qd[3]
    flexure = -design.kp * (q[2] - q[1] - design.phi0) - design.kd * speed[2]
    d_flexure = -design.kp * speed[2] - design.kd * accel[2]
    values = jnp.concatenate([speed, jnp.stack([rotator, flexure])])
    rates = jnp.concatenate([accel, jnp.stack([d_rotator, d_flexure])])
    return values, rates


def _saturate(design: Design, peaks: jax.Array) -> jax.Array:
    limits = jnp.stack([design.tau_max_rotator, design.tau_max_flexure])
    return jnp.concatenate([peaks[:4], jnp.minimum(peaks[4:], limits)])


def initial_state(design: Design, consts: ChainConstants, config: Config) -> State:
    """The state at release: the solved start pose at rest."""
    dtype = config.dtype
    pose = start_pose(design)
    y0 = jnp.concatenate([pose.q, jnp.zeros(4, dtype)])
    f0 = dynamics(design, consts, y0)
    foot = _foot_height_rate(design, y0)
    values, _ = _channels(design, y0, f0)
    failure = jnp.where(pose.feasible, RUNNING, int(Failure.INFEASIBLE_START))
    return State(
        y=y0, f=f0, t=jnp.zeros((), dtype), step=jnp.zeros((), jnp.int32), foot=foot,
        armed=jnp.zeros((), bool), failure=failure.astype(jnp.int32),
        lowest_unarmed=foot[0], clearance=foot[0], clearance_time=jnp.zeros((), dtype),
        peaks=_saturate(design, jnp.abs(values)),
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
    (p0, v0), (p1, v1) = state.foot, _foot_height_rate(design, y1)
    foot = hermite_coefficients(p0, v0, p1, v1, h)

    # touchdown: first downward crossing of y_F = 0 once armed
    crossing = finite & state.armed & (p1 < 0.0)
    s_end = crossing_fraction(p0, v0, p1, v1, h, crossing)
    y_end = jnp.where(crossing, hermite_interpolate(y0, f0, y1, f1, s_end, h), y1)
    foot_end = jnp.where(crossing, jnp.stack([hermite_value(foot, s_end), v1]),
                         jnp.stack([p1, v1]))

    # extrema inside the step (s <= s_end), located on the same cubics
    rising = (v0 > 0.0) & (v1 <= 0.0)
    s_peak = extremum_fraction(p0, v0, p1, v1, h, rising)
    in_step = rising & (s_peak <= s_end)
    peak = jnp.where(in_step, hermite_value(foot, s_peak), foot_end[0])
    peak_time = state.t + jnp.where(in_step, s_peak, s_end) * h
    higher = peak > state.clearance
    falling = (v0 < 0.0) & (v1 >= 0.0)
    s_low = extremum_fraction(p0, v0, p1, v1, h, falling)
    low = jnp.where(falling, hermite_value(foot, s_low), p1)
    lowest_unarmed = jnp.where(state.armed, state.lowest_unarmed,
                               jnp.minimum(state.lowest_unarmed, low))
    c0, r0 = _channels(design, y0, f0)
    c1, r1 = _channels(design, y1, f1)
    turning = r0 * r1 < 0.0
    s_turn = extremum_fraction(c0, r0, c1, r1, h, turning)
    turn = jnp.where(turning & (s_turn <= s_end),
                     hermite_value(hermite_coefficients(c0, r0, c1, r1, h), s_turn), 0.0)
    at_end = hermite_value(hermite_coefficients(c0, r0, c1, r1, h), s_end)
    peaks = _saturate(design, jnp.maximum(jnp.abs(turn), jnp.abs(at_end)))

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

    new = State(
        y=y_end, f=f1, t=jnp.where(finite, state.t + s_end * h, state.t),
        step=state.step + 1, foot=foot_end, armed=state.armed | (p1 > design.arm_height),
        failure=failure, lowest_unarmed=lowest_unarmed,
        clearance=jnp.where(higher, peak, state.clearance),
        clearance_time=jnp.where(higher, peak_time, state.clearance_time),
        peaks=jnp.maximum(state.peaks, peaks),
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
