"""The 3D tripod released by the planar start rule: rollouts in MuJoCo C or MJX and a
per-design report of the step it takes, set against the planar JAX model.

What the report measures (every quantity from MuJoCo sensors, host float64):

* ``stepped``: the swing foot left the ground (rose above ``arm_height``) and touched down
  again ahead of the stance line within ``t_max``, with the stance legs leaning less than
  ``TripodOptions.max_lean_deg`` (a touchdown of a robot falling flat is ``fell``);
* ``step_time``, ``stride``, ``max_clearance``, impact velocities: as in the planar model,
  for the swing foot's sphere centre (``impact_vy`` is vertical, ``impact_vlateral`` along
  y); touchdown is the first return of the sphere to the floor after arming, found by the
  same cubic Hermite root on its height and vertical velocity;
* ``stance_slip``: the larger, over the two stance feet, of the net horizontal sliding
  ``|int v_slip dt|`` up to touchdown, with ``v_slip = v_c + omega x (-r z)`` the velocity
  of the foot's material point in contact (rolling of the sphere is not slip) [m];
* ``swing_foot_ground_time``: how long the swing foot stays on the ground after release
  (end of its last contact before arming) [s] -- the planar model's dip made physical --
  and ``swing_foot_drag``, how far it slides meanwhile [m];
* the Table 1 cost of the 3D step (sagittal quantities) for the rank comparison.

Measured (CPU, MuJoCo C f64, dt = 0.5 ms, mu = 1, r = 2 cm, ``t_max`` = 2 s):

* Swing foot out of contact (``swing_contact=False``, the planar assumption): the nominal
  design steps as in the planar model, step time 0.6168 s (planar 0.6176 s), stride
  0.470 m (0.471 m), sagittal angles within 1.9e-3 rad, stance slip 0.4 mm.
* Swing foot in contact: the floor holds up the foot that the planar model sinks 4-23 cm
  below it right after release. It stays on the ground 1.09-1.50 s, pressed with up to
  ~30 N, and the robot tips forward onto it instead of stepping: the nominal design and
  30 of 31 perturbed designs (``--n 32 --sample perturb``) touch down leaning 55-90 deg
  ("fell"; the planar steps end near 0 deg). On the paper's 4^3 (l3, l4, c4) grid 24
  designs have no release pose, 14 step in the planar model, 3 in 3D, none in both;
  Spearman of the costs over all 64: -0.08.
* MJX f64 against MuJoCo C over 0.1 s: sensor positions within 1e-13 m.

Example:
    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from strider_jax import make_design
    >>> from strider_jax.crosscheck.tripod import rollout_tripod_c, tripod_step
    >>> roll = rollout_tripod_c(make_design())  # doctest: +SKIP
    >>> tripod_step(make_design(), roll).stepped  # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import Config, Contact, Precision
from strider_jax.core.design import Design, stack_designs, validate_design
from strider_jax.core.failure import Failure
from strider_jax.core.names import design_ids
from strider_jax.crosscheck._common import (
    DesignValues,
    batch_models,
    design_values,
    hermite_root,
    import_mjx,
    mjx_precision,
    model_axes,
    release_angles,
    split_designs,
    unstable,
)
from strider_jax.crosscheck.mjcf_tripod import (
    ACTUATORS,
    InfeasibleStart,
    TripodOptions,
    tripod_model,
)
from strider_jax.crosscheck.planar import start_angles, torques_np
from strider_jax.physics.control import joint_torques
from strider_jax.physics.cost import cost_terms

__all__ = [
    "REPORT_KEYS",
    "TripodRollout",
    "TripodStep",
    "TripodCrosscheck",
    "release_loop",
    "rollout_tripod_c",
    "rollout_tripod_mjx",
    "tripod_step",
    "support_margin",
    "sagittal_angles",
    "crosscheck_tripod",
]

REPORT_KEYS: tuple[str, ...] = (
    "stepped", "step_time", "stride", "max_clearance", "clearance_peak_time", "impact_vx",
    "impact_vy", "impact_vlateral", "cg_height_change", "start_lean_deg", "end_lean_deg",
    "start_spacing", "end_spacing",
    "start_ratio", "end_ratio", "stance_slip", "stance_slip_path", "swing_foot_ground_time",
    "swing_foot_drag", "swing_foot_max_force", "min_stance_force", "stability_margin",
    "cost",
)
"""Scalar keys of :meth:`TripodStep.to_json` besides ``failure``."""


@dataclass(frozen=True)
class _Layout:
    """Static addresses in a tripod model (identical for every design)."""

    qpos: tuple[int, ...]  # actuated hinges, ACTUATORS order
    dof: tuple[int, ...]
    site_k: int
    site_f: int
    sensors: tuple[tuple[str, int, int], ...]  # (name, adr, dim)

    def slices(self) -> dict[str, slice]:
        return {name: slice(adr, adr + dim) for name, adr, dim in self.sensors}


def _layout(model: Any) -> _Layout:
    import mujoco

    joints = [model.joint(a) for a in ACTUATORS]
    sensors = tuple((model.sensor(i).name, int(model.sensor_adr[i]), int(model.sensor_dim[i]))
                    for i in range(model.nsensor))
    return _Layout(
        qpos=tuple(int(j.qposadr[0]) for j in joints),
        dof=tuple(int(j.dofadr[0]) for j in joints),
        site_k=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "K"),
        site_f=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "F"),
        sensors=sensors,
    )


@dataclass(frozen=True)
class TripodRollout:
    """One design's 3D rollout, host float64.

    Attributes:
        t: sample times, (N,) [s].
        obs: sensor readings of the state at ``t`` (``model.sensordata``), (N, n_sensor).
        slices: sensor name -> slice of ``obs``'s columns.
        qpos: generalised positions at ``t`` (for rendering), (N, nq) or None.
        options: the 3D settings.
    """

    t: np.ndarray
    obs: np.ndarray
    slices: dict[str, slice]
    qpos: np.ndarray | None
    options: TripodOptions

    def sensor(self, name: str) -> np.ndarray:
        """Columns of one sensor, (N, dim)."""
        return self.obs[:, self.slices[name]]


def _controls_np(v: Any, options: TripodOptions, qpos: np.ndarray, qvel: np.ndarray,
                 knee: np.ndarray, foot: np.ndarray, layout: _Layout) -> np.ndarray:
    theta = np.array([qpos[i] for i in layout.qpos])
    omega = np.array([qvel[i] for i in layout.dof])
    if options.mode == "hold":
        return np.zeros(len(layout.qpos))
    shank = math.atan2(foot[0] - knee[0], -(foot[2] - knee[2]))
    q = np.array([0.0, 0.0, theta[2], shank])
    qd = np.array([0.0, 0.0, omega[2], omega[2] + omega[3]])
    tau = torques_np(v, q, qd)
    return np.array([-0.5 * tau[0], -0.5 * tau[0], tau[1], tau[2]])


def rollout_tripod_c(design: Design, options: TripodOptions | None = None,
                     q0: np.ndarray | None = None, tail: float = 0.0) -> TripodRollout:
    """Roll the 3D tripod out in MuJoCo C (float64) from its release pose.

    The controller reads the state after ``mj_kinematics`` (shank angle from the knee and
    foot sites), sets ``ctrl`` and calls ``mj_step``; ``sensordata`` after the step is that
    of the state before it. The rollout stops ``tail`` seconds after touchdown, or when
    the hip reaches the ground, the state diverges or ``t_max`` is reached.

    Raises:
        InfeasibleStart: the design has no release pose.
    """
    import mujoco

    options = options or TripodOptions()
    model = tripod_model(design, options, q0)
    return release_loop(model, mujoco.MjData(model), design_values(design), options, tail)


def release_loop(model: Any, data: Any, v: DesignValues, options: TripodOptions,
                 tail: float = 0.0) -> TripodRollout:
    """:func:`rollout_tripod_c`'s loop on a given MuJoCo ``model`` and its state ``data``
    (advanced in place, so a caller can go on from the end: the walk). The controller sets
    the first four actuators (rotators, flexure, knee); a model with more (the walk's
    ``all_motors``) leaves the others as they are."""
    import mujoco

    layout = _layout(model)
    sl = layout.slices()
    arm = v.scalar("arm_height")
    obs, qpos = [], []
    armed, stop_at = False, options.n_steps
    for k in range(options.n_steps):
        mujoco.mj_kinematics(model, data)
        qpos.append(data.qpos.copy())
        data.ctrl[:4] = _controls_np(v, options, data.qpos, data.qvel,
                                     data.site_xpos[layout.site_k],
                                     data.site_xpos[layout.site_f], layout)
        mujoco.mj_step(model, data)
        obs.append(data.sensordata.copy() if not unstable(data)
                   else np.full_like(data.sensordata, np.nan))  # diverged
        z_foot, z_hip = obs[-1][sl["pos_F"]][2], obs[-1][sl["pos_H"]][2]
        if not np.all(np.isfinite(obs[-1])) or z_hip <= 0.0:
            break
        if armed and z_foot <= 0.0 and stop_at == options.n_steps:
            stop_at = k + max(1, round(tail / options.dt))
        armed = armed or z_foot > arm
        if k >= stop_at:
            break
    obs_arr = np.array(obs)
    return TripodRollout(t=np.arange(len(obs_arr)) * options.dt, obs=obs_arr, slices=sl,
                         qpos=np.array(qpos), options=options)


def _controls_jnp(design: Design, options: TripodOptions, qpos: jax.Array, qvel: jax.Array,
                  knee: jax.Array, foot: jax.Array, layout: _Layout) -> jax.Array:
    theta = jnp.stack([qpos[i] for i in layout.qpos])
    omega = jnp.stack([qvel[i] for i in layout.dof])
    if options.mode == "hold":
        return jnp.zeros_like(theta)
    shank = jnp.arctan2(foot[0] - knee[0], -(foot[2] - knee[2]))
    zero = jnp.zeros_like(shank)
    q = jnp.stack([zero, zero, theta[2], shank])
    qd = jnp.stack([zero, zero, omega[2], omega[2] + omega[3]])
    tau = joint_torques(design, q, qd)
    return jnp.stack([-0.5 * tau.rotator, -0.5 * tau.rotator, tau.flexure, tau.knee])


def _mjx_tripod(model: Any, data: Any, design: Design, options: TripodOptions,
                layout: _Layout) -> tuple[jax.Array, jax.Array]:
    mjx = import_mjx()

    def step(d: Any, _: Any) -> tuple[Any, tuple[jax.Array, jax.Array]]:
        d = mjx.kinematics(model, d)
        ctrl = _controls_jnp(design, options, d.qpos, d.qvel, d.site_xpos[layout.site_k],
                             d.site_xpos[layout.site_f], layout).astype(d.qpos.dtype)
        qpos = d.qpos
        d = mjx.step(model, d.replace(ctrl=ctrl))
        return d, (d.sensordata, qpos)

    d0 = data.replace(qpos=model.qpos0)
    _, (obs, qpos) = jax.lax.scan(step, d0, None, length=options.n_steps)
    return obs, qpos


@partial(jax.jit, static_argnames=("options", "layout", "axes"))
def _mjx_tripod_batch(model: Any, data: Any, design: Design, options: TripodOptions,
                      layout: _Layout, axes: tuple[int | None, ...]) -> tuple[jax.Array, jax.Array]:
    fn = partial(_mjx_tripod, options=options, layout=layout)
    return jax.vmap(fn, in_axes=(model_axes(model, axes), None, 0))(model, data, design)


def rollout_tripod_mjx(design: Design, options: TripodOptions | None = None,
                       precision: Precision | str = "f64",
                       q0: np.ndarray | None = None) -> list[TripodRollout | None]:
    """Roll a batch of designs out in MJX (vmapped), ``options.n_steps`` steps each.

    Same controller and sensors as :func:`rollout_tripod_c`. Designs without a release
    pose give None.
    """
    mjx = import_mjx()

    options = options or TripodOptions()
    precision = Precision(precision)
    singles = split_designs(design)
    if q0 is None:
        q0, feasible = start_angles(design)
    else:
        q0, feasible = release_angles(q0, len(singles)), np.ones(len(singles), dtype=bool)
    built = {}
    for b in range(len(singles)):
        if feasible[b]:
            with contextlib.suppress(InfeasibleStart):  # a jointed stance leg out of reach:
                built[b] = tripod_model(singles[b], options, q0[b])  # None, as in MuJoCo C
    ok = list(built)
    out: list[TripodRollout | None] = [None] * len(singles)
    if not ok:
        return out
    models = list(built.values())
    layout = _layout(models[0])
    n = options.n_steps
    obs = np.zeros((len(ok), n, models[0].nsensordata))
    qpos = np.zeros((len(ok), n, models[0].nq))
    with mjx_precision(precision) as dtype:
        batched = batch_models(models, dtype)
        data = jax.tree.map(
            lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x,
            mjx.make_data(mjx.put_model(models[0], impl="jax")),
        )
        for idx, model, axes in batched.groups:
            designs = stack_designs([singles[ok[i]] for i in idx]).astype(dtype)
            o, qp = _mjx_tripod_batch(model, data, designs, options=options, layout=layout,
                                      axes=axes)
            obs[idx], qpos[idx] = np.asarray(o, np.float64), np.asarray(qp, np.float64)
    t = np.arange(n) * options.dt
    for i, b in enumerate(ok):
        out[b] = TripodRollout(t=t, obs=obs[i], slices=layout.slices(), qpos=qpos[i],
                               options=options)
    return out


def sagittal_angles(roll: TripodRollout) -> np.ndarray:
    """The planar model's angles read off the 3D robot, (N, 4) [rad].

    ``q_1`` from the stance-feet midpoint O to H, then H->P, P->K, K->F, each projected
    on the x-z plane: ``q = atan2(dx, -dz)``, unwrapped in time, ``q_1`` on the branch
    ``(0, 2 pi)`` of the upright stance link (as in the planar model).
    """
    o = 0.5 * (roll.sensor("pos_SL") + roll.sensor("pos_SR"))
    pts = [o] + [roll.sensor(f"pos_{s}") for s in ("H", "P", "K", "F")]
    q = np.stack([np.arctan2(b[:, 0] - a[:, 0], -(b[:, 2] - a[:, 2]))
                  for a, b in zip(pts[:-1], pts[1:], strict=True)], axis=-1)
    if len(q):
        q[0, 0] = np.mod(q[0, 0], 2.0 * np.pi)
    return np.unwrap(q, axis=0)


@dataclass(frozen=True)
class TripodStep:
    """The 3D step of one design (see the module docstring for every definition).

    Attributes:
        failure: :class:`~strider_jax.Failure` code of the 3D step.
        stepped: ``failure == OK``.
        step_time .. cost: scalars in SI units (NaN where undefined).
        t: sample times up to the end of the step, (M,) [s].
        q: sagittal angles at ``t``, (M, 4) [rad].
        foot: swing-foot centre at ``t``, (M, 3) [m].
    """

    failure: int
    stepped: bool
    step_time: float
    stride: float
    max_clearance: float
    clearance_peak_time: float
    impact_vx: float
    impact_vy: float
    impact_vlateral: float
    cg_height_change: float
    start_lean_deg: float
    end_lean_deg: float
    start_spacing: float
    end_spacing: float
    start_ratio: float
    end_ratio: float
    stance_slip: float
    stance_slip_path: float
    swing_foot_ground_time: float
    swing_foot_drag: float
    swing_foot_max_force: float
    min_stance_force: float
    stability_margin: float
    cost: float
    t: np.ndarray
    q: np.ndarray
    foot: np.ndarray

    def to_json(self) -> dict[str, Any]:
        """``failure`` label and the scalar keys of :data:`REPORT_KEYS`."""
        out: dict[str, Any] = {"failure": Failure(self.failure).label}
        for key in REPORT_KEYS:
            value = getattr(self, key)
            out[key] = bool(value) if key == "stepped" else float(value)
        return out


def _infeasible() -> TripodStep:
    nan = math.nan
    scalars = {f.name: nan for f in fields(TripodStep)
               if f.name not in ("failure", "stepped", "t", "q", "foot")}
    scalars["cost"] = Config().failure_penalty
    return TripodStep(failure=int(Failure.INFEASIBLE_START), stepped=False,
                      t=np.zeros(0), q=np.zeros((0, 4)), foot=np.zeros((0, 3)), **scalars)


def support_margin(point: np.ndarray, triangle: np.ndarray) -> float:
    """Static stability margin of ``point`` (2,) over the support ``triangle`` (3, 2) [m]:
    the signed distance to the nearest edge line, > 0 inside (McGhee and Frank 1968; the
    final tripod's margin, whose sagittal form is the planar ``stability_margin``)."""
    out = math.inf
    for i in range(3):
        a, b, c = triangle[i], triangle[(i + 1) % 3], triangle[(i + 2) % 3]
        edge = b - a
        norm = float(np.hypot(edge[0], edge[1]))
        if norm <= 1e-12:
            return -math.inf
        third = float(edge[0] * (c - a)[1] - edge[1] * (c - a)[0])
        here = float(edge[0] * (point - a)[1] - edge[1] * (point - a)[0])
        out = min(out, (1.0 if third >= 0.0 else -1.0) * here / norm)
    return out


def tripod_step(design: Design, roll: TripodRollout | None,
                failure_penalty: float | None = None) -> TripodStep:
    """Evaluate one 3D rollout (None: infeasible start) into a :class:`TripodStep`."""
    if roll is None:
        return _infeasible()
    v = design_values(design)
    penalty = Config().failure_penalty if failure_penalty is None else failure_penalty
    dt, r = roll.options.dt, roll.options.foot_radius
    foot, hip, cg = roll.sensor("pos_F"), roll.sensor("pos_H"), roll.sensor("cg")
    o = 0.5 * (roll.sensor("pos_SL") + roll.sensor("pos_SR"))
    v_foot = roll.sensor("vel_F")
    touch = roll.sensor("touch_F")[:, 0]
    stance_force = np.minimum(roll.sensor("touch_SL")[:, 0], roll.sensor("touch_SR")[:, 0])
    n = len(roll.t)
    finite = np.isfinite(roll.obs).all(axis=-1)
    z = foot[:, 2]
    above = np.flatnonzero(z[1:] > v.scalar("arm_height")) + 1
    k_arm = int(above[0]) if above.size else n
    failure, k_end, s = int(Failure.NO_TOUCHDOWN), n - 1, 0.0
    for k in range(1, n):
        if not finite[k]:
            failure, k_end = int(Failure.DIVERGED), k - 1
            break
        if k > k_arm and z[k] <= 0.0:
            s = hermite_root(z[k - 1], v_foot[k - 1, 2], z[k], v_foot[k, 2], dt)
            failure, k_end = int(Failure.OK), k
            break
        if hip[k, 2] <= 0.0:
            failure, k_end = int(Failure.FELL), k
            break
    touched = failure == int(Failure.OK)
    k0 = k_end - 1 if touched else k_end

    def at_end(x: np.ndarray) -> np.ndarray:
        return (1.0 - s) * x[k0] + s * x[k_end] if touched else x[k_end]

    t_end = float(roll.t[k0] + s * dt) if touched else float(roll.t[k_end])
    end_spacing = float(at_end(foot)[0] - at_end(o)[0])
    q = sagittal_angles(roll)[: k_end + 1]
    start_lean = float(np.rad2deg(np.pi - q[0, 0]))
    end_lean = float(np.rad2deg(np.pi - at_end(q)[0]))
    if touched and end_lean > roll.options.max_lean_deg:
        failure = int(Failure.FELL)
    elif touched and end_spacing <= 0.0:
        failure = int(Failure.LANDED_BEHIND)
    start_spacing = float(o[0, 0] - foot[0, 0])
    hip0 = float(hip[0, 2] - o[0, 2])
    hip1 = float(at_end(hip)[2] - at_end(o)[2])
    safe = lambda x: x if abs(x) > 1e-9 else 1e-9  # noqa: E731
    stride = float(at_end(foot)[0] - foot[0, 0])
    v_end = at_end(v_foot)
    cg_change = float(at_end(cg)[2] - cg[0, 2])
    start_ratio, end_ratio = start_spacing / safe(hip0), end_spacing / safe(hip1)

    support = np.stack([at_end(roll.sensor("pos_SL")), at_end(roll.sensor("pos_SR")),
                        at_end(foot)])[:, :2]
    stability = support_margin(at_end(cg)[:2], support)
    upto = slice(0, k_end + 1)
    slips, paths = [], []
    for side in ("SL", "SR"):
        vc, w = roll.sensor(f"vel_{side}")[upto], roll.sensor(f"angvel_{side}")[upto]
        v_slip = vc + np.cross(w, np.array([0.0, 0.0, -r]))
        horizontal = v_slip[:, :2]
        slips.append(float(np.linalg.norm(horizontal[:-1].sum(axis=0) * dt)))
        paths.append(float(np.linalg.norm(horizontal[:-1], axis=-1).sum() * dt))
    before = np.flatnonzero(touch[: min(k_arm, k_end + 1)] > 0.0)
    k_last = int(before[-1]) if before.size else -1
    ground_time = float((k_last + 1) * dt) if k_last >= 0 else 0.0
    drag = float(np.linalg.norm(foot[k_last, :2] - foot[0, :2])) if k_last >= 0 else 0.0
    peak = int(np.argmax(z[upto]))
    terms = cost_terms(np.asarray(v.design.cost_weights, np.float64), start_ratio, end_ratio,
                       float(v_end[0]), float(v_end[2]), cg_change, stride, start_spacing)
    total = float(terms.ratio + terms.velocity + terms.cg + terms.stride)
    ok = failure == int(Failure.OK) and math.isfinite(total)
    return TripodStep(
        failure=failure, stepped=failure == int(Failure.OK), step_time=t_end, stride=stride,
        max_clearance=float(z[upto].max()), clearance_peak_time=float(roll.t[peak]),
        impact_vx=float(v_end[0]), impact_vy=float(v_end[2]), impact_vlateral=float(v_end[1]),
        cg_height_change=cg_change, start_lean_deg=start_lean, end_lean_deg=end_lean,
        start_spacing=start_spacing, end_spacing=end_spacing,
        start_ratio=start_ratio, end_ratio=end_ratio, stance_slip=max(slips),
        stance_slip_path=max(paths), swing_foot_ground_time=ground_time, swing_foot_drag=drag,
        swing_foot_max_force=float(touch[: max(k_last + 1, 1)].max()),
        min_stance_force=float(stance_force[1: k_end + 1].min()) if k_end >= 1 else math.nan,
        stability_margin=stability,
        cost=total if ok else penalty,
        t=roll.t[upto], q=q, foot=foot[upto],
    )


@dataclass(frozen=True)
class TripodCrosscheck:
    """The 3D model against the planar JAX model for a batch of B designs.

    Attributes:
        design: the designs (B, ...).
        options: the 3D settings.
        engine: ``mujoco_c_f64``, ``mjx_f64`` or ``mjx_f32``.
        steps: the 3D step of each design.
        planar: the planar model's results (continuous hold, its default precision f64).
        planar_rollouts: the planar trajectories (for overlays), per design.
    """

    design: Design
    options: TripodOptions
    engine: str
    steps: list[TripodStep]
    planar: Any
    planar_rollouts: list[Any]

    def to_json(self, design_id: Sequence[int] | np.ndarray | None = None) -> dict[str, Any]:
        """Per design and in total: the 3D report beside the planar model's numbers.

        Args:
            design_id: the designs' ids, (N,) (default: their positions 0..N-1); every
                ``design_id`` of the report (rows, ``outcome_disagreements``,
                ``largest_rank_gaps``) is one of these.
        """
        pf = np.asarray(self.planar.failure, dtype=int)
        ids = design_ids(design_id, len(self.steps))
        designs = []
        for b, st in enumerate(self.steps):
            row = {"design_id": int(ids[b]), **st.to_json()}
            row["planar"] = {
                "failure": Failure(int(pf[b])).label,
                **{k: float(np.asarray(getattr(self.planar, k))[b]) for k in
                   ("step_time", "stride", "max_clearance", "impact_vx", "impact_vy",
                    "end_lean_deg", "initial_penetration", "cost")},
            }
            designs.append(row)
        stepped = np.array([s.stepped for s in self.steps])
        planar_ok = pf == int(Failure.OK)
        total: dict[str, Any] = {
            "designs": len(self.steps),
            "stepped": int(stepped.sum()),
            "planar_ok": int(planar_ok.sum()),
            "both_ok": int((stepped & planar_ok).sum()),
            "outcome_disagreements": [int(ids[b]) for b in np.flatnonzero(stepped != planar_ok)],
        }
        for key in ("step_time", "stride", "stance_slip", "swing_foot_ground_time"):
            vals = np.array([getattr(s, key) for s in self.steps])[stepped]
            total[key] = _summary(vals)
        total["cost_rank_correlation"] = _rank_report(
            np.array([s.cost for s in self.steps]), np.asarray(self.planar.cost, np.float64),
            stepped & planar_ok, ids)
        return {"model": "3d", "engine": self.engine, "n": len(self.steps),
                "options": {f.name: getattr(self.options, f.name) for f in fields(self.options)},
                "designs": designs, "total": total}


def _summary(x: np.ndarray) -> dict[str, float | None]:
    if x.size == 0:
        return {"min": None, "median": None, "max": None}
    return {"min": float(x.min()), "median": float(np.median(x)), "max": float(x.max())}


def _rank_report(cost3d: np.ndarray, cost2d: np.ndarray, both: np.ndarray,
                 ids: np.ndarray) -> dict[str, Any]:
    """Spearman correlation of the two costs (all designs, and designs where both step),
    with the designs whose ranks differ most (``design_id`` from ``ids``, ranks among the
    designs where both step)."""
    from scipy.stats import spearmanr

    def rho(mask: np.ndarray) -> float | None:
        if mask.sum() < 3:
            return None
        a, b = cost3d[mask], cost2d[mask]
        if np.ptp(a) == 0.0 or np.ptp(b) == 0.0:
            return None
        return float(spearmanr(a, b).statistic)

    everything = np.ones_like(both)
    out: dict[str, Any] = {"all": rho(everything), "both_stepped": rho(both)}
    if both.sum() >= 3:
        idx = np.flatnonzero(both)
        r3 = np.argsort(np.argsort(cost3d[idx]))
        r2 = np.argsort(np.argsort(cost2d[idx]))
        gap = np.abs(r3 - r2)
        out["largest_rank_gaps"] = [
            {"design_id": int(ids[idx[j]]), "rank_3d": int(r3[j]), "rank_planar": int(r2[j]),
             "cost_3d": float(cost3d[idx[j]]), "cost_planar": float(cost2d[idx[j]])}
            for j in np.argsort(-gap, kind="stable")[:5]]
    return out


def crosscheck_tripod(design: Design, options: TripodOptions | None = None,
                      engine: str = "c", planar_config: Config | None = None) -> TripodCrosscheck:
    """Run the 3D tripod for one design or a batch and set it against the planar model.

    Args:
        design: one design or a batch (B, ...); validated before anything is built.
        options: 3D settings.
        engine: ``c`` (MuJoCo C, f64, a host loop per design), ``mjx64`` or ``mjx32``
            (one vmapped MJX program for the batch, ``options.n_steps`` steps).
        planar_config: the planar model's settings (default :class:`~strider_jax.Config`
            with the contact that matches ``options.swing_contact``: liftoff, else lenient).

    Raises:
        ValueError: an invalid design or engine, or ``jax_enable_x64`` off.
    """
    from strider_jax.crosscheck.planar import jax_rollouts

    names = {"c": "mujoco_c_f64", "mjx64": "mjx_f64", "mjx32": "mjx_f32"}
    if engine not in names:
        raise ValueError(f"engine = {engine!r} is invalid; allowed: {'|'.join(names)}")
    options = options or TripodOptions()
    validate_design(design)
    singles = split_designs(design)
    batch = stack_designs(singles)
    q0, feasible = start_angles(batch)
    if engine == "c":
        rolls: list[TripodRollout | None] = []
        for b, single in enumerate(singles):
            try:
                rolls.append(rollout_tripod_c(single, options, q0[b]) if feasible[b] else None)
            except InfeasibleStart:
                rolls.append(None)
    else:
        sub = [b for b in range(len(singles)) if feasible[b]]
        rolls = [None] * len(singles)
        if sub:
            part = rollout_tripod_mjx(stack_designs([singles[b] for b in sub]), options,
                                      "f64" if engine == "mjx64" else "f32", q0=q0[sub])
            for b, r in zip(sub, part, strict=True):
                rolls[b] = r
    config = planar_config or Config(
        contact=Contact.LIFTOFF if options.swing_contact else Contact.LENIENT)
    steps = [tripod_step(s, r, config.failure_penalty) for s, r in zip(singles, rolls,
                                                                          strict=True)]
    planar, planar_rolls = jax_rollouts(batch, config)
    return TripodCrosscheck(design=batch, options=options, engine=names[engine], steps=steps,
                            planar=planar, planar_rollouts=planar_rolls)
