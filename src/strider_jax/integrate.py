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

``contact="liftoff"`` (``docs/model.md``, lift-off section) takes its own step function, chosen in
Python from the static config, so the other modes compile exactly as before. Its state is
``y = (q, qd, W_act, W_contact)`` (10,): the actuator and contact work are integrated with
the same RK4 for the energy balance. Each RK4 step keeps one contact phase
(:class:`~strider_jax.contact.Phase`); a switch inside a step (lift-off, stick -> slide,
end of a slide) is located by interpolating the switch function over the step (as
touchdown), and the step ends there: the next one starts at the switch in the new phase.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from strider_jax.config import Config, Contact, ControlHold
from strider_jax.contact import Phase, contact_dynamics, slide_direction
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

__all__ = ["State", "ContactState", "Trajectory", "integrate", "initial_state", "dynamics"]

RUNNING = -1


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ContactState:
    """Bookkeeping of the swing foot's ground contact (``contact="liftoff"`` only).

    Attributes:
        phase: :class:`~strider_jax.contact.Phase` code, () int32.
        anchor: x of the sticking point (valid in STICK), () [m].
        signals: ``(lambda_t, lambda_n, v_x)`` at ``y`` in ``phase``, (3,) [N, N, m/s].
        a_x: the foot's acceleration along x at ``y`` in ``phase``, () [m/s^2].
        liftoff_time: time the normal force reached zero; while the foot is on the
            ground, the time reached so far, () [s].
        slide_distance: path length the foot slid along the ground, () [m].
        slide_margin: ``(D_nn - mu s D_nt) / D_nn`` at ``y`` while sliding, else 1: how far
            the slide is from Painleve's singularity (0), () [-].
    """

    phase: jax.Array
    anchor: jax.Array
    signals: jax.Array
    a_x: jax.Array
    liftoff_time: jax.Array
    slide_distance: jax.Array
    slide_margin: jax.Array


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
        contact: the liftoff contact's :class:`ContactState`, None in the other modes
            (where ``y`` is (8,); in liftoff mode ``y`` also holds the actuator and contact
            work ``(W_act, W_contact)`` [J] and is (10,)).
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
    # liftoff contact (None in the other modes)
    contact: ContactState | None = None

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
        contact_force: ground force on the swing foot ``(tangential F_x, normal F_y)``,
            (N, 2) [N]; zero once the foot is in the air (always zero outside liftoff mode).
        contact_phase: :class:`~strider_jax.contact.Phase` code of each sample, (N,) int32
            (always FREE outside liftoff mode).
        work: work done since release by the actuators and by the ground contact
            (friction), ``(W_act, W_contact)``, (N, 2) [J]; liftoff mode only, else None.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    valid: jax.Array
    contact_force: jax.Array | None = None
    contact_phase: jax.Array | None = None
    work: jax.Array | None = None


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


def _running_statistics(design: Design, state: State, y0: jax.Array, f0: jax.Array,
                        y1: jax.Array, f1: jax.Array, foot1: tuple[jax.Array, jax.Array],
                        foot_end: jax.Array, s_end: jax.Array,
                        h: jax.Array) -> dict[str, jax.Array]:
    """The step's running statistics updated over ``[t, t + s_end h]`` of one RK4 step.

    Extrema inside the step are located on the cubic Hermites through its ends: the foot
    height ``y_F`` (from ``state.foot`` to ``foot1``) for the clearance peak and, before
    arming, the lowest point; the actuator channels (:func:`_channels`) for the peak speeds
    and torques.

    Args:
        y0, f0, y1, f1: the joint state (8,) and its derivative at the step's ends.
        foot1: foot height and its rate at ``y1``, :func:`_foot_height_rate` [m, m/s].
        foot_end: foot height at ``s_end`` [m], ().
        s_end: fraction of the step taken (1, or earlier at an event), ().
        h: step size [s].

    Returns:
        ``{"lowest_unarmed", "clearance", "clearance_time", "peaks"}``: the new values of
        those :class:`State` fields.
    """
    (p0, v0), (p1, v1) = state.foot, foot1
    foot = hermite_coefficients(p0, v0, p1, v1, h)
    rising = (v0 > 0.0) & (v1 <= 0.0)
    s_peak = extremum_fraction(p0, v0, p1, v1, h, rising)
    in_step = rising & (s_peak <= s_end)
    peak = jnp.where(in_step, hermite_value(foot, s_peak), foot_end)
    peak_time = state.t + jnp.where(in_step, s_peak, s_end) * h
    higher = peak > state.clearance
    falling = (v0 < 0.0) & (v1 >= 0.0)
    s_low = extremum_fraction(p0, v0, p1, v1, h, falling)
    low = jnp.where(falling & (s_low <= s_end), hermite_value(foot, s_low), foot_end)
    c0, r0 = _channels(design, y0, f0)
    c1, r1 = _channels(design, y1, f1)
    turning = r0 * r1 < 0.0
    s_turn = extremum_fraction(c0, r0, c1, r1, h, turning)
    cubic = hermite_coefficients(c0, r0, c1, r1, h)
    turn = jnp.where(turning & (s_turn <= s_end), hermite_value(cubic, s_turn), 0.0)
    peaks = _saturate(design, jnp.maximum(jnp.abs(turn), jnp.abs(hermite_value(cubic, s_end))))
    return {
        "lowest_unarmed": jnp.where(state.armed, state.lowest_unarmed,
                                    jnp.minimum(state.lowest_unarmed, low)),
        "clearance": jnp.where(higher, peak, state.clearance),
        "clearance_time": jnp.where(higher, peak_time, state.clearance_time),
        "peaks": jnp.maximum(state.peaks, peaks),
    }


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

    stats = _running_statistics(design, state, y0, f0, y1, f1, (p1, v1), foot_end[0], s_end,
                                h)

    # outcome, by priority
    x_foot = foot_position(design, y_end[:4])[0]
    hip_height = -jnp.cos(y_end[0])
    penetrated = (config.contact is Contact.STRICT) & ~state.armed & (
        stats["lowest_unarmed"] < -config.penetration_tol)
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
        failure=failure, **stats,
    )
    done = state.done
    return jax.tree.map(lambda old, nw: jnp.where(done, old, nw), state, new)


# --------------------------------------------------------------------------- liftoff contact


REFINE_MARGIN = 0.05
"""Slide margin ``(D_nn - mu s D_nt) / D_nn`` below which the liftoff RK4 step shrinks,
``h = dt max((margin / REFINE_MARGIN)^2, MIN_STEP_FRACTION)`` [-]. On the way to Painleve's
singularity the margin falls about linearly in time and the normal force ``~ 1 / margin``
grows without bound; with the square the force's relative change per step falls as the
margin does (in steps of ``dt`` it grew ~400-fold over the last 5 ms before a jam and the
energy balance broke by 3e-4; with this rule it holds to 6e-7, for ~50 extra steps)."""

MIN_STEP_FRACTION = 1.0 / 64.0
"""Smallest liftoff RK4 step, as a fraction of ``dt`` [-]."""


class _Eval(NamedTuple):
    """One evaluation of the liftoff dynamics at a state ``y`` (10,)."""

    f: jax.Array  # dy/dt = (qd, qdd, Q . qd, lambda . v_F), (10,)
    signals: jax.Array  # (lambda_t [N], lambda_n [N], v_x [m/s]), (3,)
    a_x: jax.Array  # foot acceleration along x [m/s^2], ()
    stick_force: jax.Array  # the force that would hold the foot at rest [N], (2,)
    phase: jax.Array  # the phase used, () int32
    slide_margin: jax.Array  # (D_nn - mu s D_nt) / D_nn while sliding, else 1, ()
    consistent: jax.Array  # False for an impossible slide (Painleve), () bool


def _liftoff_eval(design: Design, consts: ChainConstants, config: Config, y: jax.Array,
                  phase: jax.Array, anchor: jax.Array, Q: jax.Array | None = None,
                  redecide: jax.Array | bool = False, slip: jax.Array | bool = False) -> _Eval:
    """The liftoff dynamics at ``y`` in ``phase`` (or a phase decided there).

    ``dy/dt = (qd, qdd, Q . qd, lambda . v_F)``: the last two are the actuator and contact
    power [W]. ``Q`` (4,) held, or the controller's if None; ``redecide`` and ``slip`` as
    in :func:`~strider_jax.contact.contact_dynamics`.
    """
    q, qd = y[:4], y[4:8]
    if Q is None:
        Q = generalized_forces(joint_torques(design, q, qd))
    cd = contact_dynamics(design, consts, q, qd, Q, phase, anchor, config.baumgarte, redecide,
                          slip)
    power = jnp.stack([Q @ qd, cd.force @ cd.foot_velocity])
    return _Eval(f=jnp.concatenate([qd, cd.qdd, power]),
                 signals=jnp.concatenate([cd.force, cd.foot_velocity[:1]]),
                 a_x=cd.foot_acceleration[0], stick_force=cd.stick_force, phase=cd.phase,
                 slide_margin=cd.slide_margin, consistent=cd.consistent)


def _initial_state_liftoff(design: Design, consts: ChainConstants, config: Config) -> State:
    """The release state of liftoff mode: the start pose at rest, foot on the ground."""
    dtype = config.dtype
    pose = start_pose(design)
    y0 = jnp.concatenate([pose.q, jnp.zeros(6, dtype)])
    anchor = foot_position(design, pose.q)[0]
    ev = _liftoff_eval(design, consts, config, y0, jnp.asarray(int(Phase.STICK)), anchor,
                       redecide=True)
    foot = _foot_height_rate(design, y0[:8])
    values, _ = _channels(design, y0[:8], ev.f[:8])
    failure = jnp.select([~pose.feasible, ~ev.consistent],
                         [int(Failure.INFEASIBLE_START), int(Failure.NO_LIFTOFF)], RUNNING)
    zero = jnp.zeros((), dtype)
    contact = ContactState(phase=ev.phase, anchor=anchor, signals=ev.signals, a_x=ev.a_x,
                           liftoff_time=zero, slide_distance=zero,
                           slide_margin=ev.slide_margin)
    return State(
        y=y0, f=ev.f, t=zero, step=jnp.zeros((), jnp.int32), foot=foot,
        armed=jnp.zeros((), bool), failure=failure.astype(jnp.int32),
        lowest_unarmed=foot[0], clearance=foot[0], clearance_time=zero,
        peaks=_saturate(design, jnp.abs(values)), contact=contact,
    )


@jax.named_scope("rk4_step_liftoff")
def _step_liftoff(design: Design, consts: ChainConstants, state: State,
                  config: Config) -> State:
    """One RK4 step of liftoff mode in the current contact phase, ending at a switch.

    Switch functions, each falling through zero: ``lambda_n`` (lift-off) and
    ``mu lambda_n -+ lambda_t`` (slip through either face of the friction cone; each face is
    smooth, their minimum is not) on the quadratic through their values at the step's
    start, middle (at the cubic Hermite of the state, O(h^4)) and end (the accelerations are
    continuous at these switches, so the state error is second order in the time error);
    the slip velocity ``s v_x`` (a slide stops), the foot height (touchdown once armed) and
    ``y_F + penetration_tol`` (a return to the ground before arming) on the cubic Hermites
    of their values and exact rates (``a_x``, ``v_y``) at both ends.
    """
    dtype = config.dtype
    dt = jnp.asarray(config.dt, dtype)
    c = state.contact
    # near Painleve's singularity the normal force ~ 1 / slide_margin grows fast: the step
    # shrinks with the square of the margin
    refine = jnp.clip((c.slide_margin / REFINE_MARGIN) ** 2, MIN_STEP_FRACTION, 1.0)
    h = jnp.minimum(dt * refine, jnp.asarray(config.t_max, dtype) - state.t)
    y0, f0 = state.y, state.f
    held = None
    if config.control_hold is ControlHold.ZOH:
        held = generalized_forces(joint_torques(design, y0[:4], y0[4:8]))

    def stage(y: jax.Array) -> _Eval:
        return _liftoff_eval(design, consts, config, y, c.phase, c.anchor, held)

    e2 = stage(y0 + 0.5 * h * f0)
    e3 = stage(y0 + 0.5 * h * e2.f)
    e4 = stage(y0 + h * e3.f)
    y1 = y0 + (h / 6.0) * (f0 + 2.0 * e2.f + 2.0 * e3.f + e4.f)
    e1 = _liftoff_eval(design, consts, config, y1, c.phase, c.anchor)
    consistent = e2.consistent & e3.consistent & e4.consistent & e1.consistent
    finite = (jnp.all(jnp.isfinite(y1)) & jnp.all(jnp.isfinite(e1.f)) & consistent
              & jnp.all(jnp.abs(y1[4:8]) <= config.max_speed))
    y1 = jnp.where(finite, y1, y0)
    f1 = jnp.where(finite, e1.f, f0)
    sig0, sig1 = c.signals, jnp.where(finite, e1.signals, c.signals)
    y_mid = hermite_interpolate(y0, f0, y1, f1, 0.5, h)
    sig_mid = _liftoff_eval(design, consts, config, y_mid, c.phase, c.anchor, held).signals
    sig_mid = jnp.where(finite, sig_mid, c.signals)

    in_contact = c.phase != int(Phase.FREE)
    sliding = c.phase >= int(Phase.SLIDE_FORWARD)
    s_dir = slide_direction(c.phase)
    mu = design.mu
    (p0, v0), (p1, v1) = state.foot, _foot_height_rate(design, y1[:8])
    tol = config.penetration_tol

    # switch functions g (start value, start rate, end value, end rate), one row each:
    # lift-off, slip backward and slip forward (the two faces of the friction cone, each
    # smooth), end of slide, touchdown, return to the ground before arming
    def forces(sig: jax.Array) -> jax.Array:
        return jnp.stack([sig[1], mu * sig[1] - sig[0], mu * sig[1] + sig[0]])

    inv_h = 1.0 / jnp.where(h > 0.0, h, 1.0)
    q0, qm, q1 = forces(sig0), forces(sig_mid), forces(sig1)
    # the quadratic through (0, q0), (1/2, qm), (1, q1) as a Hermite with no cubic term
    slope0, slope1 = (4.0 * qm - 3.0 * q0 - q1) * inv_h, (q0 - 4.0 * qm + 3.0 * q1) * inv_h
    g0 = jnp.concatenate([q0, jnp.stack([s_dir * sig0[2], p0, p0 + tol])])
    dg0 = jnp.concatenate([slope0, jnp.stack([s_dir * c.a_x, v0, v0])])
    g1 = jnp.concatenate([q1, jnp.stack([s_dir * sig1[2], p1, p1 + tol])])
    dg1 = jnp.concatenate([slope1, jnp.stack([s_dir * e1.a_x, v1, v1])])
    sticking = c.phase == int(Phase.STICK)
    active = finite & jnp.stack([in_contact, sticking, sticking, sliding,
                                 ~in_contact & state.armed, ~in_contact & ~state.armed])
    hit = active & (g1 < 0.0)
    # the phase in force was chosen with g >= 0, so the start value is clipped (rounding);
    # a function that starts at zero (a slide from rest: s v_x = 0) crosses where the cubic
    # divided by s does: p(s) = s q(s), q(s) = c1 + c2 s + c3 s^2, as a Hermite of degree 2
    g0 = jnp.maximum(g0, 0.0)
    _, c1, c2, c3 = hermite_coefficients(g0, dg0, g1, dg1, h)
    at_zero = g0 <= 0.0
    frac = crossing_fraction(jnp.where(at_zero, c1, g0), jnp.where(at_zero, c2 * inv_h, dg0),
                             jnp.where(at_zero, c1 + c2 + c3, g1),
                             jnp.where(at_zero, (c2 + 2.0 * c3) * inv_h, dg1), h, hit)
    s_end = jnp.min(frac)
    first = hit & (frac <= s_end) & (jnp.cumsum(hit & (frac <= s_end)) == 1)
    lift, slip_back, slip_fwd, stop, touch, back = first
    slip = slip_back | slip_fwd
    switch = lift | slip | stop
    y_end = jnp.where(jnp.any(first), hermite_interpolate(y0, f0, y1, f1, s_end, h), y1)
    t_end = state.t + s_end * h

    # the phase after the step and the derivatives there (first-same-as-last)
    x_end = foot_position(design, y_end[:4])[0]
    hint = jnp.select([lift, slip_back, slip_fwd],
                      [int(Phase.FREE), int(Phase.SLIDE_BACKWARD), int(Phase.SLIDE_FORWARD)],
                      c.phase)
    anchor = jnp.where(switch, x_end, c.anchor)
    e_end = _liftoff_eval(design, consts, config, y_end, hint, anchor, redecide=stop, slip=slip)
    jam = switch & ~e_end.consistent

    foot_end = _foot_height_rate(design, y_end[:8])
    stats = _running_statistics(design, state, y0[:8], f0[:8], y1[:8], f1[:8], (p1, v1),
                                foot_end[0], s_end, h)
    x0 = foot_position(design, y0[:4])[0]
    slid = jnp.where(sliding & finite, s_dir * (x_end - x0), 0.0)

    # outcome, by priority; a slide that has no solution (Painleve) jams the foot
    hip_height = -jnp.cos(y_end[0])
    last = (t_end >= config.t_max - 1e-3 * config.dt) | (state.step + 1 >= config.n_steps)
    lifted = e_end.phase == int(Phase.FREE)
    failure = jnp.select(
        [sliding & ~consistent, ~finite, touch & (x_end <= 0.0), touch, hip_height <= 0.0,
         back, jam, last & ~lifted, last],
        [int(Failure.NO_LIFTOFF), int(Failure.DIVERGED), int(Failure.LANDED_BEHIND),
         int(Failure.OK), int(Failure.FELL), int(Failure.IMMEDIATE_CONTACT),
         int(Failure.NO_LIFTOFF), int(Failure.NO_LIFTOFF), int(Failure.NO_TOUCHDOWN)],
        RUNNING,
    ).astype(jnp.int32)

    # a jammed foot is reported at rest with the force that would hold it there
    jammed = jnp.concatenate([e_end.stick_force, e_end.signals[2:]])
    contact = ContactState(
        phase=jnp.where(jam, int(Phase.STICK), e_end.phase), anchor=anchor,
        signals=jnp.where(jam, jammed, e_end.signals), a_x=jnp.where(jam, e1.a_x, e_end.a_x),
        liftoff_time=jnp.where(in_contact & finite, t_end, c.liftoff_time),
        slide_distance=c.slide_distance + slid, slide_margin=e_end.slide_margin,
    )
    new = State(
        y=y_end, f=jnp.where(jam, f1, e_end.f), t=jnp.where(finite, t_end, state.t),
        step=state.step + 1,
        foot=foot_end, armed=state.armed | (~in_contact & (foot_end[0] > design.arm_height)),
        failure=failure, contact=contact, **stats,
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
    liftoff = config.contact is Contact.LIFTOFF
    if liftoff:
        state0 = _initial_state_liftoff(design, consts, config)
        step_fn = _step_liftoff
    else:
        state0 = initial_state(design, consts, config)
        step_fn = _step
    step = lambda s, _: (step_fn(design, consts, s, config), None)  # noqa: E731

    def block(state: State, _: Any) -> tuple[State, Any]:
        if not config.save_trajectory:
            return jax.lax.scan(step, state, None, length=config.block_size)[0], None

        def sample(s: State, _: Any) -> tuple[State, tuple[jax.Array, ...]]:
            s = step_fn(design, consts, s, config)
            extra = (s.contact.phase, s.contact.signals[:2]) if liftoff else ()
            return s, (s.t, s.y, s.step, *extra)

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
    samples = [x.reshape(-1, *x.shape[2:]) for x in samples]
    t, y = samples[0], samples[1]
    t = jnp.concatenate([state0.t[None], t])
    y = jnp.concatenate([state0.y[None], y])
    end_index = jnp.argmax(t >= final.t)
    valid = jnp.arange(t.shape[0]) <= end_index
    if liftoff:
        phase = jnp.concatenate([state0.contact.phase[None], samples[3]])
        force = jnp.concatenate([state0.contact.signals[None, :2], samples[4]])
        return state0, final, Trajectory(t=t, q=y[:, :4], qd=y[:, 4:8], valid=valid,
                                         contact_force=force, contact_phase=phase,
                                         work=y[:, 8:])
    n = t.shape[0]
    return state0, final, Trajectory(t=t, q=y[:, :4], qd=y[:, 4:], valid=valid,
                                     contact_force=jnp.zeros((n, 2), y.dtype),
                                     contact_phase=jnp.zeros(n, jnp.int32))
