"""The walk's posture reset: from the landed configuration to the next step's release pose,
every hinge driven, the three feet held by friction (docs/model.md, "Walking").

The landed model keeps running. Its eight locks are released and all twelve hinges
(:data:`RESET_MOTORS`) become PD position servos. The reset's target is the next step's
release *body pose*: the hub at the next release's hip centre ``H'`` (the next step's
:func:`~strider_jax.crosscheck.mjcf_tripod.tripod_geometry`, moved into this step's frame),
level, turned by the heading change so that its frame is the next step's frame. Each leg's
four hinges keep its foot where it is (damped least squares on the foot site's Jacobian,
the leg's one redundant DOF resolved by the smallest joint motion), solved at
``WAYPOINTS`` hub poses along the straight line and slerp from the settled pose; the joint
references follow the waypoints with quintic time scaling
``s(t) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``, then hold.

This is the change of roles: the leg that swung becomes a stance leg and the rear leg
named by the path letter becomes the next swing leg, by moving the hub (and with it the
hip links) over the next stance line, the abductors and rotators turning the hip links.
What it leaves out: the landed model's legs are role-shaped (stance legs straight with a
lateral hip link, the swing leg jointed with its hip link along ``e_2``), so the legs'
internal posture at the end of the reset is not the next model's; the next step starts
from a fresh model at rest in its release pose on the same feet, and the hand-over error
(CG and hub, reset end against the next release) is reported.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from strider_jax.crosscheck.mjcf_tripod import ACTUATORS, LOCKED

__all__ = ["RESET_MOTORS", "JOINT_LIMIT", "WAYPOINTS", "reset_motor_limits", "leg_ik",
           "reset_path", "knee_bends"]

RESET_MOTORS: tuple[str, ...] = ACTUATORS + LOCKED
"""Every hinge, in the ``ctrl`` order of a model built with ``all_motors=True``."""
JOINT_LIMIT = math.radians(150.0)
"""Largest hinge excursion from its release angle during a reset [rad]; a knee also may
not straighten through 0 against the way it bent at landing."""
WAYPOINTS = 12
"""Hub poses at which the reset's inverse kinematics is solved."""
_LEGS = (("L", "SL"), ("R", "SR"), ("S", "F"))  # leg, foot site
_IK_TOL = 1e-6  # m, foot-site residual of a solved waypoint
_IK_REACH = 1e-4  # m, residual above which the hub pose is out of a leg's reach


def reset_motor_limits(rotator: float, flexure: float) -> np.ndarray:
    """Torque limits of :data:`RESET_MOTORS` [N m], (12,): abductors and rotators
    ``tau_max_rotator``, flexures and knees ``tau_max_flexure``."""
    return np.array([rotator if n.split("_")[0] in ("abductor", "rotator") else flexure
                     for n in RESET_MOTORS])


def _leg_dofs(model: Any) -> list[np.ndarray]:
    return [np.array([model.joint(f"{j}_{leg}").dofadr[0]
                      for j in ("abductor", "rotator", "flexure", "knee")]) for leg, _ in _LEGS]


def _leg_qadr(model: Any) -> list[np.ndarray]:
    return [np.array([model.joint(f"{j}_{leg}").qposadr[0]
                      for j in ("abductor", "rotator", "flexure", "knee")]) for leg, _ in _LEGS]


def leg_ik(model: Any, data: Any, hub_pos: np.ndarray, hub_quat: np.ndarray,
           feet: np.ndarray, iterations: int = 60) -> float:
    """Put the hub at ``(hub_pos, hub_quat)`` and solve every leg's hinges so that its foot
    site is at ``feet`` (3, 3) (legs L, R, S) [m]; ``data.qpos`` is updated in place.

    Damped least squares ``dq = J^T (J J^T + lambda^2)^-1 e`` on each leg's 3x4 site
    Jacobian (``lambda`` = 1e-3 m). Returns the largest foot residual [m].
    """
    import mujoco

    data.qpos[:3], data.qpos[3:7] = hub_pos, hub_quat
    dofs, qadr = _leg_dofs(model), _leg_qadr(model)
    sites = [model.site(s).id for _, s in _LEGS]
    jac = np.zeros((3, model.nv))
    worst = math.inf
    for _ in range(iterations):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        worst = 0.0
        for j in range(3):
            err = feet[j] - data.site_xpos[sites[j]]
            worst = max(worst, float(np.linalg.norm(err)))
            mujoco.mj_jacSite(model, data, jac, None, sites[j])
            block = jac[:, dofs[j]]
            step = block.T @ np.linalg.solve(block @ block.T + 1e-6 * np.eye(3), err)
            data.qpos[qadr[j]] += step
        if worst < _IK_TOL:
            break
    mujoco.mj_kinematics(model, data)
    return max(float(np.linalg.norm(feet[j] - data.site_xpos[sites[j]])) for j in range(3))


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        out = a + u * (b - a)
        return out / np.linalg.norm(out)
    theta = math.acos(dot)
    return (math.sin((1 - u) * theta) * a + math.sin(u * theta) * b) / math.sin(theta)


def knee_bends(model: Any, data: Any) -> np.ndarray:
    """Signed bend of each leg's knee about its hinge axis (thigh to shank), (3,) [rad]."""
    import mujoco

    mujoco.mj_kinematics(model, data)
    out = np.zeros(3)
    for j, (leg, site) in enumerate(_LEGS):
        hip = data.xpos[model.body(f"thigh_{leg}").id]
        knee = data.xpos[model.body(f"shank_{leg}").id]
        foot = data.site_xpos[model.site(site).id]
        axis = data.xaxis[model.joint(f"knee_{leg}").id]
        a, b = knee - hip, foot - knee
        out[j] = math.atan2(float(np.dot(np.cross(a, b), axis)), float(np.dot(a, b)))
    return out


def reset_path(model: Any, data: Any, hub_pos: np.ndarray, hub_quat: np.ndarray
               ) -> tuple[np.ndarray | None, str | None]:
    """Hinge references (WAYPOINTS + 1, 12) in :data:`RESET_MOTORS` order from the current
    pose to the target hub pose, the feet kept where they are.

    Returns ``(path, None)``, or ``(None, "reset_joint_limit")`` when a waypoint is out of
    a leg's reach, a hinge would move more than :data:`JOINT_LIMIT` from its release angle
    or a knee would straighten through 0 against its landed bend. ``data`` is restored.
    """
    import mujoco

    saved = data.qpos.copy()
    mujoco.mj_kinematics(model, data)
    feet = np.array([data.site_xpos[model.site(s).id].copy() for _, s in _LEGS])
    bend0 = knee_bends(model, data)
    p0, quat0 = data.qpos[:3].copy(), data.qpos[3:7].copy()
    adr = np.array([model.joint(n).qposadr[0] for n in RESET_MOTORS])
    path = [data.qpos[adr].copy()]
    why = None
    for k in range(1, WAYPOINTS + 1):
        u = k / WAYPOINTS
        res = leg_ik(model, data, p0 + u * (hub_pos - p0), _slerp(quat0, hub_quat, u), feet)
        q = data.qpos[adr].copy()
        bend = knee_bends(model, data)
        through = np.any((np.abs(bend0) > math.radians(1.0)) & (np.sign(bend) != np.sign(bend0)))
        if res > _IK_REACH or np.any(np.abs(q) > JOINT_LIMIT) or through:
            why = "reset_joint_limit"
            break
        path.append(q)
    data.qpos[:] = saved
    mujoco.mj_kinematics(model, data)
    return (None, why) if why else (np.array(path), None)
