"""Per-step metrics: what the paper reports and scores, computed from the final state.

All metrics are SI except where the name says otherwise (``_deg``, ``_rpm``). For a
failed step they are evaluated at the frozen final state (finite, but not a step).
:class:`~strider_jax.types.StepResult` and :data:`~strider_jax.types.METRIC_NAMES` live
in :mod:`strider_jax.types` (re-exported here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from strider_jax.config import Config
from strider_jax.cost import cost_terms, total_cost
from strider_jax.design import Design
from strider_jax.failure import Failure
from strider_jax.model import com_position, foot_position, foot_velocity
from strider_jax.types import METRIC_NAMES, State, StepResult

__all__ = ["StepResult", "METRIC_NAMES", "step_result"]

_RPM = 60.0 / (2.0 * jnp.pi)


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
    cg_change = com_position(design, q1)[1] - com_position(design, q0)[1]
    terms = cost_terms(design.cost_weights, start_ratio, end_ratio, v_foot[0], v_foot[1],
                       cg_change, stride, start_spacing)
    ok = final.failure == int(Failure.OK)
    if final.contact is None:
        liftoff_time = slide_distance = jnp.zeros_like(step_time)
    else:
        liftoff_time, slide_distance = final.contact.liftoff_time, final.contact.slide_distance
    return StepResult(
        failure=final.failure,
        step_time=step_time,
        stride=stride,
        step_speed=stride / jnp.where(step_time > 0.0, step_time, 1.0),
        max_clearance=final.clearance,
        clearance_peak_time=final.clearance_time,
        impact_vx=v_foot[0],
        impact_vy=v_foot[1],
        cg_height_change=cg_change,
        start_lean_deg=jnp.rad2deg(jnp.pi - q0[0]),
        end_lean_deg=jnp.rad2deg(jnp.pi - q1[0]),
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
    )
