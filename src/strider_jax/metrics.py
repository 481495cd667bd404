"""Per-step metrics: what the paper reports and scores, computed from the final state.

All metrics are SI except where the name says otherwise (``_deg``, ``_rpm``). For a
failed step they are evaluated at the frozen final state (finite, but not a step).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from strider_jax.config import Config
from strider_jax.cost import cost_terms, total_cost
from strider_jax.design import Design
from strider_jax.failure import Failure
from strider_jax.integrate import State
from strider_jax.model import com_position, foot_position, foot_velocity
from strider_jax.start import release_margin

__all__ = ["StepResult", "METRIC_NAMES", "MARGIN_NAMES", "FAILED_MARGIN", "step_result"]

_RPM = 60.0 / (2.0 * jnp.pi)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class StepResult:
    """Outcome and metrics of one step; every field () per design, (B,) for a batch.

    Attributes:
        failure: :class:`Failure` code, int32.
        step_time: touchdown time T [s].
        stride: ``x_F(T) - x_F(0)`` [m].
        step_speed: stride / step_time [m/s].
        max_clearance: highest swing-foot height over [0, T] [m].
        clearance_peak_time: time of that peak [s].
        impact_vx: swing-foot horizontal velocity at T [m/s].
        impact_vy: swing-foot vertical velocity at T [m/s].
        cg_height_change: ``y_CG(T) - y_CG(0)`` [m].
        start_lean_deg: stance lean at release, > 0 = hip ahead of O [deg].
        end_lean_deg: stance lean at T [deg].
        start_spacing: ``-x_F(0)``, swing foot behind O at release [m].
        end_spacing: ``x_F(T)``, swing foot ahead of O at touchdown [m].
        start_ratio: start_spacing / hip height at release [-].
        end_ratio: end_spacing / hip height at T [-].
        max_rpm_stance: peak |stance-link angular speed| [RPM].
        max_rpm_rotator: peak |hip-rotator joint speed| [RPM].
        max_rpm_flexure: peak |hip-flexure joint speed| [RPM].
        max_rpm_knee: peak |knee joint speed| [RPM].
        max_torque_rotator: peak |rotator torque| [N m].
        max_torque_flexure: peak |flexure torque| [N m].
        initial_penetration: depth of the foot's dip below ground before arming [m].
        cost: Table 1 cost J, or the failure penalty [-].
        cost_ratio: ``w1 (end_ratio - start_ratio)^2`` [-].
        cost_velocity: ``w2 |v_F(T)|^2`` [-].
        cost_cg: ``w3 cg_height_change^2`` [-].
        cost_stride: ``w4 (stride - 2 start_spacing)^2`` [-].
        liftoff_time: time the swing foot's normal force reached zero (liftoff mode; the
            end time if it never did; 0 in the other modes, where the foot is free from
            release) [s].
        slide_distance: path length the swing foot slid along the ground before lift-off
            (liftoff mode; 0 in the other modes) [m].
        margin_release: a release pose exists: ``(l2 + l3) min(a - eps, 1 - eps - a)``,
            :func:`strider_jax.start.release_margin` [m].
        margin_floor: the swing foot never below the floor before arming:
            ``penetration_tol + min y_F`` before arming [m].
        margin_clearance: ``max_clearance - min_clearance`` [m].
        margin_ahead: touchdown ahead of the stance pin: ``x_F(T)`` [m].
        margin_upright: ``max_end_lean_deg - |end_lean_deg|`` [deg].
        margin_fall: hip height above the ground at T, ``l1 cos(lean(T))`` [m].
        margin_time: ``t_max - T`` [s].
        valid: every margin > 0, () bool; implies ``failure == ok`` (each failure code
            forces the margin that covers it to ``<= -FAILED_MARGIN``).
    """

    failure: jax.Array
    step_time: jax.Array
    stride: jax.Array
    step_speed: jax.Array
    max_clearance: jax.Array
    clearance_peak_time: jax.Array
    impact_vx: jax.Array
    impact_vy: jax.Array
    cg_height_change: jax.Array
    start_lean_deg: jax.Array
    end_lean_deg: jax.Array
    start_spacing: jax.Array
    end_spacing: jax.Array
    start_ratio: jax.Array
    end_ratio: jax.Array
    max_rpm_stance: jax.Array
    max_rpm_rotator: jax.Array
    max_rpm_flexure: jax.Array
    max_rpm_knee: jax.Array
    max_torque_rotator: jax.Array
    max_torque_flexure: jax.Array
    initial_penetration: jax.Array
    cost: jax.Array
    cost_ratio: jax.Array
    cost_velocity: jax.Array
    cost_cg: jax.Array
    cost_stride: jax.Array
    liftoff_time: jax.Array
    slide_distance: jax.Array
    margin_release: jax.Array
    margin_floor: jax.Array
    margin_clearance: jax.Array
    margin_ahead: jax.Array
    margin_upright: jax.Array
    margin_fall: jax.Array
    margin_time: jax.Array
    valid: jax.Array

    def to_dict(self) -> dict[str, jax.Array]:
        """``{field: value}`` in declaration order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


METRIC_NAMES: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(StepResult) if f.name not in ("failure", "valid")
)
"""The float fields of :class:`StepResult` (every field but ``failure`` and ``valid``)."""

MARGIN_NAMES: tuple[str, ...] = tuple(n for n in METRIC_NAMES if n.startswith("margin_"))
"""The signed step-quality margins; ``valid == all(margin > 0)`` (docs/model.md, Valid step)."""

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
        "margin_floor": config.penetration_tol + final.lowest_unarmed,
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
    end_lean_deg = jnp.rad2deg(jnp.pi - q1[0])
    margins = _margins(design, final, config, step_time, foot1[0], hip1, end_lean_deg)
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
        **margins,
        valid=jnp.all(jnp.stack(list(margins.values())) > 0.0),
    )
