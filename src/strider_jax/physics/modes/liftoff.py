"""Lift-off contact mode (``contact="liftoff"``; ``docs/model.md``, lift-off section).

The swing foot starts on the ground and leaves it only once its normal force reaches zero.
The state is ``y = (q, qd, W_act, W_contact)`` (10,): the actuator and contact work are
integrated with the same RK4 for the energy balance. Each RK4 step keeps one contact phase
(:class:`~strider_jax.physics.contact.Phase`); a switch inside a step (lift-off, stick -> slide,
end of a slide) is located by interpolating the switch function over the step (as
touchdown), and the step ends there: the next one starts at the switch in the new phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from strider_jax.core.config import Config, ControlHold
from strider_jax.core.design import Design
from strider_jax.core.failure import Failure
from strider_jax.core.types import ChainConstants, ContactState, State
from strider_jax.physics.contact import Phase, contact_dynamics, slide_direction
from strider_jax.physics.control import (
    actuator_channels,
    generalized_forces,
    joint_torques,
    saturate_peaks,
)
from strider_jax.physics.hermite import crossing_fraction, hermite_coefficients, hermite_interpolate
from strider_jax.physics.model import foot_height_rate, foot_position
from strider_jax.physics.start import start_pose
from strider_jax.physics.stepper import freeze, is_finite, outcome, rk4, running_statistics

__all__ = ["REFINE_MARGIN", "MIN_STEP_FRACTION", "LiftoffEval", "liftoff_dynamics",
           "initial_state", "n_steps", "step"]


REFINE_MARGIN = 0.05
"""Slide margin ``(D_nn - mu s D_nt) / D_nn`` below which the liftoff RK4 step shrinks,
``h = dt max((margin / REFINE_MARGIN)^2, MIN_STEP_FRACTION)`` [-]. On the way to Painleve's
singularity the margin falls about linearly in time and the normal force ``~ 1 / margin``
grows without bound; with the square the force's relative change per step falls as the
margin does (in steps of ``dt`` it grew ~400-fold over the last 5 ms before a jam and the
energy balance broke by 3e-4; with this rule it holds to 6e-7, for ~50 extra steps)."""

MIN_STEP_FRACTION = 1.0 / 64.0
"""Smallest liftoff RK4 step, as a fraction of ``dt`` [-]."""


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class LiftoffEval:
    """One evaluation of the liftoff dynamics at a state ``y`` (10,).

    Attributes:
        f: ``dy/dt = (qd, qdd, Q . qd, lambda . v_F)``, (10,).
        signals: ``(lambda_t [N], lambda_n [N], v_x [m/s])``, (3,).
        a_x: foot acceleration along x, () [m/s^2].
        stick_force: the force that would hold the foot at rest, (2,) [N].
        phase: the phase used, () int32.
        slide_margin: ``(D_nn - mu s D_nt) / D_nn`` while sliding, else 1, () [-].
        consistent: False for an impossible slide (Painleve), () bool.
    """

    f: jax.Array
    signals: jax.Array
    a_x: jax.Array
    stick_force: jax.Array
    phase: jax.Array
    slide_margin: jax.Array
    consistent: jax.Array


def liftoff_dynamics(design: Design, consts: ChainConstants, config: Config, y: jax.Array,
                     phase: jax.Array, anchor: jax.Array, Q: jax.Array | None = None,
                     redecide: jax.Array | bool = False,
                     slip: jax.Array | bool = False) -> LiftoffEval:
    """The liftoff dynamics at ``y`` in ``phase`` (or a phase decided there).

    ``dy/dt = (qd, qdd, Q . qd, lambda . v_F)``: the last two are the actuator and contact
    power [W]. ``Q`` (4,) held, or the controller's if None; ``redecide`` and ``slip`` as
    in :func:`~strider_jax.physics.contact.contact_dynamics`.
    """
    q, qd = y[:4], y[4:8]
    if Q is None:
        Q = generalized_forces(joint_torques(design, q, qd))
    cd = contact_dynamics(design, consts, q, qd, Q, phase, anchor, config.baumgarte, redecide,
                          slip)
    power = jnp.stack([Q @ qd, cd.force @ cd.foot_velocity])
    return LiftoffEval(f=jnp.concatenate([qd, cd.qdd, power]),
                       signals=jnp.concatenate([cd.force, cd.foot_velocity[:1]]),
                       a_x=cd.foot_acceleration[0], stick_force=cd.stick_force,
                       phase=cd.phase, slide_margin=cd.slide_margin,
                       consistent=cd.consistent)


def initial_state(design: Design, consts: ChainConstants, config: Config) -> State:
    """The release state of liftoff mode: the start pose at rest, foot on the ground."""
    dtype = config.dtype
    pose = start_pose(design)
    y0 = jnp.concatenate([pose.q, jnp.zeros(6, dtype)])
    anchor = foot_position(design, pose.q)[0]
    ev = liftoff_dynamics(design, consts, config, y0, jnp.asarray(int(Phase.STICK)), anchor,
                          redecide=True)
    foot = foot_height_rate(design, y0[:4], y0[4:8])
    values, _ = actuator_channels(design, y0[:4], y0[4:8], ev.f[4:8])
    # a non-finite start (a NaN or inf input) diverged before the contact test can decide
    finite = jnp.all(jnp.isfinite(y0)) & jnp.all(jnp.isfinite(ev.f))
    failure = outcome([(~pose.feasible, Failure.INFEASIBLE_START),
                       (~finite, Failure.DIVERGED),
                       (~ev.consistent, Failure.NO_LIFTOFF)])
    zero = jnp.zeros((), dtype)
    contact = ContactState(phase=ev.phase, anchor=anchor, signals=ev.signals, a_x=ev.a_x,
                           liftoff_time=zero, slide_distance=zero,
                           slide_margin=ev.slide_margin)
    return State(
        y=y0, f=ev.f, t=zero, step=jnp.zeros((), jnp.int32), foot=foot,
        armed=jnp.zeros((), bool), failure=failure,
        lowest_unarmed=foot[0], clearance=foot[0], clearance_time=zero,
        peaks=saturate_peaks(design, jnp.abs(values)), contact=contact,
    )


def n_steps(config: Config) -> int:
    """The most RK4 steps of a design: the window's plus ``config.switch_steps`` spare ones
    (a step that meets a contact switch ends there, and a slide near Painleve's singularity
    takes shorter steps)."""
    return config.window_steps + config.switch_steps


def _in_phase(design: Design, consts: ChainConstants, state: State, config: Config,
              h: jax.Array) -> tuple[jax.Array, jax.Array, LiftoffEval, jax.Array, jax.Array,
                                     jax.Array]:
    """One RK4 step of ``h`` in the state's contact phase: ``(y1, f1, e1, consistent,
    finite, sig_mid)``, with ``y1``, ``f1`` kept at the start where the step is not finite
    and ``sig_mid`` the contact signals at the step's middle (cubic Hermite of the state)."""
    contact = state.contact
    y0, f0 = state.y, state.f
    held = None
    if config.control_hold is ControlHold.ZOH:
        held = generalized_forces(joint_torques(design, y0[:4], y0[4:8]))

    def stage(y: jax.Array) -> tuple[jax.Array, LiftoffEval]:
        ev = liftoff_dynamics(design, consts, config, y, contact.phase, contact.anchor, held)
        return ev.f, ev

    y1, (e2, e3, e4) = rk4(stage, y0, f0, h)
    e1 = liftoff_dynamics(design, consts, config, y1, contact.phase, contact.anchor)
    consistent = e2.consistent & e3.consistent & e4.consistent & e1.consistent
    finite = is_finite(y1, e1.f, config.max_speed) & consistent
    y1 = jnp.where(finite, y1, y0)
    f1 = jnp.where(finite, e1.f, f0)
    y_mid = hermite_interpolate(y0, f0, y1, f1, 0.5, h)
    sig_mid = liftoff_dynamics(design, consts, config, y_mid, contact.phase, contact.anchor,
                               held).signals
    return y1, f1, e1, consistent, finite, jnp.where(finite, sig_mid, contact.signals)


def _first_switch(design: Design, state: State, config: Config, h: jax.Array,
                  finite: jax.Array, e1: LiftoffEval, sig_mid: jax.Array,
                  foot1: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
    """``(s_end, first)``: the step fraction of the first switch (1 if none) and which
    switch function crossed first, (6,) bool: lift-off, slip backward, slip forward, end of
    slide, touchdown, return to the ground before arming."""
    contact = state.contact
    in_contact = contact.phase != int(Phase.FREE)
    sliding = contact.phase >= int(Phase.SLIDE_FORWARD)
    s_dir = slide_direction(contact.phase)
    mu = design.mu
    (p0, v0), (p1, v1) = state.foot, foot1
    tol = config.resolved_penetration_tol
    sig0, sig1 = contact.signals, jnp.where(finite, e1.signals, contact.signals)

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
    dg0 = jnp.concatenate([slope0, jnp.stack([s_dir * contact.a_x, v0, v0])])
    g1 = jnp.concatenate([q1, jnp.stack([s_dir * sig1[2], p1, p1 + tol])])
    dg1 = jnp.concatenate([slope1, jnp.stack([s_dir * e1.a_x, v1, v1])])
    sticking = contact.phase == int(Phase.STICK)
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
    return s_end, first


@jax.named_scope("rk4_step_liftoff")
def step(design: Design, consts: ChainConstants, state: State, config: Config) -> State:
    """One RK4 step of liftoff mode in the current contact phase, ending at a switch.

    Switch functions, each falling through zero: ``lambda_n`` (lift-off) and
    ``mu lambda_n -+ lambda_t`` (slip through either face of the friction cone; each face is
    smooth, their minimum is not) on the quadratic through their values at the step's
    start, middle (at the cubic Hermite of the state, O(h^4)) and end (the accelerations are
    continuous at these switches, so the state error is second order in the time error);
    the slip velocity ``s v_x`` (a slide stops), the foot height (touchdown once armed) and
    ``y_F + penetration_tol`` (a return to the ground before arming) on the cubic Hermites
    of their values and exact rates (``a_x``, ``v_y``) at both ends (:func:`_first_switch`).
    """
    dtype = config.dtype
    dt = jnp.asarray(config.dt, dtype)
    contact = state.contact
    # near Painleve's singularity the normal force ~ 1 / slide_margin grows fast: the step
    # shrinks with the square of the margin
    refine = jnp.clip((contact.slide_margin / REFINE_MARGIN) ** 2, MIN_STEP_FRACTION, 1.0)
    h = jnp.minimum(dt * refine, jnp.asarray(config.t_max, dtype) - state.t)
    y0, f0 = state.y, state.f
    y1, f1, e1, consistent, finite, sig_mid = _in_phase(design, consts, state, config, h)
    in_contact = contact.phase != int(Phase.FREE)
    sliding = contact.phase >= int(Phase.SLIDE_FORWARD)
    s_dir = slide_direction(contact.phase)
    p1, v1 = foot_height_rate(design, y1[:4], y1[4:8])
    s_end, first = _first_switch(design, state, config, h, finite, e1, sig_mid, (p1, v1))
    lift, slip_back, slip_fwd, stop, touch, back = first
    slip = slip_back | slip_fwd
    switch = lift | slip | stop
    y_end = jnp.where(jnp.any(first), hermite_interpolate(y0, f0, y1, f1, s_end, h), y1)
    t_end = state.t + s_end * h

    # the phase after the step and the derivatives there (first-same-as-last)
    x_end = foot_position(design, y_end[:4])[0]
    hint = jnp.select([lift, slip_back, slip_fwd],
                      [int(Phase.FREE), int(Phase.SLIDE_BACKWARD), int(Phase.SLIDE_FORWARD)],
                      contact.phase)
    anchor = jnp.where(switch, x_end, contact.anchor)
    e_end = liftoff_dynamics(design, consts, config, y_end, hint, anchor, redecide=stop,
                             slip=slip)
    jam = switch & ~e_end.consistent

    foot_end = foot_height_rate(design, y_end[:4], y_end[4:8])
    stats = running_statistics(design, state, y0[:8], f0[:8], y1[:8], f1[:8], (p1, v1),
                               foot_end[0], s_end, h)
    # on the ground the foot's height is zero by the constraint, up to drift (~1e-12 m):
    # the clearance counts the flight only (an arg-max over drift would be rounding noise)
    stats["clearance"] = jnp.where(in_contact, state.clearance, stats["clearance"])
    stats["clearance_time"] = jnp.where(in_contact, state.clearance_time,
                                        stats["clearance_time"])
    x0 = foot_position(design, y0[:4])[0]
    slid = jnp.where(sliding & finite, s_dir * (x_end - x0), 0.0)

    # outcome, by priority; a slide that has no solution (Painleve) jams the foot
    hip_height = -jnp.cos(y_end[0])
    last = (t_end >= config.t_max - 1e-3 * config.dt) | (state.step + 1 >= n_steps(config))
    lifted = e_end.phase == int(Phase.FREE)
    failure = outcome([
        (sliding & ~consistent, Failure.NO_LIFTOFF),
        (~finite, Failure.DIVERGED),
        (touch & (x_end <= 0.0), Failure.LANDED_BEHIND),
        (touch, Failure.OK),
        (hip_height <= 0.0, Failure.FELL),
        (back, Failure.IMMEDIATE_CONTACT),
        (jam, Failure.NO_LIFTOFF),
        (last & ~lifted, Failure.NO_LIFTOFF),
        (last, Failure.NO_TOUCHDOWN),
    ])

    # a jammed foot is reported at rest with the force that would hold it there
    jammed = jnp.concatenate([e_end.stick_force, e_end.signals[2:]])
    contact_end = ContactState(
        phase=jnp.where(jam, int(Phase.STICK), e_end.phase), anchor=anchor,
        signals=jnp.where(jam, jammed, e_end.signals), a_x=jnp.where(jam, e1.a_x, e_end.a_x),
        liftoff_time=jnp.where(in_contact & finite, t_end, contact.liftoff_time),
        slide_distance=contact.slide_distance + slid, slide_margin=e_end.slide_margin,
    )
    new = State(
        y=y_end, f=jnp.where(jam, f1, e_end.f), t=jnp.where(finite, t_end, state.t),
        step=state.step + 1,
        foot=foot_end, armed=state.armed | (~in_contact & (foot_end[0] > design.arm_height)),
        failure=failure, contact=contact_end, **stats,
    )
    return freeze(state.done, state, new)
