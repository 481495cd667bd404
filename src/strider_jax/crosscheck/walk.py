"""A walk of the 3D tripod: steps released as today, each followed by a settle and a
posture reset with the three feet held by friction, the next swing leg chosen by the path.

One step ``k`` of a walk (every rule and assumption: ``docs/model.md``, "Walking"):

1. **Release.** The tripod MJCF (:func:`~strider_jax.crosscheck.mjcf_tripod.tripod_mjcf`)
   is built in the step's own frame from its *release triangle*: the two stance feet at
   ``(0, e +- w, 0)`` and the swing foot at ``(-d, 0, 0)``. Step 1 is the design's own
   release (``e = 0``, ``w = d / sqrt(3)``, the planar start pose), so with rod legs
   (``legs = "rod"``) it is exactly today's 3D single step (the default jointed legs step
   close to it). Later steps keep the collinear pelvis and thigh
   (``q_2 = q_3``) and either the design's release shank angle ``q_4`` (``release =
   "shank"``) or its ``cg_offset`` (``"cg"``), solving the rest so that the swing foot lies
   on the landed foot (:func:`release_angles`).
2. **Step.** The step controller runs until touchdown, exactly as
   :func:`~strider_jax.crosscheck.tripod.rollout_tripod_c` (the model carries a motor on
   every hinge, off until the reset); the step is scored by
   :func:`~strider_jax.crosscheck.tripod.tripod_step` (a failed step ends the walk with
   its code: ``fell``, ``landed_behind``, ``no_touchdown``, ...). :func:`tip_energy` says
   whether the touchdown's momentum vaults the robot over the landed foot.
3. **Settle.** For at most ``settle`` seconds the four motors (two stance rotators, swing
   flexure, swing knee) hold the touchdown joint angles under PD (``reset_kp``,
   ``reset_kd``), torques saturated at the motor limits. The hub must come to rest (speed
   below ``settle_speed`` over a 0.05 s window) with the three feet on the ground over the
   window, without falling (``not_settled``, ``fell``). The next step needs its swing foot
   to pass between its stance feet (``bad_triangle``) and a release pose
   (``infeasible_start``).
4. **Reset and change of roles** (:mod:`~strider_jax.crosscheck.walk_reset`). The locks are
   released and every hinge is driven under PD along inverse-kinematics waypoints (quintic
   time scaling over ``reset_time``, then ``hold_time``) that carry the hub to the next
   release's hub pose, short of it so that the CG rests ``reset_cg_margin`` behind the next
   stance line, the three feet held by friction. The legs (``WalkOptions.legs``):
   ``jointed`` (default) gives every leg the same hinges with the abductors in the hub's
   plane, so the stance leg the path names can swing next; ``rod`` is the cross-check's
   model; ``identical`` also puts ``l3``, ``l4`` on the stance legs
   (:func:`jointed_design`). It fails with ``reset_joint_limit`` (a waypoint out of a leg's
   reach, a hinge beyond its excursion limit, a knee through straight), ``reset_torque`` (a
   PD torque above its motor limit), ``reset_slip`` (a foot's contact point sliding more
   than ``slip_tol``) or ``fell`` (the hub down, a foot off the ground for a 0.05 s window).
   ``reset = "ideal"`` skips it.
5. **Next.** The next swing leg is one of the two rear feet, chosen by the path letter:
   ``L`` swings the right rear leg (new stance pair: left rear foot and landed foot, the
   walk turns 60 deg left for an equilateral triangle), ``R`` the left rear leg. The next
   step starts from a fresh model (its legs shaped for their new roles) at rest in its
   release pose on the feet where the reset left them.

Per step the report gives stride, heading and heading change, step time, landing triangle
(side lengths and angles against the equilateral triangle of the first release), impact
speed, reset peak torques and slip, and the failure label; per walk the number of steps
taken (a step counts when it, its settle and its reset succeed) and the feet and CG path
from above.

The step-to-step map of the straight gait (:func:`step_map`): the release triangle
``x = (w, d, e)`` of one step to the next one's (mirrored, ``e -> -e``, so that the map of
the alternating ``L R L R`` gait is autonomous), its fixed point by Newton iterations with
a forward-difference Jacobian, and the Jacobian's eigenvalues there. A design whose
largest eigenvalue modulus is ``>= 1`` is not self-correcting.

Example:
    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from strider_jax import make_design
    >>> from strider_jax.crosscheck.walk import walk
    >>> w = walk(make_design(shank_angle0_deg=-14.0), steps=3)  # doctest: +SKIP
    >>> w.steps_taken, w.failure  # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from strider_jax.core.config import is_real, plain_numbers
from strider_jax.core.design import Design, validate_design
from strider_jax.core.failure import Failure
from strider_jax.core.gait import PATH_WORDS, path_letters
from strider_jax.crosscheck._common import DesignValues, design_values, unstable
from strider_jax.crosscheck.mjcf_tripod import (
    ACTUATORS,
    InfeasibleStart,
    TripodOptions,
    tripod_model,
)
from strider_jax.crosscheck.tripod import (
    TripodRollout,
    TripodStep,
    _layout,
    release_loop,
    tripod_step,
)
from strider_jax.crosscheck.walk_reset import RESET_MOTORS

__all__ = [
    "PATH_WORDS",
    "RESET_FAILURES",
    "WalkOptions",
    "Triangle",
    "WalkStep",
    "Walk",
    "StepMap",
    "path_letters",
    "release_angles",
    "walk",
    "fixed_point",
    "step_map",
    "walk_table",
    "walk_designs",
    "jointed_design",
    "STANCE_KNEE_DEG",
    "LEGS",
    "WALK_COLUMNS",
    "tip_energy",
]

RESET_FAILURES: dict[str, str] = {
    "not_settled": "the robot was still moving at the end of the settle phase",
    "reset_joint_limit": "the reset target is beyond the swing leg's reach or would "
    "straighten the knee through 0",
    "reset_torque": "a reset PD torque exceeded the motor limit",
    "reset_slip": "a foot's contact point slid more than slip_tol during the reset",
    "bad_triangle": "the next swing foot's perpendicular onto the next stance line falls "
    "outside the stance feet (the landing triangle is obtuse there): it cannot swing "
    "between them",
}
"""Walk failure labels beyond :class:`~strider_jax.Failure`'s, with their messages."""

_SIDES = (("SL", "L"), ("SR", "R"), ("F", "S"))  # foot site, leg
LEGS: dict[str, tuple[str, str]] = {"jointed": ("rod", "body"),
                                    "identical": ("jointed", "body"),
                                    "rod": ("rod", "vertical")}
"""``WalkOptions.legs`` -> the tripod's ``(stance_legs, abductor_axis)``."""
_WINDOW = 0.05  # s, settle check interval
_CG_ITERATIONS = 4  # reset target: iterations putting the landed model's CG on its margin


@dataclass(frozen=True)
class WalkOptions:
    """Static settings of a walk.

    Attributes:
        tripod: the 3D model's settings (:class:`TripodOptions`; its ``t_max`` bounds
            each step's swing, its ``mode`` must be ``step``).
        settle: longest settle phase after touchdown [s], in (0, 10]: the motors hold
            the touchdown angles until the hub's speed and angular speed stay below
            ``settle_speed`` for a whole 0.05 s window (at least one), else
            ``not_settled``.
        reset_time: duration ``T`` of the quintic reset trajectories [s], in (0, 10].
        hold_time: hold at the reset target before the next release [s], in [0, 5].
        reset_kp: reset PD stiffness [N m/rad], in (0, 1e5].
        reset_kd: reset PD damping [N m s/rad], in [0, 1e4].
        settle_speed: the hub counts as at rest below this speed [m/s] and angular
            speed [rad/s], in (0, 10].
        slip_tol: largest allowed contact-point slide of a foot over the reset and its
            hold [m], in (0, 1] (the slide while settling is reported, not a failure).
        reset_cg_margin: the reset stops with the hub short of the next release's hub so
            that the CG rests this far behind the next stance line, inside the support (the
            release pose itself tips: its CG is past the stance line) [m], in [0, 0.5].
            Jointed legs: the shortfall is iterated until the landed model's own CG at the
            reset path's last pose is there; rod legs: the next release CG's distance past
            its stance line plus the margin (its CG in the next step's model).
        release: how a later step's release pose meets its triangle's ``d``: ``shank``
            keeps the design's release shank angle ``q_4`` (the CG offset is an outcome),
            ``cg`` keeps the design's ``cg_offset`` (``q_4`` is an outcome); both keep
            ``q_2 = q_3`` (:func:`release_angles`).
        reset: ``simulated`` (the posture reset and role change run in the landed model,
            :mod:`~strider_jax.crosscheck.walk_reset`) or ``ideal`` (no reset is simulated:
            the next step starts at rest in its release pose on the settled feet, as if the
            role change were free; a bound on what a better reset could reach).
        legs: the legs of every step's model (sets :class:`TripodOptions`'s
            ``stance_legs`` and ``abductor_axis``): ``jointed`` (default: the three legs
            have the same hinges, each abductor turning its hip link within the hub's
            plane, ``abductor_axis = "body"``, so the stance leg the path names can point
            its hip link down its leg and swing next; the stance legs keep the rod's
            length, Table 2's stance triangle ``l1``, their joints locked during the step),
            ``identical`` (also the swing leg's thigh ``l3`` and shank ``l4`` on the stance
            legs, ``stance_legs = "jointed"``, which sets ``l1`` from the legs:
            :func:`jointed_design`) or ``rod`` (the cross-check's model, vertical
            abductors: the first step is bit-identical to the 3D single step, but a stance
            leg's horizontal hip link leaves it too short for the swing role).
    """

    tripod: TripodOptions = field(default_factory=TripodOptions)
    settle: float = 8.0
    reset_time: float = 3.0
    hold_time: float = 0.2
    reset_kp: float = 5000.0
    reset_kd: float = 200.0
    settle_speed: float = 0.05
    slip_tol: float = 0.01
    reset_cg_margin: float = 0.05
    reset: str = "simulated"
    release: str = "shank"
    legs: str = "jointed"

    def __post_init__(self) -> None:
        if not isinstance(self.tripod, TripodOptions):
            raise ValueError(f"tripod = {self.tripod!r} is invalid; allowed: TripodOptions")
        if self.tripod.mode != "step":
            raise ValueError(f"tripod.mode = {self.tripod.mode!r} is invalid for a walk; "
                             "allowed: step")
        if self.release not in ("shank", "cg"):
            raise ValueError(f"release = {self.release!r} is invalid; allowed: shank|cg")
        if self.legs not in LEGS:
            raise ValueError(f"legs = {self.legs!r} is invalid; allowed: {'|'.join(LEGS)}")
        if self.reset not in ("simulated", "ideal"):
            raise ValueError(f"reset = {self.reset!r} is invalid; allowed: simulated|ideal")
        for name, low, high, closed in (("settle", 0.0, 10.0, False),
                                        ("reset_time", 0.0, 10.0, False),
                                        ("hold_time", 0.0, 5.0, True),
                                        ("reset_kp", 0.0, 1e5, False),
                                        ("reset_kd", 0.0, 1e4, True),
                                        ("settle_speed", 0.0, 10.0, False),
                                        ("slip_tol", 0.0, 1.0, False),
                                        ("reset_cg_margin", 0.0, 0.5, True)):
            value = getattr(self, name)
            ok = (is_real(value) and math.isfinite(value) and value <= high
                  and (value >= low if closed else value > low))
            if not ok:
                bracket = "[" if closed else "("
                raise ValueError(f"{name} = {value!r} is invalid; allowed range "
                                 f"{bracket}{low:g}, {high:g}]")
        plain_numbers(self)


@dataclass(frozen=True)
class Triangle:
    """A release triangle in its step's frame (x forward, y left, origin on the stance line
    at the foot of the swing foot's perpendicular).

    Attributes:
        w: half the stance-feet distance [m].
        d: swing foot's distance behind the stance line [m].
        e: lateral offset of the stance feet's midpoint [m].
    """

    w: float
    d: float
    e: float

    def as_array(self) -> np.ndarray:
        return np.array([self.w, self.d, self.e])


def release_angles(v: DesignValues, d: float, q_start: np.ndarray,
                   keep: str = "shank") -> np.ndarray | None:
    """Release angles putting the swing foot on the ground ``d`` behind the stance line.

    Both rules keep ``q_3 = q_2`` and put the foot there,
    ``l_1 e_1 + (l_2 + l_3) e_2 + l_4 e_4 = (-d, 0)`` with ``e_i = (sin q_i, -cos q_i)`` in
    the sagittal x-z plane. ``keep = "shank"``: the design's release shank angle ``q_4``
    stays, ``q_1``, ``q_2`` are solved (the CG offset is an outcome); ``keep = "cg"``: the
    CG stays ``cg_offset`` ahead of the stance line, ``q_1``, ``q_2``, ``q_4`` are solved.
    Newton from the design's start pose ``q_start``. Returns None when no such pose exists
    near it (the leg cannot reach, or the pelvis would not point down and back).
    """
    l1, l2, l3, l4 = v.length
    big = l2 + l3
    cg_offset = v.scalar("cg_offset")

    def residual(x: np.ndarray) -> np.ndarray:
        q1, q2, q4 = x
        foot = [l1 * math.sin(q1) + big * math.sin(q2) + l4 * math.sin(q4) + d,
                -l1 * math.cos(q1) - big * math.cos(q2) - l4 * math.cos(q4)]
        if keep == "shank":
            return np.array(foot)
        return np.array([*foot, _release_cg(v, np.array([q1, q2, q2, q4])) - cg_offset])

    x = np.array([float(q_start[0]), float(q_start[1]), float(q_start[3])])
    free = [0, 1] if keep == "shank" else [0, 1, 2]
    r = residual(x)
    for _ in range(40):
        if np.abs(r).max() < 1e-12:
            break
        jac = np.zeros((len(r), len(free)))
        for j, i in enumerate(free):
            xh = x.copy()
            xh[i] += 1e-7
            jac[:, j] = (residual(xh) - r) / 1e-7
        if abs(np.linalg.det(jac)) < 1e-14:
            return None
        x[free] -= np.linalg.solve(jac, r)
        r = residual(x)
    if np.abs(r).max() > 1e-9 or not (-0.5 * math.pi < x[1] < 0.0):
        return None
    return np.array([x[0], x[1], x[1], x[2]])


@dataclass(frozen=True)
class WalkStep:
    """One step of a walk and the reset after it (world frame: x, y horizontal).

    Attributes:
        index: step number, from 1.
        letter: the path letter that chose this step's swing leg (``-`` for step 1).
        failure: ``ok``, a :class:`~strider_jax.Failure` label of the step, or a
            :data:`RESET_FAILURES` label of its settle/reset.
        step: the 3D step's report (:class:`TripodStep`).
        release: release triangle of the step.
        release_cg_offset: CG ahead of the stance line at release [m].
        origin: step frame's origin in the world, (2,) [m].
        heading: step frame's x axis in the world [rad].
        heading_change: ``heading`` minus the previous step's, wrapped to (-pi, pi] [rad].
        stride: swing foot's horizontal travel, release to touchdown [m].
        step_time: release to touchdown [s].
        impact_speed: swing foot's speed at touchdown [m/s].
        release_feet, landing_feet: feet of legs (L, R, S) at release and after the reset
            (after the settle if the reset did not run), (3, 2) [m] world.
        landing_sides: landing triangle's sides opposite feet L, R, S, (3,) [m].
        landing_angles_deg: its angles at L, R, S, (3,) [deg].
        side_error: largest ``|side / (2 w_1) - 1|`` against the equilateral triangle of
            the first release (side ``2 w_1``) [-].
        angle_error_deg: largest ``|angle - 60|`` [deg].
        touchdown_cg_margin: distance of the CG's ground projection inside the triangle of
            the feet at touchdown (< 0: outside, the robot tips over an edge) [m].
        tip_energy_ratio: the touchdown's vault over the landed foot (:func:`tip_energy`):
            kinetic energy of the rigid robot pitching about the landed foot after a
            plastic impact there, over the energy that lifts its CG above the foot [-];
            >= 1 predicts a fall forward over the landed foot whatever the static
            ``touchdown_cg_margin`` (NaN when the step did not touch down).
        reset_peak_torque: peak |PD torque| of the reset per motor
            (:data:`~strider_jax.crosscheck.walk_reset.RESET_MOTORS` order: every hinge),
            (12,) [N m].
        settle_peak_torque: the same during the settle (saturated, not a failure), (4,).
        settle_slip: largest contact-point slide of a foot while settling [m].
        reset_slip: largest contact-point slide of a foot over the reset and hold [m].
        reset_error: largest joint tracking error at the end of the reset [rad].
        reset_hub_error: hub's distance from the next release's hip centre at the end of
            the reset [m].
        handover_cg_error: CG's distance at the end of the reset from the CG of the next
            step's model at rest in its release pose [m] (the legs' internal posture that
            the role-shaped model cannot match; see the module docstring).
        cg: CG path of the step, settle and reset, (M, 3) [m] world.
        qpos: MuJoCo ``qpos`` of the step's model at every timestep of the step, settle
            and reset, (M, nq), in the step's frame (for rendering).
        model: the step's ``mujoco.MjModel`` (for rendering; None when not kept).
    """

    index: int
    letter: str
    failure: str
    step: TripodStep
    release: Triangle
    release_cg_offset: float
    origin: np.ndarray
    heading: float
    heading_change: float
    stride: float
    step_time: float
    impact_speed: float
    release_feet: np.ndarray
    landing_feet: np.ndarray
    landing_sides: np.ndarray
    landing_angles_deg: np.ndarray
    side_error: float
    angle_error_deg: float
    touchdown_cg_margin: float
    tip_energy_ratio: float
    reset_peak_torque: np.ndarray
    settle_peak_torque: np.ndarray
    settle_slip: float
    reset_slip: float
    reset_error: float
    reset_hub_error: float
    handover_cg_error: float
    cg: np.ndarray
    qpos: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    model: Any = field(default=None, repr=False)

    def to_row(self) -> dict[str, Any]:
        """A flat table row (scalars; feet and triangle as ``*_L``/``_R``/``_S`` columns)."""
        row: dict[str, Any] = {
            "step": self.index, "letter": self.letter, "failure": self.failure,
            "step_failure": Failure(self.step.failure).label,
            "stride": self.stride, "step_time": self.step_time,
            "impact_speed": self.impact_speed,
            "heading_deg": math.degrees(self.heading),
            "heading_change_deg": math.degrees(self.heading_change),
            "release_w": self.release.w, "release_d": self.release.d,
            "release_e": self.release.e, "release_cg_offset": self.release_cg_offset,
            "side_error": self.side_error, "angle_error_deg": self.angle_error_deg,
            "touchdown_cg_margin": self.touchdown_cg_margin,
            "tip_energy_ratio": self.tip_energy_ratio,
            "settle_slip": self.settle_slip, "reset_slip": self.reset_slip,
            "reset_error": self.reset_error, "reset_hub_error": self.reset_hub_error,
            "handover_cg_error": self.handover_cg_error,
            "end_lean_deg": self.step.end_lean_deg,
        }
        for j, leg in enumerate("LRS"):
            row[f"release_x_{leg}"], row[f"release_y_{leg}"] = self.release_feet[j]
            row[f"landing_x_{leg}"], row[f"landing_y_{leg}"] = self.landing_feet[j]
            row[f"landing_side_{leg}"] = self.landing_sides[j]
            row[f"landing_angle_{leg}_deg"] = self.landing_angles_deg[j]
        for a, name in enumerate(ACTUATORS):
            row[f"settle_peak_torque_{name}"] = self.settle_peak_torque[a]
        for a, name in enumerate(RESET_MOTORS):
            row[f"reset_peak_torque_{name}"] = self.reset_peak_torque[a]
        return row


@dataclass(frozen=True)
class Walk:
    """A walk of one design.

    Attributes:
        steps: the steps attempted, in order (the last one failed unless ``failure`` is ok).
        steps_requested: N.
        steps_taken: steps that succeeded with their reset.
        failure: ``ok`` or the label that ended the walk.
        path: the path letters of steps 2..N.
        wall_s: host wall time of the walk [s].
    """

    steps: list[WalkStep]
    steps_requested: int
    steps_taken: int
    failure: str
    path: str
    wall_s: float

    def table(self) -> Any:
        """One row per step (pandas DataFrame)."""
        import pandas as pd

        return pd.DataFrame([s.to_row() for s in self.steps])

    def trace(self) -> Any:
        """CG path from above: columns ``step``, ``x``, ``y``, ``z`` (pandas DataFrame)."""
        import pandas as pd

        parts = [pd.DataFrame({"step": s.index, "x": s.cg[:, 0], "y": s.cg[:, 1],
                               "z": s.cg[:, 2]}) for s in self.steps if len(s.cg)]
        return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(
            columns=["step", "x", "y", "z"])

    def to_json(self) -> dict[str, Any]:
        """Per walk and per step, JSON types."""
        return {"steps_requested": self.steps_requested, "steps_taken": self.steps_taken,
                "failure": self.failure, "path": self.path, "wall_s": self.wall_s,
                "steps": [_clean(s.to_row()) for s in self.steps]}


def _clean(row: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in row.items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


# --------------------------------------------------------------------------- geometry


def _rot(heading: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s], [s, c]])


def _wrap(a: float) -> float:
    return float(math.atan2(math.sin(a), math.cos(a)))


def _next_frame(feet: np.ndarray, letter: str) -> tuple[np.ndarray, float, Triangle, np.ndarray]:
    """The next step's frame from feet (L, R, S) (3, 2) world and the path letter.

    Returns ``(origin (2,), heading, Triangle, order)`` with ``order`` the indices into
    ``feet`` of the next step's (left stance, right stance, swing) feet.
    """
    swing = 1 if letter == "L" else 0  # L: the right rear leg swings
    pair = [0 if swing == 1 else 1, 2]
    a, c, b = feet[pair[0]], feet[pair[1]], feet[swing]
    u = (c - a) / np.linalg.norm(c - a)
    normal = np.array([-u[1], u[0]])
    if np.dot(b - a, normal) > 0.0:
        normal = -normal  # forward: away from the swing foot
    origin = a + np.dot(b - a, u) * u
    heading = math.atan2(normal[1], normal[0])
    left = np.array([-normal[1], normal[0]])
    ya, yc = np.dot(a - origin, left), np.dot(c - origin, left)
    order = np.array([pair[0], pair[1], swing]) if ya > yc else np.array([pair[1], pair[0],
                                                                          swing])
    tri = Triangle(w=float(0.5 * abs(ya - yc)), d=float(np.dot(origin - b, normal)),
                   e=float(0.5 * (ya + yc)))
    return origin, heading, tri, order


def _triangle_shape(feet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sides opposite each foot and angles at each foot [deg], (3,) each."""
    sides = np.array([np.linalg.norm(feet[(j + 1) % 3] - feet[(j + 2) % 3]) for j in range(3)])
    angles = []
    for j in range(3):
        p, q = feet[(j + 1) % 3] - feet[j], feet[(j + 2) % 3] - feet[j]
        cos = np.dot(p, q) / max(np.linalg.norm(p) * np.linalg.norm(q), 1e-12)
        angles.append(math.degrees(math.acos(float(np.clip(cos, -1.0, 1.0)))))
    return sides, np.array(angles)


def _support_margin(feet: np.ndarray, point: np.ndarray) -> float:
    """Signed distance of ``point`` (2,) from the edges of the triangle ``feet`` (3, 2):
    the smallest over the edges, > 0 inside [m]."""
    centre = feet.mean(axis=0)
    out = math.inf
    for j in range(3):
        a, b = feet[j], feet[(j + 1) % 3]
        edge = b - a
        normal = np.array([-edge[1], edge[0]]) / max(float(np.linalg.norm(edge)), 1e-12)
        if np.dot(centre - a, normal) < 0.0:
            normal = -normal
        out = min(out, float(np.dot(point - a, normal)))
    return out


def _sagittal(pts: dict[str, np.ndarray]) -> np.ndarray:
    """Planar angles ``atan2(dx, -dz)`` of O->H, H->P, P->K, K->F, (4,) [rad]."""
    o = 0.5 * (pts["SL"] + pts["SR"])
    chain = [o, pts["H"], pts["P"], pts["K"], pts["F"]]
    return np.array([math.atan2(b[0] - a[0], -(b[2] - a[2])) for a, b in zip(chain[:-1],
                                                                              chain[1:],
                                                                              strict=True)])


# --------------------------------------------------------------------------- simulation


class _Sim:
    """One step's MuJoCo model and state (host float64), in the step's frame."""

    def __init__(self, design: Design, v: DesignValues, options: TripodOptions,
                 q0: np.ndarray) -> None:
        import mujoco

        self.mj = mujoco
        self.v, self.options = v, options
        self.model = tripod_model(design, options, q0)
        self.data = mujoco.MjData(self.model)
        self.layout = _layout(self.model)
        self.sites = {s: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, s)
                      for s in ("H", "P", "K", "F", "SL", "SR")}
        self.qadr = np.array(self.layout.qpos)
        self.dadr = np.array(self.layout.dof)

    def step_phase(self) -> TripodRollout:
        """:func:`~strider_jax.crosscheck.tripod.rollout_tripod_c`'s loop (``tail = 0``),
        keeping the state."""
        return release_loop(self.model, self.data, self.v, self.options)

    def points(self) -> dict[str, np.ndarray]:
        self.mj.mj_kinematics(self.model, self.data)
        return {s: self.data.site_xpos[i].copy() for s, i in self.sites.items()}

    def contact_velocity(self) -> np.ndarray:
        """Horizontal velocity of each foot's contact point ``v + omega x (-r z)``,
        (3, 2) [m/s], feet (L, R, S)."""
        res = np.zeros(6)
        out = np.zeros((3, 2))
        down = np.array([0.0, 0.0, -self.options.foot_radius])
        for j, (site, _) in enumerate(_SIDES):
            self.mj.mj_objectVelocity(self.model, self.data, self.mj.mjtObj.mjOBJ_SITE,
                                      self.sites[site], res, 0)
            out[j] = (res[3:] + np.cross(res[:3], down))[:2]
        return out

    def servo(self, walk: WalkOptions, limits: np.ndarray | None, motors: int = 4) -> None:
        """Turn the first ``motors`` motors into PD position servos (the others off).

        ``force = kp (ctrl - theta) - kd omega`` (MuJoCo affine bias), so ``ctrl = ref +
        (kd / kp) ref_dot`` tracks ``ref`` with the feed-forward rate; the integrator
        becomes ``implicitfast`` so the servo damping is integrated implicitly (explicit
        Euler with these gains on the closed chain through the feet diverges). With
        ``limits`` the forces saturate there (settle); without, they are free (reset) and
        checked afterwards.
        """
        m, mj = self.model, self.mj
        m.opt.integrator = mj.mjtIntegrator.mjINT_IMPLICITFAST
        for a in range(m.nu):
            on = a < motors
            m.actuator_gainprm[a, 0] = walk.reset_kp if on else 0.0
            m.actuator_biastype[a] = mj.mjtBias.mjBIAS_AFFINE
            m.actuator_biasprm[a, :3] = ((0.0, -walk.reset_kp, -walk.reset_kd) if on
                                         else (0.0, 0.0, 0.0))
            finite = on and limits is not None and math.isfinite(limits[a])
            m.actuator_forcelimited[a] = 1 if finite else 0
            if finite:
                m.actuator_forcerange[a] = (-limits[a], limits[a])

    def reset_phase(self, path: np.ndarray, walk: WalkOptions) -> dict[str, Any]:
        """Every hinge tracks ``path`` (waypoints, (W + 1, 12), :data:`RESET_MOTORS`) with
        quintic time scaling over ``reset_time``, then holds its end for ``hold_time``;
        the locks are released (the feet are held by friction only)."""
        from strider_jax.crosscheck.walk_reset import RESET_MOTORS

        mj, m, d = self.mj, self.model, self.data
        d.eq_active[:] = 0
        self.servo(walk, None, motors=len(RESET_MOTORS))
        qadr = np.array([m.joint(n).qposadr[0] for n in RESET_MOTORS])
        dadr = np.array([m.joint(n).dofadr[0] for n in RESET_MOTORS])
        dt, n_way = self.options.dt, len(path) - 1
        n_move = max(1, round(walk.reset_time / dt))
        n = n_move + round(walk.hold_time / dt)
        peak, slide = np.zeros(len(qadr)), np.zeros((3, 2))
        worst_slip, min_hub = 0.0, math.inf
        cg, qpos = [], []
        hub = m.body("hub").id
        lead = walk.reset_kd / walk.reset_kp
        tail, speed = max(1, round(_WINDOW / dt)), 0.0
        touch = [self.layout.slices()[f"touch_{f}"].start for f, _ in _SIDES]
        off, longest_off = np.zeros(3), 0.0  # s each foot has been off the ground
        for k in range(n):
            u = min(k / n_move, 1.0)
            blend = 10 * u**3 - 15 * u**4 + 6 * u**5
            rate = (30 * u**2 - 60 * u**3 + 30 * u**4) / walk.reset_time if k < n_move else 0.0
            x = blend * n_way
            i = min(int(x), n_way - 1)
            seg = path[i + 1] - path[i]
            ref = path[i] + (x - i) * seg
            d.ctrl[:] = ref + lead * seg * n_way * rate
            mj.mj_step(m, d)
            if unstable(d) or not np.all(np.isfinite(d.qpos)):
                return {"failure": "diverged", "peak": peak, "slip": worst_slip, "cg": cg,
                        "qpos": qpos, "min_hub": -math.inf, "speed": math.inf,
                        "lifted": True, "error": math.inf}
            tau = walk.reset_kp * (d.ctrl - d.qpos[qadr]) - walk.reset_kd * d.qvel[dadr]
            peak = np.maximum(peak, np.abs(tau))
            slide += self.contact_velocity() * dt
            worst_slip = max(worst_slip, float(np.linalg.norm(slide, axis=1).max()))
            min_hub = min(min_hub, float(d.xpos[hub][2]))
            off = np.where([d.sensordata[i] > 0.0 for i in touch], 0.0, off + dt)
            longest_off = max(longest_off, float(off.max()))
            cg.append(d.subtree_com[hub].copy())
            qpos.append(d.qpos.copy())
            if k >= n - tail:
                speed = max(speed, float(np.linalg.norm(d.qvel[:3])),
                            float(np.linalg.norm(d.qvel[3:6])))
        return {"failure": None, "peak": peak, "slip": worst_slip, "cg": cg, "qpos": qpos,
                "min_hub": min_hub, "speed": speed, "lifted": longest_off >= _WINDOW,
                "error": float(np.abs(d.qpos[qadr] - path[-1]).max())}

    def pd_phase(self, start: np.ndarray, goal: np.ndarray, duration: float, hold: float,
                 walk: WalkOptions, limits: np.ndarray, saturate: bool,
                 slide: np.ndarray | None = None) -> dict[str, Any]:
        """Quintic PD tracking from ``start`` to ``goal`` joint angles (ACTUATORS order);
        ``slide`` (3, 2): each foot's contact-point slide so far [m] (a phase in several
        calls), returned updated with the largest foot slide, ``slip``."""
        mj, m, d = self.mj, self.model, self.data
        self.servo(walk, limits if saturate else None)
        dt = self.options.dt
        n_move = max(1, round(duration / dt)) if duration > 0 else 0
        n = n_move + round(hold / dt)
        peak = np.zeros(4)
        slide = np.zeros((3, 2)) if slide is None else np.array(slide)
        worst_slip, min_hub, max_lean = 0.0, math.inf, 0.0
        cg, qpos = [], []
        hub = m.body("hub").id
        lead = walk.reset_kd / walk.reset_kp
        tail, speed = max(1, round(_WINDOW / dt)), 0.0  # speed: max over the last window
        touch = [self.layout.slices()[f"touch_{f}"].start for f, _ in _SIDES]
        down = 3  # fewest feet in contact over the last window
        for k in range(n):
            if k < n_move:
                s = k / n_move
                blend = 10 * s**3 - 15 * s**4 + 6 * s**5
                rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
                ref, ref_d = start + (goal - start) * blend, (goal - start) * rate
            else:
                ref, ref_d = goal, np.zeros(4)
            d.ctrl[:4] = ref + lead * ref_d
            mj.mj_step(m, d)
            if unstable(d) or not np.all(np.isfinite(d.qpos)):
                return {"failure": "diverged", "peak": peak, "slip": worst_slip, "cg": cg,
                        "qpos": qpos, "min_hub": -math.inf, "max_lean": math.inf}
            theta, omega = d.qpos[self.qadr], d.qvel[self.dadr]
            tau = walk.reset_kp * (d.ctrl[:4] - theta) - walk.reset_kd * omega
            peak = np.maximum(peak, np.abs(tau))
            slide += self.contact_velocity() * dt
            worst_slip = max(worst_slip, float(np.linalg.norm(slide, axis=1).max()))
            hub_z = float(d.xpos[hub][2])
            min_hub = min(min_hub, hub_z)
            cg.append(d.subtree_com[hub].copy())
            qpos.append(d.qpos.copy())
            if k >= n - tail:
                speed = max(speed, float(np.linalg.norm(d.qvel[:3])),
                            float(np.linalg.norm(d.qvel[3:6])))
                down = min(down, int(sum(d.sensordata[i] > 0.0 for i in touch)))
            q = _sagittal(self.points())
            max_lean = max(max_lean, abs(math.degrees(_wrap(math.pi - q[0]))))
        error = float(np.abs(d.qpos[self.qadr] - goal).max())
        return {"failure": None, "peak": peak, "slip": worst_slip, "cg": cg, "qpos": qpos,
                "min_hub": min_hub, "max_lean": max_lean, "speed": speed, "error": error,
                "feet_down": down, "slide": slide}


def tip_energy(model: Any, data: Any, site: str = "F") -> tuple[float, float, float]:
    """Can the touchdown's momentum vault the robot over its landed foot?

    The robot taken rigid at its touchdown state, the foot ``site`` taking a plastic
    impact that leaves it pitching about the horizontal axis through the foot along the
    step frame's y (the stance line's direction), the stance feet lifting off: the
    angular momentum about that axis is conserved through the impact,
    ``H_y = [H_cg + M (c - f) x v_cg]_y``, so the robot leaves it with
    ``E = H_y^2 / (2 I_y)``, ``I_y`` the whole robot's moment of inertia about the axis.
    Lifting the CG over the foot takes ``B = M g (rho - h)``, ``rho`` the CG's distance
    from the axis and ``h`` its height above the foot.

    Args:
        model, data: a tripod ``MjModel``/``MjData`` at touchdown (step frame).
        site: the landed foot's site.

    Returns:
        ``(E [J], B [J], E / B [-])``; ``E / B >= 1`` predicts a fall over the foot.
    """
    import mujoco

    mujoco.mj_forward(model, data)
    mujoco.mj_subtreeVel(model, data)
    hub = model.body("hub").id
    foot = data.site_xpos[model.site(site).id]
    cg, mass = data.subtree_com[hub], float(model.body_subtreemass[hub])
    ang = data.subtree_angmom[hub] + mass * np.cross(cg - foot, data.subtree_linvel[hub])
    inertia = 0.0
    for b in range(1, model.nbody):
        rot = data.ximat[b].reshape(3, 3)
        r = data.xipos[b] - foot
        inertia += float((rot @ np.diag(model.body_inertia[b]) @ rot.T)[1, 1]
                         + model.body_mass[b] * (r[0] ** 2 + r[2] ** 2))
    energy = 0.5 * float(ang[1]) ** 2 / inertia
    rel = cg - foot
    barrier = mass * float(-model.opt.gravity[2]) * (math.hypot(rel[0], rel[2]) - rel[2])
    return energy, barrier, energy / barrier if barrier > 0.0 else math.inf


def _to_world(origin: np.ndarray, heading: float, local: np.ndarray) -> np.ndarray:
    """Local (..., 3) points -> world, x-y rotated by ``heading`` and shifted."""
    local = np.asarray(local, float)
    out = local.copy()
    out[..., :2] = local[..., :2] @ _rot(heading).T + origin
    return out


def _to_local(origin: np.ndarray, heading: float, world: np.ndarray) -> np.ndarray:
    world = np.asarray(world, float)
    out = world.copy()
    out[..., :2] = (world[..., :2] - origin) @ _rot(heading)
    return out


@dataclass
class _StepRun:
    failure: str
    step: TripodStep
    cg_margin: float
    tip_ratio: float
    feet: np.ndarray  # (3, 2) local, legs L R S, after settle/reset
    cg: list
    qpos: list
    settle_peak: np.ndarray
    reset_peak: np.ndarray
    settle_slip: float
    slip: float
    error: float
    sim: _Sim | None
    hub_error: float = math.nan
    handover_cg_error: float = math.nan


def _tripod(options: WalkOptions) -> TripodOptions:
    """The walk's tripod settings with its legs (:data:`LEGS`)."""
    stance, abductor = LEGS[options.legs]
    return replace(options.tripod, stance_legs=stance, abductor_axis=abductor)


def _limits(v: DesignValues) -> np.ndarray:
    rot, flex = v.scalar("tau_max_rotator"), v.scalar("tau_max_flexure")
    return np.array([rot, rot, flex, flex])


def _run_step(design: Design, v: DesignValues, tri: Triangle, q0: np.ndarray,
              options: WalkOptions) -> _StepRun:
    """Release, step and settle of one step (the model has a motor on every hinge, off
    until the reset: :func:`_reset`)."""
    tripod = replace(_tripod(options), stance_half_width=tri.w, stance_offset=tri.e,
                     all_motors=True)
    nan4 = np.full(4, math.nan)
    sim = _Sim(design, v, tripod, q0)
    roll = sim.step_phase()
    step = tripod_step(design, roll)
    feet0 = np.array([sim.points()[s][:2] for s, _ in _SIDES])
    step_cg = list(roll.sensor("cg"))
    margin = _support_margin(feet0, roll.sensor("cg")[-1][:2]) if len(roll.t) else math.nan
    if step.failure != int(Failure.OK):
        return _StepRun(Failure(step.failure).label, step, margin, math.nan, feet0, step_cg,
                        list(roll.qpos), nan4, np.full(len(RESET_MOTORS), math.nan),
                        math.nan, math.nan, math.nan, sim)
    limits = _limits(v)
    theta = sim.data.qpos[sim.qadr].copy()
    tip = tip_energy(sim.model, sim.data)[2]
    out = _StepRun("ok", step, margin, tip, feet0, step_cg, list(roll.qpos), np.zeros(4),
                   np.full(len(RESET_MOTORS), math.nan), math.nan, math.nan, math.nan, sim)
    waited, slide = 0.0, None  # the feet's slide over the whole settle, window to window
    while True:
        settle = sim.pd_phase(theta, theta, 0.0, _WINDOW, options, limits, saturate=True,
                              slide=slide)
        waited += _WINDOW
        slide = settle.get("slide")
        out.cg += settle["cg"]
        out.qpos += settle["qpos"]
        out.settle_peak = np.maximum(out.settle_peak, settle["peak"])
        out.settle_slip = settle["slip"] if waited == _WINDOW else max(out.settle_slip,
                                                                       settle["slip"])
        lean_ok = settle["max_lean"] <= options.tripod.max_lean_deg
        if settle["failure"] or settle["min_hub"] <= 0.0 or not lean_ok:
            out.failure = "fell" if settle["failure"] is None else settle["failure"]
            return out
        if settle["speed"] <= options.settle_speed and settle["feet_down"] == 3:
            break
        if waited >= options.settle - 1e-12:
            out.failure = "not_settled"
            return out
    out.feet = np.array([sim.points()[s][:2] for s, _ in _SIDES])
    return out


def _reset(run: _StepRun, v: DesignValues, hub_pos: np.ndarray, hub_quat: np.ndarray,
           options: WalkOptions) -> None:
    """The posture reset of a settled step towards the hub pose ``(hub_pos, hub_quat)``
    (step frame) of the next release (:mod:`~strider_jax.crosscheck.walk_reset`); sets the
    run's reset fields and failure in place."""
    from strider_jax.crosscheck.walk_reset import reset_motor_limits, reset_path

    sim = run.sim
    assert sim is not None
    path, why = reset_path(sim.model, sim.data, hub_pos, hub_quat)
    if why:
        run.failure = why
        return
    limits = reset_motor_limits(v.scalar("tau_max_rotator"), v.scalar("tau_max_flexure"))
    moved = sim.reset_phase(path, options)
    run.cg += moved["cg"]
    run.qpos += moved["qpos"]
    run.reset_peak, run.slip, run.error = moved["peak"], moved["slip"], moved["error"]
    run.feet = np.array([sim.points()[s][:2] for s, _ in _SIDES])
    run.hub_error = float(np.linalg.norm(sim.data.qpos[:3] - hub_pos))
    if moved["failure"]:
        run.failure = moved["failure"]
    elif moved["min_hub"] <= 0.0 or moved["lifted"]:
        run.failure = "fell"
    elif np.any(moved["peak"] > limits):
        run.failure = "reset_torque"
    elif run.slip > options.slip_tol:
        run.failure = "reset_slip"


def _start(design: Design) -> tuple[DesignValues, np.ndarray | None]:
    from strider_jax.crosscheck.planar import start_angles

    validate_design(design)
    if design.batch_shape:
        raise ValueError("walk takes one design; got a batch of shape "
                         f"{tuple(design.batch_shape)}")
    v = design_values(design)
    q, ok = start_angles(design)
    return v, (q[0] if ok[0] else None)


STANCE_KNEE_DEG = 5.0
"""Knee bend of a jointed stance leg at the design's release [deg] (:func:`jointed_design`):
off the straight-leg singularity, so that the knee's bend sense is defined."""


def jointed_design(design: Design, knee_deg: float = STANCE_KNEE_DEG) -> Design:
    """The design with ``l1`` (and ``c1`` in proportion) set by identical legs.

    Table 2's ``l1`` (1.87 m) is the stance *triangle*'s height, not a leg ("L1 != (L3+L4)
    because the stance legs form a triangle to increase the stance width"); a stance leg of
    the swing leg's thigh ``l3`` and shank ``l4`` on its lateral hip link ``l2`` reaches its
    foot ``S = (0, +-w, 0)`` from ``A = H +- l2 y`` only if
    ``l1^2 + (w - l2)^2 = D^2``, ``D = |l3 u + l4 u'|`` its hip-to-foot chord with the knee
    bent ``knee_deg``. So ``l1 = sqrt(D^2 - (w - l2)^2)``, with ``w = d / sqrt(3)`` from the
    release pose of that ``l1`` (fixed-point iterations); ``c1 / l1`` and every other value
    stay. ``m1``, ``I1``: Table 2's (lumped on the legs as in the rod model).

    Raises:
        InfeasibleStart: the design has no release pose.
    """
    from strider_jax.crosscheck.mjcf_tripod import tripod_geometry

    v, q = _start(design)
    bend = math.radians(knee_deg)
    l2, l3, l4 = (float(x) for x in v.length[1:])
    chord = math.sqrt(l3**2 + l4**2 + 2.0 * l3 * l4 * math.cos(bend))
    out = design
    for _ in range(8):
        if q is None:
            raise InfeasibleStart("infeasible_start: no release pose for the jointed-leg "
                                  "design")
        w = tripod_geometry(v, q, TripodOptions()).half_width
        l1 = math.sqrt(max(chord**2 - (w - l2) ** 2, 1e-6))
        if abs(l1 - float(v.length[0])) < 1e-10:
            break
        c1 = float(design.get("c1")) * l1 / float(design.get("l1"))
        out = design.set("l1", l1).set("c1", c1)
        v, q = _start(out)
    return out


def _walk_start(design: Design, options: WalkOptions
                ) -> tuple[Design, DesignValues, np.ndarray | None]:
    """The walk's design (:func:`jointed_design` for jointed legs), its values and release
    angles (None: no release pose)."""
    if options.legs == "identical":
        validate_design(design)
        try:
            design = jointed_design(design)
        except InfeasibleStart:
            v, _ = _start(design)
            return design, v, None
    v, q = _start(design)
    return design, v, q


def _first_triangle(v: DesignValues, q0: np.ndarray, options: TripodOptions) -> Triangle:
    from strider_jax.crosscheck.mjcf_tripod import tripod_geometry

    g = tripod_geometry(v, q0, options)
    return Triangle(w=g.half_width, d=float(-g.F[0]), e=options.stance_offset)


def _release_hip(v: DesignValues, q: np.ndarray) -> np.ndarray:
    """Hip centre at release in its step frame, x-z [m]."""
    l1 = v.length[0]
    return np.array([l1 * math.sin(q[0]), -l1 * math.cos(q[0])])


def walk(design: Design, steps: int = 10, path: str = "straight",
         options: WalkOptions | None = None) -> Walk:
    """Walk one design ``steps`` steps along ``path`` in the 3D tripod (MuJoCo C, f64).

    Args:
        design: a single design (validated before anything is built).
        steps: number of steps N >= 1.
        path: ``straight|left|right`` or L/R letters for steps 2..N (:func:`path_letters`).
        options: :class:`WalkOptions`.

    Returns:
        The :class:`Walk`; a design without a release pose gives zero steps taken and
        ``infeasible_start``, never an exception.

    Raises:
        ValueError: an invalid design, N, path or option; ``jax_enable_x64`` off.
    """
    import time

    options = options or WalkOptions()
    letters = path_letters(path, steps)
    t0 = time.perf_counter()
    design, v, q_start = _walk_start(design, options)
    if q_start is None:
        return Walk([], steps, 0, Failure.INFEASIBLE_START.label, letters,
                    time.perf_counter() - t0)
    w1 = _first_triangle(v, q_start, options.tripod)
    tri, q0 = w1, q_start
    origin, heading, prev_heading = np.zeros(2), 0.0, 0.0
    walked: list[WalkStep] = []
    failure = "ok"
    for k in range(steps):
        try:
            run = _run_step(design, v, tri, q0, options)
        except InfeasibleStart:  # a jointed stance leg cannot reach its foot
            failure = Failure.INFEASIBLE_START.label
            break
        nxt = None
        if run.failure == "ok":
            letter = letters[k] if k < steps - 1 else _continuation(letters)
            nxt, why = _next_release(run, v, q_start, options, origin, heading, letter)
            if why:  # no next release pose: the reset has no target
                run.failure = why
            elif options.reset == "simulated":
                try:
                    _reset_towards(run, design, v, options, nxt, origin, heading)
                except InfeasibleStart:  # the next release's stance legs cannot reach
                    run.failure = Failure.INFEASIBLE_START.label
                if run.failure == "ok":  # the next step starts where the reset left the feet
                    nxt, why = _next_release(run, v, q_start, options, origin, heading,
                                             letter)
                    run.failure = why or run.failure
        walked.append(_walk_step(k + 1, "-" if k == 0 else letters[k - 1], run, tri, q0, v,
                                 origin, heading, _wrap(heading - prev_heading), w1))
        if run.failure != "ok":
            failure = run.failure
            break
        if k == steps - 1 or nxt is None:
            break
        o2, h2, tri2, q2 = nxt
        prev_heading, origin, heading, tri, q0 = heading, o2, h2, tri2, q2
    taken = sum(1 for s in walked if s.failure == "ok")
    return Walk(walked, steps, taken, failure, letters, time.perf_counter() - t0)


def _next_release(run: _StepRun, v: DesignValues, q_start: np.ndarray, options: WalkOptions,
                  origin: np.ndarray, heading: float, letter: str
                  ) -> tuple[tuple[np.ndarray, float, Triangle, np.ndarray] | None, str | None]:
    """The next step's ``(origin, heading, triangle, release angles)`` from the feet where
    ``run`` leaves them (``run.feet``, step frame) and the path ``letter``; or ``None`` and
    why there is no release pose on that triangle."""
    world_feet = _to_world(origin, heading, np.c_[run.feet, np.zeros(3)])[:, :2]
    o2, h2, tri2, _ = _next_frame(world_feet, letter)
    q2 = release_angles(v, tri2.d, q_start, options.release)
    why = _release_failure(tri2, q2)
    return (None, why) if why else ((o2, h2, tri2, q2), None)


def _reset_towards(run: _StepRun, design: Design, v: DesignValues, options: WalkOptions,
                   nxt: tuple[np.ndarray, float, Triangle, np.ndarray], origin: np.ndarray,
                   heading: float) -> None:
    """The simulated reset of a settled step towards the next release ``nxt`` = (origin,
    heading, triangle, angles): the hub short of the release hub so that the CG rests
    ``reset_cg_margin`` behind the next stance line; the hand-over error set in place."""
    o2, h2, tri2, q2 = nxt
    hub_pos, hub_quat, cg2 = _release_target(design, v, options, tri2, q2, o2, h2, origin,
                                             heading)
    forward = _rot(h2 - heading)[:, 0]
    line = _to_local(origin, heading, np.r_[o2, 0.0])[:2]
    short = float(np.dot(cg2[:2] - line, forward)) + options.reset_cg_margin
    release_hub, hub_pos = hub_pos, hub_pos.copy()
    if options.legs != "rod" and run.sim is not None:
        from strider_jax.crosscheck.walk_reset import cg_at, reset_path

        for _ in range(_CG_ITERATIONS):  # the landed model's own CG at the path's end
            hub_pos = release_hub.copy()
            hub_pos[:2] -= short * forward
            path, _ = reset_path(run.sim.model, run.sim.data, hub_pos, hub_quat)
            if path is None:
                break
            cg = cg_at(run.sim.model, run.sim.data, hub_pos, hub_quat, path[-1])
            miss = float(np.dot(cg[:2] - line, forward)) + options.reset_cg_margin
            short += miss
            if abs(miss) < 1e-3:
                break
    hub_pos = release_hub.copy()
    hub_pos[:2] -= short * forward
    _reset(run, v, hub_pos, hub_quat, options)
    if run.sim is not None and run.failure == "ok":
        cg_end = run.sim.data.subtree_com[run.sim.model.body("hub").id]
        run.handover_cg_error = float(np.linalg.norm(cg_end - cg2))


def _continuation(letters: str) -> str:
    """The letter after the path's last one, for the last step's reset (the alternation
    of the straight gait; ``L`` after step 1)."""
    return "R" if letters.endswith("L") else "L"


def _release_target(design: Design, v: DesignValues, options: WalkOptions, tri: Triangle,
                    q: np.ndarray, origin2: np.ndarray, heading2: float, origin: np.ndarray,
                    heading: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The next release's hub position and orientation in this step's frame, and its CG
    (this step's frame) from the next step's model at rest in its release pose."""
    import mujoco

    tripod = replace(_tripod(options), stance_half_width=tri.w, stance_offset=tri.e)
    model = tripod_model(design, tripod, q)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    hub = model.body("hub").id
    pts = _to_local(origin, heading, _to_world(origin2, heading2,
                                               np.stack([data.xpos[hub],
                                                         data.subtree_com[hub]])))
    turn = _wrap(heading2 - heading)
    quat = np.array([math.cos(0.5 * turn), 0.0, 0.0, math.sin(0.5 * turn)])
    return pts[0], quat, pts[1]


def _release_failure(tri: Triangle, q: np.ndarray | None) -> str | None:
    """Why the next release cannot start from triangle ``tri`` (None: it can)."""
    if abs(tri.e) >= tri.w or tri.d <= 0.0:
        return "bad_triangle"
    if q is None:
        return Failure.INFEASIBLE_START.label
    return None


def _walk_step(index: int, letter: str, run: _StepRun, tri: Triangle, q0: np.ndarray,
               v: DesignValues, origin: np.ndarray, heading: float, change: float,
               first: Triangle) -> WalkStep:
    st = run.step
    release = np.array([[0.0, tri.e + tri.w], [0.0, tri.e - tri.w], [-tri.d, 0.0]])
    release_w = _to_world(origin, heading, np.c_[release, np.zeros(3)])[:, :2]
    landing_w = _to_world(origin, heading, np.c_[run.feet, np.zeros(3)])[:, :2]
    sides, angles = _triangle_shape(landing_w)
    ideal = 2.0 * first.w
    cg = (_to_world(origin, heading, np.array(run.cg)) if run.cg else np.zeros((0, 3)))
    impact = math.sqrt(st.impact_vx**2 + st.impact_vy**2 + st.impact_vlateral**2)
    com_x = _release_cg(v, q0)
    return WalkStep(
        index=index, letter=letter, failure=run.failure, step=st, release=tri,
        release_cg_offset=com_x, origin=origin.copy(), heading=heading, heading_change=change,
        stride=st.stride, step_time=st.step_time, impact_speed=impact,
        release_feet=release_w, landing_feet=landing_w, landing_sides=sides,
        landing_angles_deg=angles, side_error=float(np.abs(sides / ideal - 1.0).max()),
        angle_error_deg=float(np.abs(angles - 60.0).max()),
        touchdown_cg_margin=run.cg_margin, tip_energy_ratio=run.tip_ratio,
        reset_peak_torque=run.reset_peak, settle_peak_torque=run.settle_peak,
        settle_slip=run.settle_slip, reset_slip=run.slip, reset_error=run.error,
        reset_hub_error=run.hub_error, handover_cg_error=run.handover_cg_error, cg=cg,
        qpos=np.array(run.qpos), model=None if run.sim is None else run.sim.model)


def _release_cg(v: DesignValues, q: np.ndarray) -> float:
    """Planar CG's x at release (ahead of the stance line) [m]."""
    e = np.stack([np.sin(q), -np.cos(q)], axis=-1)
    joints = np.cumsum(np.r_[np.zeros((1, 2)), v.length[:, None] * e], axis=0)
    cgs = joints[:4] + v.cg[:, None] * e
    return float((v.mass[:, None] * cgs).sum(axis=0)[0] / v.mass.sum())


# --------------------------------------------------------------------------- step map


@dataclass(frozen=True)
class StepMap:
    """The step-to-step map of the straight gait near its fixed point.

    Attributes:
        fixed_point: release triangle ``(w, d, e)`` with ``P(x*) = x*`` [m] when
            ``failure`` is ``ok``, else the last iterate evaluated (NaN: none).
        residual: ``|P(x*) - x*|`` [m].
        jacobian: ``dP/dx`` there, (3, 3) (forward differences, step ``h``).
        eigenvalues: of the Jacobian, (3,) complex.
        max_abs_eigenvalue: largest modulus (NaN when the map could not be evaluated).
        self_correcting: ``max_abs_eigenvalue < 1``.
        iterations: Newton iterations used.
        failure: ``ok`` or why the map could not be evaluated (a step or settle failure
            label at some evaluation, or ``no_fixed_point``).
    """

    fixed_point: np.ndarray
    residual: float
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    max_abs_eigenvalue: float
    self_correcting: bool
    iterations: int
    failure: str

    def to_json(self) -> dict[str, Any]:
        return {"fixed_point": self.fixed_point.tolist(), "residual": self.residual,
                "jacobian": self.jacobian.tolist(),
                "eigenvalues_abs": np.abs(self.eigenvalues).tolist(),
                "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
                "max_abs_eigenvalue": self.max_abs_eigenvalue,
                "self_correcting": self.self_correcting, "iterations": self.iterations,
                "failure": self.failure}


def _map_once(design: Design, v: DesignValues, q_start: np.ndarray, x: np.ndarray,
              options: WalkOptions) -> tuple[np.ndarray | None, str]:
    """``P(x)``: one step from release triangle ``x`` and its settle, the next release
    triangle for letter ``L``, mirrored (``e -> -e``)."""
    tri = Triangle(float(x[0]), float(x[1]), float(x[2]))
    q0 = release_angles(v, tri.d, q_start, options.release)
    why = _release_failure(tri, q0)
    if why:
        return None, why
    try:
        run = _run_step(design, v, tri, q0, options)
    except (InfeasibleStart, ValueError):
        return None, Failure.INFEASIBLE_START.label
    if run.failure != "ok":
        return None, run.failure
    _, _, nxt, _ = _next_frame(run.feet, "L")
    why = _release_failure(nxt, release_angles(v, nxt.d, q_start, options.release))
    if why:
        return None, why
    return np.array([nxt.w, nxt.d, -nxt.e]), "ok"


def fixed_point(fn: Any, x0: np.ndarray, h: float = 2e-3, iterations: int = 4,
                tol: float = 1e-4) -> tuple[np.ndarray, float, np.ndarray, int, str]:
    """Newton on ``fn(x) - x`` with a forward-difference Jacobian of ``fn``.

    Args:
        fn: ``x (n,) -> (fn(x) (n,) or None, label)``; None ends the search with ``label``.
        x0: start, (n,).
        h: difference step (same unit as ``x``).
        iterations: most Newton iterations (``n + 1`` evaluations each).
        tol: stop when ``|fn(x) - x| < tol``.

    Returns:
        ``(x, |fn(x) - x|, J (n, n) at x, iterations used, label)`` for the last iterate
        whose map and Jacobian were evaluated, with label ``ok``, ``no_fixed_point`` or
        ``fn``'s (an evaluation that failed at a later iterate); NaN where no iterate was
        evaluated.
    """
    x = np.asarray(x0, float).copy()
    n = len(x)
    last = (x.copy(), math.nan, np.full((n, n), math.nan))
    it = 0
    for it in range(1, iterations + 1):
        fx, why = fn(x)
        if fx is None:
            return (*last, it, why)
        jac = np.zeros((n, n))
        for j in range(n):
            xh = x.copy()
            xh[j] += h
            fh, why = fn(xh)
            if fh is None:
                return (*last, it, why)
            jac[:, j] = (fh - fx) / h
        res = float(np.linalg.norm(fx - x))
        last = (x.copy(), res, jac)
        if res < tol:
            return (*last, it, "ok")
        try:
            x = x - np.linalg.solve(jac - np.eye(n), fx - x)
        except np.linalg.LinAlgError:
            break
    return (*last, it, "no_fixed_point")


def step_map(design: Design, options: WalkOptions | None = None, h: float = 2e-3,
             iterations: int = 4, tol: float = 1e-4) -> StepMap:
    """Fixed point and Jacobian eigenvalues of the straight gait's step-to-step map.

    :func:`fixed_point` on ``P`` from the design's first release triangle; every
    evaluation of ``P`` is one 3D step plus its settle (the reset holds the feet, so it does
    not move the triangle). The eigenvalues are those of the Jacobian at the last iterate
    evaluated, also when the search then failed (``failure`` says why; only ``ok`` can be
    self-correcting).

    Returns:
        A :class:`StepMap`; an evaluation that fails at the first iterate (a fall, ...)
        gives NaN numbers and its failure label, never an exception for a valid design.
    """
    options = options or WalkOptions()
    design, v, q_start = _walk_start(design, options)
    nan = math.nan
    if q_start is None:
        return StepMap(np.full(3, nan), nan, np.full((3, 3), nan), np.full(3, nan + 0j), nan,
                       False, 0, Failure.INFEASIBLE_START.label)
    x0 = _first_triangle(v, q_start, options.tripod).as_array()
    x, res, jac, it, why = fixed_point(
        lambda x: _map_once(design, v, q_start, x, options), x0, h, iterations, tol)
    if not np.all(np.isfinite(jac)):
        return StepMap(x, res, jac, np.full(3, nan + 0j), nan, False, it, why)
    eig = np.linalg.eigvals(jac)
    top = float(np.abs(eig).max())
    return StepMap(fixed_point=x, residual=res, jacobian=jac, eigenvalues=eig,
                   max_abs_eigenvalue=top, self_correcting=bool(why == "ok" and top < 1.0),
                   iterations=it, failure=why)


WALK_COLUMNS: tuple[str, ...] = ("steps_taken", "walk_failure", "walks",
                                 "map_max_abs_eigenvalue", "self_correcting", "map_failure")
"""Columns that :func:`walk_designs` adds per design (and ``walk_wall_s``)."""


RESET_ONLY: tuple[str, ...] = ("reset_joint_limit", "reset_torque", "reset_slip")
"""Failures of the reset alone (the step and its settle succeeded)."""


def walk_designs(design: Design, steps: int = 10, path: str = "straight",
                 options: WalkOptions | None = None, with_map: bool = True,
                 map_from: int = 1) -> Any:
    """Walk every design of a batch, with the straight gait's step-to-step map.

    Args:
        design: designs (B, ...) or one.
        steps, path: the walk's N and path.
        options: :class:`WalkOptions`.
        with_map: also :func:`step_map`, for the designs whose first step settles on a
            triangle the next step can use (it took ``map_from`` steps or more, or only its
            reset failed: the map does not involve the reset); others have no step to map:
            NaN, and the walk's failure in ``map_failure``.
        map_from: see ``with_map``.

    Returns:
        pandas DataFrame in the batch's order: ``steps_taken``, ``walk_failure``,
        ``walks`` (all N steps taken), ``walk_wall_s``, and with the map
        ``map_max_abs_eigenvalue``, ``self_correcting``, ``map_failure``.
    """
    import pandas as pd

    from strider_jax.crosscheck._common import split_designs

    path_letters(path, steps)
    rows = []
    for single in split_designs(design):
        result = walk(single, steps=steps, path=path, options=options)
        row: dict[str, Any] = {"steps_taken": result.steps_taken,
                               "walk_failure": result.failure,
                               "walks": result.steps_taken >= steps,
                               "walk_wall_s": result.wall_s}
        mappable = result.steps_taken >= map_from or (
            bool(result.steps) and result.steps[0].failure in RESET_ONLY)
        if with_map:
            if mappable:
                m = step_map(single, options)
                row.update(map_max_abs_eigenvalue=m.max_abs_eigenvalue,
                           self_correcting=m.self_correcting, map_failure=m.failure)
            else:
                row.update(map_max_abs_eigenvalue=math.nan, self_correcting=False,
                           map_failure=result.failure)
        rows.append(row)
    return pd.DataFrame(rows)


def walk_table(source: Any, top: int = 20, steps: int = 10, path: str = "straight",
               options: WalkOptions | None = None, with_map: bool = False) -> Any:
    """Walk the ``top`` best designs of a refine, robust or sweep directory.

    Args:
        source: the directory (:func:`~strider_jax.crosscheck.confirm.designs_from_dir`).
        top, steps, path: how many designs; the walk's N and path.
        options: :class:`WalkOptions`.
        with_map: also :func:`step_map` per design.

    Returns:
        pandas DataFrame, one row per design: ``design_id``, ``steps_taken``,
        ``walk_failure``, ``walk_wall_s`` (with the map ``map_max_abs_eigenvalue``,
        ``self_correcting``, ``map_failure``).

    Raises:
        ValueError: bad ``steps``/``path`` (before any design is read) or ``source``.
    """

    from strider_jax.crosscheck.confirm import designs_from_dir

    path_letters(path, steps)
    design, ids, _, _ = designs_from_dir(source, top=top)
    table = walk_designs(design, steps=steps, path=path, options=options, with_map=with_map,
                         map_from=0)
    table = table.drop(columns=["walks"])
    table.insert(0, "design_id", [int(b) for b in ids])
    return table
