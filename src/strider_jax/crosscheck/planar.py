"""The planar chain in MuJoCo: rollouts in the C engine (float64) and in MJX (vmapped, f32
or f64), and their comparison with the JAX model in zero-order-hold mode.

Like with like: MuJoCo holds ``ctrl`` through each step, so the JAX model runs with
``Config(control_hold="zoh")``; both then integrate the same ODE with the same classical
RK4 at the same ``dt`` from the same release pose, and differ only by round-off
(:data:`ANGLE_TOL_C`). Touchdown is found in every rollout by the JAX model's rule
(armed once the foot rises above ``arm_height``, first downward crossing of ``y_F = 0``
after that, cubic Hermite root inside the step), here evaluated on the host in NumPy.

Measured (CPU, mujoco 4.0.1 / mujoco-mjx 3.17.0, dt = 1 ms, the nominal design and 32
perturbed designs, ``strider crosscheck --n 33``; 31 touch down, 2 fall):

* MuJoCo C (f64): max angle error 2.0e-14 rad over the designs that step, 2.1e-13 rad
  over the two that fall (their steps last ~2 s); touchdown times within 1.1e-14 s.
* MJX f64: the same, 1.8e-14 / 1.6e-13 rad. MJX f32 (its floor): median 4.5e-6 rad,
  max 9.6e-6 rad over the stepping designs, up to 2.4e-4 rad over the falling ones;
  touchdown within 3.2e-6 s; no outcome differs.
* zoh against continuous control (JAX model, nominal): 2.19e-3, 1.09e-3, 5.45e-4 and
  2.72e-4 rad at dt = 4, 2, 1 and 0.5 ms, first order (slope 1.00); the step time moves
  by -1.44e-4 s at 1 ms.

Example:
    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from strider_jax import make_design
    >>> from strider_jax.crosscheck.planar import crosscheck_planar
    >>> report = crosscheck_planar(make_design(), engines=("c",))  # doctest: +SKIP
    >>> report.checks["mujoco_c_f64"].max_angle_error_rad  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import Config, Contact, ControlHold, Precision
from strider_jax.core.design import Design, stack_designs, validate_design
from strider_jax.core.failure import Failure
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
)
from strider_jax.crosscheck.mjcf_planar import planar_model
from strider_jax.physics import modes
from strider_jax.physics.control import joint_torques
from strider_jax.physics.model import foot_position, foot_velocity
from strider_jax.physics.simulate import simulate
from strider_jax.physics.start import start_pose

__all__ = [
    "ANGLE_TOL_C",
    "BACKENDS",
    "Rollout",
    "Events",
    "BackendCheck",
    "PlanarCrosscheck",
    "start_angles",
    "torques_np",
    "detect_events",
    "rollout_c",
    "rollout_mjx",
    "MjxPlanarBatch",
    "prepare_mjx_planar",
    "jax_rollouts",
    "crosscheck_planar",
    "control_hold_study",
]

ANGLE_TOL_C = 1e-9
"""Target [rad] for the JAX model (zoh, f64) against MuJoCo C (f64) over a whole step.
Both integrate the same ODE with the same RK4; measured differences are ~1e-14 rad, so
this leaves five orders of magnitude for round-off growth in sensitive designs."""

BACKENDS: dict[str, tuple[str, Precision | None]] = {
    "c": ("mujoco_c_f64", None),
    "mjx64": ("mjx_f64", Precision.F64),
    "mjx32": ("mjx_f32", Precision.F32),
}
"""The MuJoCo backends :func:`crosscheck_planar` can run (its ``engines`` argument and
``strider crosscheck --engines`` take these keys; "engine" there is MuJoCo's word, not
:class:`~strider_jax.core.config.Engine`): ``key -> (name, MJX precision)``."""

RUNNING = -1
"""Outcome code of a rollout that ended (ran out of steps) before any event."""


@dataclass(frozen=True)
class Rollout:
    """One design's sampled rollout, host float64.

    Attributes:
        t: sample times ``k dt``, (N,) [s].
        q: absolute link angles, (N, 4) [rad].
        qd: angular velocities, (N, 4) [rad/s].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray


@dataclass(frozen=True)
class Events:
    """The end of one rollout by the JAX model's event rule.

    Attributes:
        failure: :class:`~strider_jax.Failure` code, or :data:`RUNNING`.
        end_index: sample index of the step in which the rollout ended (the crossing
            step for a touchdown), or the last sample if it is still running.
        step_time: interpolated touchdown time, else the time of ``end_index`` [s].
    """

    failure: int
    end_index: int
    step_time: float


@dataclass(frozen=True)
class BackendCheck:
    """One MuJoCo backend against the JAX model, per design (leading axis B).

    Attributes:
        engine: ``mujoco_c_f64``, ``mjx_f64`` or ``mjx_f32``.
        max_angle_error_rad: max over the step and the four angles of
            ``|q_JAX - q_engine|``, (B,) [rad] (NaN for an infeasible start).
        touchdown_time_error_s: ``T_engine - T_JAX``, (B,) [s] (NaN unless both touch down).
        failure: the engine rollout's own outcome code, (B,).
        step_time: the engine rollout's touchdown (or end) time, (B,) [s].
        compared_samples: samples compared, (B,).
        error_history: ``max_i |q_JAX - q_engine|`` per sample for design 0, (N0,) [rad].
    """

    engine: str
    max_angle_error_rad: np.ndarray
    touchdown_time_error_s: np.ndarray
    failure: np.ndarray
    step_time: np.ndarray
    compared_samples: np.ndarray
    error_history: np.ndarray


@dataclass(frozen=True)
class PlanarCrosscheck:
    """The planar cross-check of a batch of B designs.

    Attributes:
        design: the designs, batched (B, ...).
        config: the JAX model's settings (``control_hold`` is ``zoh``).
        failure: the JAX model's outcome codes, (B,).
        step_time: the JAX model's step times, (B,) [s].
        checks: ``engine name -> BackendCheck``.
        jax_rollouts: the JAX model's trajectories (valid samples only), per design.
        engine_rollouts: ``engine name -> rollouts`` per design (None: infeasible start).
    """

    design: Design
    config: Config
    failure: np.ndarray
    step_time: np.ndarray
    checks: dict[str, BackendCheck]
    jax_rollouts: list[Rollout]
    engine_rollouts: dict[str, list[Rollout | None]]

    def to_json(self) -> dict[str, Any]:
        """Per-design and total errors as plain JSON types (NaN -> None at printing).

        Top-level ``max_angle_error_rad`` / ``touchdown_time_error_s`` are those of the
        first MJX engine checked (else MuJoCo C); every engine is listed under ``engines``.
        """
        names = list(self.checks)
        primary = next((n for n in names if n.startswith("mjx")), names[0])
        per_design = []
        for b in range(len(self.failure)):
            row: dict[str, Any] = {
                "design_id": b,
                "failure": _label(int(self.failure[b])),
                "step_time": float(self.step_time[b]),
                "max_angle_error_rad": float(self.checks[primary].max_angle_error_rad[b]),
                "touchdown_time_error_s": float(
                    self.checks[primary].touchdown_time_error_s[b]),
                "engines": {
                    name: {
                        "max_angle_error_rad": float(c.max_angle_error_rad[b]),
                        "touchdown_time_error_s": float(c.touchdown_time_error_s[b]),
                        "failure": _label(int(c.failure[b])),
                        "step_time": float(c.step_time[b]),
                        "compared_samples": int(c.compared_samples[b]),
                    }
                    for name, c in self.checks.items()
                },
            }
            per_design.append(row)
        totals = {name: _totals(c, self.failure, self.config.dt)
                  for name, c in self.checks.items()}
        return {
            "model": "planar",
            "n": len(self.failure),
            "primary_engine": primary,
            "config": {"dt": self.config.dt, "t_max": self.config.t_max,
                       "control_hold": self.config.control_hold.value,
                       "contact": self.config.contact.value},
            "angle_tolerance_c_rad": ANGLE_TOL_C,
            "designs": per_design,
            "total": {**{k: totals[primary][k] for k in
                         ("max_angle_error_rad", "touchdown_time_error_s")},
                      "engines": totals},
        }


def _label(code: int) -> str:
    return "undecided" if code == RUNNING else Failure(code).label


def _nanmax_abs(x: np.ndarray) -> float:
    x = np.abs(np.asarray(x, dtype=np.float64))
    return float(np.nanmax(x)) if np.any(np.isfinite(x)) else math.nan


def _totals(c: BackendCheck, failure: np.ndarray, dt: float) -> dict[str, Any]:
    td = _nanmax_abs(c.touchdown_time_error_s)
    return {
        "max_angle_error_rad": _nanmax_abs(c.max_angle_error_rad),
        "median_angle_error_rad": float(np.nanmedian(c.max_angle_error_rad))
        if np.any(np.isfinite(c.max_angle_error_rad)) else math.nan,
        "touchdown_time_error_s": td,
        "touchdown_within_dt": bool(td <= dt) if math.isfinite(td) else None,
        "outcome_mismatches": int(np.sum(c.failure != failure)),
    }


# ---------------------------------------------------------------------------------------
# controller and events on the host


def torques_np(v: DesignValues, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The controller :func:`strider_jax.physics.control.joint_torques`, evaluated in NumPy
    float64 on the host design.

    Args:
        v: the design's values.
        q: absolute angles, (4,) [rad].
        qd: angular velocities, (4,) [rad/s].

    Returns:
        ``(tau_r, tau_f, tau_k)``, (3,) [N m].
    """
    tau = joint_torques(v.design, np.asarray(q, np.float64), np.asarray(qd, np.float64), np)
    return np.array([tau.rotator, tau.flexure, tau.knee], dtype=np.float64)


def _foot(v: DesignValues, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, ...]:
    """Swing-foot x, height and vertical velocity of samples ``q, qd`` (N, 4), each (N,)
    (:func:`~strider_jax.physics.model.foot_position`,
    :func:`~strider_jax.physics.model.foot_velocity`)."""
    position = foot_position(v.design, q, np)
    vy = np.array([foot_velocity(v.design, qi, wi, np)[1] for qi, wi in zip(q, qd, strict=True)])
    return position[..., 0], position[..., 1], vy.reshape(len(q))


def detect_events(v: DesignValues, rollout: Rollout, config: Config) -> Events:
    """End of a rollout by the JAX model's rule (:mod:`strider_jax.physics.integrate`).

    Per RK4 step k (samples k-1 -> k), by priority: a non-finite state or a speed above
    ``max_speed`` is ``diverged``; once armed (the foot rose above ``arm_height`` at an
    earlier step end), ``y_F(k) < 0`` is touchdown (``landed_behind`` when ``x_F <= 0``);
    hip below the pin is ``fell``; in strict mode a pre-arming dip below
    ``-penetration_tol`` (sampled at step ends) is ``immediate_contact``; the last step of
    ``t_max`` is ``no_touchdown``, and so is an ``ok`` touchdown after ``t_max`` (the last
    step ends after it where ``t_max`` is not a whole number of steps).
    """
    q, qd, dt = rollout.q, rollout.qd, config.dt
    n = q.shape[0] - 1
    with np.errstate(invalid="ignore", over="ignore"):
        x, p, vy = _foot(v, q, qd)
        finite = (np.isfinite(q).all(-1) & np.isfinite(qd).all(-1)
                  & (np.abs(qd) <= config.max_speed).all(-1))
        above = p > v.scalar("arm_height")
    above[0] = False
    armed_after = np.logical_or.accumulate(above)
    strict = config.contact is Contact.STRICT
    for k in range(1, n + 1):
        armed = armed_after[k - 1]
        if not finite[k]:
            return Events(int(Failure.DIVERGED), k, (k - 1) * dt)
        if armed and p[k] < 0.0:
            s = hermite_root(p[k - 1], vy[k - 1], p[k], vy[k], dt)
            x_end = (1.0 - s) * x[k - 1] + s * x[k]
            code = Failure.LANDED_BEHIND if x_end <= 0.0 else Failure.OK
            if code is Failure.OK and (k - 1 + s) * dt > config.t_max + 1e-3 * dt:
                code = Failure.NO_TOUCHDOWN  # after t_max (physics/metrics.late_failure)
            return Events(int(code), k, (k - 1 + s) * dt)
        if -math.cos(q[k, 0]) <= 0.0:
            return Events(int(Failure.FELL), k, k * dt)
        if strict and not armed and np.min(p[: k + 1]) < -config.resolved_penetration_tol:
            return Events(int(Failure.IMMEDIATE_CONTACT), k, k * dt)
        if k >= modes.n_steps(config):
            return Events(int(Failure.NO_TOUCHDOWN), k, k * dt)
    return Events(RUNNING, n, n * dt)


# ---------------------------------------------------------------------------------------
# rollouts


@jax.jit
def _start_angles_jit(design: Design) -> tuple[jax.Array, jax.Array]:
    pose = jax.vmap(start_pose)(design)
    return pose.q, pose.feasible


def start_angles(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """The JAX model's release pose in float64 for a batch: ``q0 (B, 4)``, ``feasible (B,)``.

    Raises:
        ValueError: ``jax_enable_x64`` is off (the MuJoCo C reference is float64).
    """
    Config(precision="f64").check_runtime()
    batch = design if design.batch_shape else stack_designs([design])
    q, ok = _start_angles_jit(batch.astype(jnp.float64))
    return np.asarray(q, dtype=np.float64), np.asarray(ok, dtype=bool)


def _relative(q: np.ndarray) -> np.ndarray:
    """Absolute link angles (..., 4) -> MuJoCo joint angles (..., 4)."""
    return np.diff(q, axis=-1, prepend=0.0)


def rollout_c(design: Design, config: Config, q0: np.ndarray | None = None,
              n_steps: int | None = None) -> Rollout:
    """Roll one design out in MuJoCo's C engine (float64), controller held per step.

    Args:
        design: a single design.
        config: ``dt`` and the event rule; the rollout stops at the first event.
        q0: release angles (4,) [rad] (default: :func:`start_angles`).
        n_steps: step limit (default ``modes.n_steps(config)``).

    Returns:
        The :class:`Rollout` up to and including the step of the first event.
    """
    import mujoco

    v = design_values(design)
    model = planar_model(design, config.dt)
    data = mujoco.MjData(model)
    if q0 is None:
        q0 = start_angles(design)[0][0]
    data.qpos[:] = _relative(q0)
    n_steps = modes.n_steps(config) if n_steps is None else n_steps
    arm = v.scalar("arm_height")
    qs, qds = [np.array(q0, dtype=np.float64)], [np.zeros(4)]
    armed = False
    for _ in range(n_steps):
        data.ctrl[:] = torques_np(v, qs[-1], qds[-1])
        mujoco.mj_step(model, data)
        q, qd = np.cumsum(data.qpos), np.cumsum(data.qvel)
        qs.append(q)
        qds.append(qd)
        height = foot_position(v.design, q, np)[1]
        if (not np.all(np.isfinite(q)) or (armed and height < 0.0)
                or -math.cos(q[0]) <= 0.0):
            break
        armed = armed or height > arm
    q_arr = np.array(qs)
    return Rollout(t=np.arange(len(q_arr)) * config.dt, q=q_arr, qd=np.array(qds))


def _mjx_rollout(model: Any, data: Any, qpos0: jax.Array, design: Design,
                 n_steps: int) -> tuple[jax.Array, jax.Array]:
    """One design's MJX rollout: ``(qpos, qvel)`` after each step, (n_steps, 4) each."""
    mjx = import_mjx()

    def step(d: Any, _: Any) -> tuple[Any, tuple[jax.Array, jax.Array]]:
        tau = joint_torques(design, jnp.cumsum(d.qpos), jnp.cumsum(d.qvel))
        ctrl = jnp.stack([tau.rotator, tau.flexure, tau.knee]).astype(d.qpos.dtype)
        d = mjx.step(model, d.replace(ctrl=ctrl))
        return d, (d.qpos, d.qvel)

    d0 = data.replace(qpos=qpos0)
    _, (qpos, qvel) = jax.lax.scan(step, d0, None, length=n_steps)
    return qpos, qvel


@partial(jax.jit, static_argnames=("n_steps", "axes"))
def _mjx_batch(model: Any, data: Any, qpos0: jax.Array, design: Design, n_steps: int,
               axes: tuple[int | None, ...]) -> tuple[jax.Array, jax.Array]:
    """Vmapped :func:`_mjx_rollout`; ``axes`` are the model leaves' ``in_axes``."""
    fn = partial(_mjx_rollout, n_steps=n_steps)
    return jax.vmap(fn, in_axes=(model_axes(model, axes), None, 0, 0))(model, data, qpos0,
                                                                        design)


@dataclass(frozen=True)
class MjxPlanarBatch:
    """A batch of designs put on the device for MJX, ready to roll out.

    Build and run it inside :func:`~._common.mjx_precision` (the dtype is fixed there).

    Attributes:
        size: number of designs B.
        groups: ``(indices, model, axes, designs, qpos0)`` per static-structure group.
        data: the shared initial ``mjx.Data`` template.
    """

    size: int
    groups: tuple[tuple[np.ndarray, Any, tuple[int | None, ...], Design, jax.Array], ...]
    data: Any

    def run(self, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``(qpos, qvel)`` after each of ``n_steps`` steps, (B, n_steps, 4) each, float64."""
        qpos = np.zeros((self.size, n_steps, 4))
        qvel = np.zeros((self.size, n_steps, 4))
        for idx, model, axes, designs, qpos0 in self.groups:
            qp, qv = _mjx_batch(model, self.data, qpos0, designs, n_steps=n_steps, axes=axes)
            qpos[idx], qvel[idx] = np.asarray(qp, np.float64), np.asarray(qv, np.float64)
        return qpos, qvel


def prepare_mjx_planar(design: Design, config: Config, dtype: Any,
                       q0: np.ndarray) -> MjxPlanarBatch:
    """Compile each design's MJCF, put and batch the MJX models (inside ``mjx_precision``).

    Args:
        design: a single design or a batch (B, ...).
        config: ``dt``.
        dtype: the dtype yielded by :func:`~._common.mjx_precision`.
        q0: release angles (B, 4) [rad].
    """
    mjx = import_mjx()

    singles = split_designs(design)
    q0 = release_angles(q0, len(singles))
    models = [planar_model(d, config.dt) for d in singles]
    batched = batch_models(models, dtype)
    data = jax.tree.map(
        lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x,
        mjx.make_data(mjx.put_model(models[0], impl="jax")),
    )
    groups = tuple(
        (idx, model, axes, stack_designs([singles[i] for i in idx]).astype(dtype),
         jnp.asarray(_relative(q0[idx]), dtype))
        for idx, model, axes in batched.groups)
    return MjxPlanarBatch(size=len(singles), groups=groups, data=data)


def rollout_mjx(design: Design, config: Config, precision: Precision | str = "f64",
                q0: np.ndarray | None = None, n_steps: int | None = None) -> list[Rollout]:
    """Roll a batch of designs out in MJX, ``vmap``-ped, for a fixed number of steps.

    Each design gets its own compiled MJCF (:func:`~.mjcf_planar.planar_model`); the MJX
    models are batched (:func:`~._common.batch_models`) and one jitted ``lax.scan`` of
    ``mjx.step`` with the JAX controller runs them all.

    Args:
        design: a single design or a batch (B, ...).
        config: ``dt``.
        precision: ``f64`` (needs ``jax_enable_x64``) or ``f32`` (a true float32 run).
        q0: release angles (B, 4) [rad] (default: :func:`start_angles`).
        n_steps: steps to take (default ``modes.n_steps(config)``).

    Returns:
        One :class:`Rollout` of ``n_steps + 1`` samples per design (float64 on the host).
    """
    precision = Precision(precision)
    singles = split_designs(design)
    for d in singles:
        design_values(d)
    if q0 is None:
        q0 = start_angles(design)[0]
    q0 = release_angles(q0, len(singles))
    n_steps = modes.n_steps(config) if n_steps is None else n_steps
    with mjx_precision(precision) as dtype:
        qpos, qvel = prepare_mjx_planar(design, config, dtype, q0).run(n_steps)
    t = np.arange(n_steps + 1) * config.dt
    out = []
    for b in range(len(singles)):
        q = np.concatenate([q0[b][None], np.cumsum(qpos[b], axis=-1)])
        qd = np.concatenate([np.zeros((1, 4)), np.cumsum(qvel[b], axis=-1)])
        out.append(Rollout(t=t, q=q, qd=qd))
    return out


def jax_rollouts(design: Design, config: Config) -> tuple[Any, list[Rollout]]:
    """The JAX model with saved trajectories: ``(StepResult, rollouts)``.

    Each rollout holds the valid samples only; for a touchdown the last one is the
    Hermite-interpolated touchdown state (at ``step_time``, not on the ``dt`` grid).
    """
    config = config.replace(save_trajectory=True)
    batch = design if design.batch_shape else stack_designs([design])
    sol = simulate(batch, config)
    tr = jax.tree.map(np.asarray, sol.trajectory)
    out = []
    for b in range(tr.t.shape[0]):
        n = int(tr.valid[b].sum())
        out.append(Rollout(t=np.asarray(tr.t[b, :n], np.float64),
                           q=np.asarray(tr.q[b, :n], np.float64),
                           qd=np.asarray(tr.qd[b, :n], np.float64)))
    return jax.tree.map(np.asarray, sol.result), out


# ---------------------------------------------------------------------------------------
# comparison


def _grid_samples(failure: int, rollout: Rollout) -> int:
    """Number of leading JAX samples on the dt grid (a touchdown's last one is not)."""
    n = rollout.q.shape[0]
    return n - 1 if failure in (int(Failure.OK), int(Failure.LANDED_BEHIND)) else n


def _compare(name: str, values: list[DesignValues], failure: np.ndarray,
             step_time: np.ndarray, jax_rolls: list[Rollout],
             rolls: list[Rollout | None], config: Config) -> BackendCheck:
    b_count = len(values)
    err = np.full(b_count, np.nan)
    td = np.full(b_count, np.nan)
    fail = np.full(b_count, int(Failure.INFEASIBLE_START))
    t_end = np.full(b_count, np.nan)
    compared = np.zeros(b_count, dtype=int)
    history = np.zeros(0)
    touch = (int(Failure.OK), int(Failure.LANDED_BEHIND))
    for b in range(b_count):
        roll = rolls[b]
        if roll is None:
            continue
        ev = detect_events(values[b], roll, config)
        fail[b], t_end[b] = ev.failure, ev.step_time
        n = min(_grid_samples(int(failure[b]), jax_rolls[b]), roll.q.shape[0])
        diff = np.abs(jax_rolls[b].q[:n] - roll.q[:n]).max(axis=-1)
        err[b] = float(diff.max()) if n else math.nan
        compared[b] = n
        if b == 0:
            history = diff
        if ev.failure in touch and int(failure[b]) in touch:
            td[b] = ev.step_time - float(step_time[b])
    return BackendCheck(engine=name, max_angle_error_rad=err, touchdown_time_error_s=td,
                       failure=fail, step_time=t_end, compared_samples=compared,
                       error_history=history)


def crosscheck_planar(design: Design, config: Config | None = None,
                      engines: Sequence[str] = ("c", "mjx64", "mjx32")) -> PlanarCrosscheck:
    """Compare the JAX model (zoh, f64) with MuJoCo C and MJX over each design's step.

    Args:
        design: one design or a batch (B, ...); validated before anything compiles.
        config: settings of the JAX model (``dt``, ``t_max``); forced to
            ``control_hold="zoh"``, ``precision="f64"`` and ``contact="lenient"`` (the MJX
            chain has no floor: the free release is what it can match).
        engines: any of ``c`` (MuJoCo C, f64), ``mjx64`` and ``mjx32`` (MJX vmapped).

    Returns:
        A :class:`PlanarCrosscheck`. MJX runs for as many steps as the longest JAX step,
        so it covers every design's whole step.

    Raises:
        ValueError: an invalid design, an unknown engine, or ``jax_enable_x64`` off.
    """
    unknown = [e for e in engines if e not in BACKENDS]
    if unknown or not engines:
        raise ValueError(f"engines = {list(engines)!r} is invalid; allowed: "
                         f"{', '.join(BACKENDS)} (at least one)")
    # the MJX chain has no floor: the free (paper-compatible) release is what it can match
    config = (config or Config()).replace(control_hold=ControlHold.ZOH, precision="f64",
                                          contact=Contact.LENIENT)
    config.check_runtime()
    validate_design(design)
    singles = split_designs(design)
    values = [design_values(d) for d in singles]
    batch = stack_designs(singles) if not design.batch_shape else design
    result, jax_rolls = jax_rollouts(batch, config)
    failure = np.asarray(result.failure, dtype=int)
    step_time = np.asarray(result.step_time, dtype=np.float64)
    q0, feasible = start_angles(batch)
    ok = np.flatnonzero(feasible)
    n_steps = max([jax_rolls[b].q.shape[0] - 1 for b in ok], default=1)
    n_steps = max(1, min(n_steps, modes.n_steps(config)))
    checks: dict[str, BackendCheck] = {}
    rollouts: dict[str, list[Rollout | None]] = {}
    for key in dict.fromkeys(engines):
        name, precision = BACKENDS[key]
        rolls: list[Rollout | None] = [None] * len(singles)
        if key == "c":
            for b in ok:
                rolls[b] = rollout_c(singles[b], config, q0=q0[b])
        elif len(ok):
            sub = stack_designs([singles[b] for b in ok])
            for b, r in zip(ok, rollout_mjx(sub, config, precision, q0=q0[ok],
                                            n_steps=n_steps), strict=True):
                rolls[b] = r
        checks[name] = _compare(name, values, failure, step_time, jax_rolls, rolls, config)
        rollouts[name] = rolls
    return PlanarCrosscheck(design=batch, config=config, failure=failure,
                            step_time=step_time, checks=checks, jax_rollouts=jax_rolls,
                            engine_rollouts=rollouts)


def control_hold_study(design: Design, dts: Sequence[float] = (4e-3, 2e-3, 1e-3, 5e-4),
                       config: Config | None = None) -> dict[str, Any]:
    """How far zero-order hold moves the JAX model's step, as a function of ``dt``.

    For each ``dt`` the single design is simulated with ``control_hold`` continuous and
    zoh (f64); the difference is the max over the common samples of ``|q_zoh - q_cont|``
    and the step-time difference. The order is the least-squares slope of
    ``log(diff)`` on ``log(dt)`` (first order expected: the held torque lags by up to
    ``dt``).

    Returns:
        ``{"rows": [{"dt", "max_angle_diff_rad", "step_time_diff_s"}], "order": slope}``.
    """
    if design.batch_shape:
        raise ValueError("control_hold_study takes a single design")
    base = (config or Config()).replace(precision="f64")
    base.check_runtime()
    validate_design(design)
    rows = []
    for dt in dts:
        cfg = dataclasses.replace(base, dt=float(dt))
        res_c, roll_c = jax_rollouts(design, cfg.replace(control_hold="continuous"))
        res_z, roll_z = jax_rollouts(design, cfg.replace(control_hold="zoh"))
        n = min(_grid_samples(int(res_c.failure[0]), roll_c[0]),
                _grid_samples(int(res_z.failure[0]), roll_z[0]))
        diff = float(np.abs(roll_c[0].q[:n] - roll_z[0].q[:n]).max()) if n else math.nan
        rows.append({"dt": float(dt), "max_angle_diff_rad": diff,
                     "step_time_diff_s": float(res_z.step_time[0] - res_c.step_time[0])})
    x = np.log([r["dt"] for r in rows])
    y = np.log([max(r["max_angle_diff_rad"], 1e-300) for r in rows])
    order = float(np.polyfit(x, y, 1)[0]) if len(rows) > 1 else math.nan
    return {"rows": rows, "order": order}
