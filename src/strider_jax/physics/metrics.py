"""Per-step metrics: what the paper reports and scores, computed from the final state.

All metrics are SI except where the name says otherwise (``_deg``, ``_rpm``). For a
failed step they are evaluated at the frozen final state (not a step); a non-finite value
of a failed step (a NaN or inf design input, a diverged state) is reported as 0, a
non-finite margin as ``-FAILED_MARGIN``, so a failed design never carries NaN metrics.
:class:`~strider_jax.core.types.StepResult` and :data:`~strider_jax.core.types.METRIC_NAMES` live
in :mod:`strider_jax.core.types` (re-exported here).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from strider_jax.core.config import Config
from strider_jax.core.design import Design, breaks_a_rule
from strider_jax.core.failure import Failure
from strider_jax.core.names import MARGIN_NAMES, METRIC_NAMES
from strider_jax.core.types import State, StepResult
from strider_jax.physics.cost import cost_terms, total_cost
from strider_jax.physics.model import com_position, foot_position, foot_velocity
from strider_jax.physics.start import release_margin

__all__ = ["StepResult", "METRIC_NAMES", "MARGIN_NAMES", "FAILED_MARGIN", "step_result"]

_RPM = 60.0 / (2.0 * jnp.pi)

FAILED_MARGIN = 1e-9
"""A failed step's covering margin is at most ``-FAILED_MARGIN`` (in its own unit)."""

# the margin that covers each failure code (it is <= -FAILED_MARGIN for that code)
_COVERS: dict[str, tuple[Failure, ...]] = {
    "margin_release": (Failure.INFEASIBLE_START,),
    "margin_floor": (Failure.IMMEDIATE_CONTACT,),
    "margin_clearance": (Failure.NO_LIFTOFF,),
    "margin_ahead": (Failure.LANDED_BEHIND,),
    "margin_fall": (Failure.FELL,),
    "margin_time": (Failure.NO_TOUCHDOWN, Failure.DIVERGED),
}


def _margins(design: Design, final: State, config: Config, step_time: jax.Array,
             x_foot: jax.Array, hip_height: jax.Array,
             end_lean_deg: jax.Array) -> dict[str, jax.Array]:
    """The signed margins of one step (docs/model.md, *Valid step*), each () and finite.

    Without a release pose every step margin equals ``margin_release`` (negative): the step
    it would measure does not exist.
    """
    raw = {
        "margin_release": release_margin(design),
        "margin_floor": config.resolved_penetration_tol + final.lowest_unarmed,
        "margin_clearance": final.clearance - design.min_clearance,
        "margin_ahead": x_foot,
        "margin_upright": design.max_end_lean_deg - jnp.abs(end_lean_deg),
        "margin_fall": hip_height,
        "margin_time": config.t_max - step_time,
    }
    out = {}
    for name, value in raw.items():
        covered = jnp.zeros((), bool)
        for code in _COVERS.get(name, ()):
            covered = covered | (final.failure == int(code))
        out[name] = jnp.where(covered, jnp.minimum(value, -FAILED_MARGIN), value)
    started = final.failure != int(Failure.INFEASIBLE_START)
    release = out["margin_release"]
    return {name: value if name == "margin_release" else jnp.where(started, value, release)
            for name, value in out.items()}


def _finite_if(failed: jax.Array, value: jax.Array, fill: float) -> jax.Array:
    """``fill`` where ``failed`` and ``value`` is not finite, else ``value`` (bit for bit)."""
    return jnp.where(failed & ~jnp.isfinite(value), fill, value)


def input_failure(design: Design, failure: jax.Array) -> jax.Array:
    """``failure``, or :attr:`Failure.DIVERGED` where the step succeeded but the design
    breaks a rule of :func:`~strider_jax.core.design.validate_design`
    (:func:`~strider_jax.core.design.breaks_a_rule`: a value out of its range, NaN, inf
    where not allowed, a CG off its link).

    The host rejects such a design before compiling; under the user's own ``jit`` it gets
    this code (docs/model.md, *Failure codes*), so a NaN weight or ``mu = -1`` never gives
    a valid step.
    """
    return jnp.where((failure == int(Failure.OK)) & breaks_a_rule(design),
                     int(Failure.DIVERGED), failure).astype(failure.dtype)


def late_failure(failure: jax.Array, t: jax.Array, config: Config) -> jax.Array:
    """``failure``, or :attr:`Failure.NO_TOUCHDOWN` where the step succeeded after
    ``t_max``. The free modes run whole steps of ``dt``
    (:attr:`~strider_jax.core.config.Config.window_steps`): where ``t_max`` is not a whole
    number of them the last step ends after it (a touchdown at 0.6176 s was ``ok`` at
    ``t_max = 0.6175``; the lift-off mode cuts its last step). Where it is, the window
    ends at ``t_max`` and nothing changes. ``t`` is a sum of steps, so "after" allows its
    rounding (``n eps t_max``, more than a step in fp32 at a small ``dt``) and ``1e-3 dt``.
    """
    n = config.window_steps
    if abs(n * config.dt - config.t_max) <= 1e-9 * config.t_max:
        return failure
    slack = 1e-3 * config.dt + n * float(jnp.finfo(t.dtype).eps) * config.t_max
    late = t > config.t_max + slack
    return jnp.where((failure == int(Failure.OK)) & late, int(Failure.NO_TOUCHDOWN),
                     failure).astype(failure.dtype)


@jax.named_scope("step_result")
def step_result(design: Design, start: State, final: State, config: Config) -> StepResult:
    """Metrics and cost of one design from its release and final states."""
    q0, q1, qd1 = start.y[:4], final.y[:4], final.y[4:8]
    foot0 = foot_position(design, q0)
    foot1 = foot_position(design, q1)
    v_foot = foot_velocity(design, q1, qd1)
    l1 = design.length[0]
    hip0, hip1 = -l1 * jnp.cos(q0[0]), -l1 * jnp.cos(q1[0])
    stride = foot1[0] - foot0[0]
    step_time = final.t
    start_spacing, end_spacing = -foot0[0], foot1[0]
    safe = lambda x: jnp.where(jnp.abs(x) > 1e-9, x, 1e-9)  # noqa: E731
    start_ratio = start_spacing / safe(hip0)
    end_ratio = end_spacing / safe(hip1)
    cg1 = com_position(design, q1)
    cg_change = cg1[1] - com_position(design, q0)[1]
    terms = cost_terms(design.cost_weights, start_ratio, end_ratio, v_foot[0], v_foot[1],
                       cg_change, stride, start_spacing)
    final = dataclasses.replace(final, failure=late_failure(
        input_failure(design, final.failure), final.t, config))
    ok = final.failure == int(Failure.OK)
    end_lean_deg = jnp.rad2deg(jnp.pi - q1[0])
    margins = _margins(design, final, config, step_time, foot1[0], hip1, end_lean_deg)
    if final.contact is None:
        liftoff_time = slide_distance = jnp.zeros_like(step_time)
    else:
        liftoff_time, slide_distance = final.contact.liftoff_time, final.contact.slide_distance
    metrics = dict(
        step_time=step_time,
        stride=stride,
        step_speed=stride / jnp.where(step_time > 0.0, step_time, 1.0),
        max_clearance=final.clearance,
        clearance_peak_time=final.clearance_time,
        impact_vx=v_foot[0],
        impact_vy=v_foot[1],
        cg_height_change=cg_change,
        start_lean_deg=jnp.rad2deg(jnp.pi - q0[0]),
        end_lean_deg=end_lean_deg,
        start_spacing=start_spacing,
        end_spacing=end_spacing,
        start_ratio=start_ratio,
        end_ratio=end_ratio,
        max_rpm_stance=final.peaks[0] * _RPM,
        max_rpm_rotator=final.peaks[1] * _RPM,
        max_rpm_flexure=final.peaks[2] * _RPM,
        max_rpm_knee=final.peaks[3] * _RPM,
        max_torque_rotator=final.peaks[4],
        max_torque_flexure=final.peaks[5],
        initial_penetration=jnp.maximum(-final.lowest_unarmed, 0.0),
        cost=total_cost(terms, ok, config.failure_penalty),
        cost_ratio=terms.ratio,
        cost_velocity=terms.velocity,
        cost_cg=terms.cg,
        cost_stride=terms.stride,
        liftoff_time=liftoff_time,
        slide_distance=slide_distance,
        stability_margin=jnp.minimum(cg1[0], foot1[0] - cg1[0]),
    )
    # a failed design (a NaN or inf input, a diverged state) reports finite numbers: each
    # non-finite metric becomes 0 and each non-finite margin -FAILED_MARGIN; a finite value
    # (every value of a step that succeeded) passes through unchanged, gradient included
    failed = ~ok
    metrics = {name: _finite_if(failed, value, 0.0) for name, value in metrics.items()}
    margins = {name: _finite_if(failed, value, -FAILED_MARGIN)
               for name, value in margins.items()}
    return StepResult(
        failure=final.failure,
        **metrics,
        **margins,
        valid=jnp.all(jnp.stack(list(margins.values())) > 0.0),
    )
