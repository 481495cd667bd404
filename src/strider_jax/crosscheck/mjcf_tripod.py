"""MJCF of the whole three-legged STriDER in 3D, generated from a Design.

Frame: x forward, y left, z up; the sagittal plane of the planar model is y = 0.

Structure (each body's frame at its proximal joint, aligned with the world at release, so
``qpos = 0`` on every hinge is the release pose):

* ``hub``: the body, free joint, at the hip centre H. Three hip links leave it.
* Stance legs ``L`` (+y) and ``R`` (-y): ``pelvis_*`` (hip abductor, hip rotator
  about the hip link's centre line, here the lateral axis) -> ``thigh_*`` (hip flexure)
  -> ``shank_*`` (knee) -> foot sphere. The abductors have turned the two stance hip links
  into line (along y, from H to ``A = H +- l2 y``), so both rotator axes are the lateral
  axis through H: the self-excited torque acts there, split equally over the two motors.
* Swing leg ``S``: ``pelvis_S`` (abductor, rotator about the hip link ``e2``) -> ``thigh_S``
  (flexure about -y, the PD joint) -> ``shank_S`` (knee about -y, passive) -> foot sphere.

Abductor axes (``TripodOptions.abductor_axis``): ``vertical``, the hub's z axis (the
cross-check), or ``body``, the normal ``n = e2 x y`` of the hub's plane (the walk: each
hip link pivots within the plane of the three hip links).

Locked joints (the paper's experiment): both stance legs' abductor, flexure and knee,
and the swing leg's abductor and rotator, each held at its release angle by a joint
equality constraint (soft, time constant ``TripodOptions.timeconst``). Free: the hub's
6 DOF, the two stance rotators, the swing flexure and knee.

Geometry from the Design and the planar release pose ``q``
(:func:`~strider_jax.physics.start.start_pose`), with ``e_i = (sin q_i, 0, -cos q_i)``:
O = (0, 0, 0) midway between the stance feet,
``H = l1 e1``, ``P = H + l2 e2``, ``K = P + l3 e3``, ``F = K + l4 e4`` (on the ground).
The stance feet sit at ``S = (0, +-w, 0)``. ``stance_legs = "rod"`` (the cross-check's
model): each stance leg runs straight from ``A`` to ``S`` (Table 2's ``l1`` as one rod)
with its knee at the fraction ``l3 / (l3 + l4)``. ``stance_legs = "jointed"`` (the walk's
model: STriDER's three legs are identical): each stance leg has the swing leg's thigh
``l3`` and shank ``l4``, its knee ``KS`` at distance ``l3`` from ``A`` and ``l4`` from ``S``
in the plane of the hip link and ``A -> S`` (the plane its flexure and knee hinges turn
in), bent towards the hip link's outward direction as the swing leg's knee is at release
(:func:`stance_knee`); its locked mass is the rod's (below), so while its joints are
locked it is the same rigid body as the rod. ``w`` defaults to the paper's
equilateral foot triangle: ``w = d / sqrt(3)`` with ``d = -x_F(0)`` the start spacing.
Foot spheres of radius ``r`` are centred on these points and the floor plane is at
``z = -r``, so the planar ground line is the plane of the foot centres.

Masses and inertias (exactly the planar links' as seen in the sagittal plane):

* stance legs: ``m1 / 2`` each, CG at ``S + (c1 / l1)(A - S)`` (their mean is the planar
  CG at ``c1`` along O->H), inertia a thin tube along ``A - S`` whose ``I_yy = I1 / 2``;
* hub with the swing hip link: ``m2``, CG ``H + c2 e2``, tube along ``e2`` with ``I2``;
* swing thigh / shank: ``m3`` / ``m4``, CG ``c3`` / ``c4`` along ``e3`` / ``e4``, tubes
  with ``I3`` / ``I4``.

A rigid assembly split by locked joints spreads its mass over its bodies (MuJoCo needs
mass on every moving body) with all parts' CGs at the assembly's CG and inertias in
proportion, so the locked assembly is exact. Tubes: :func:`~._common.tube_inertia`.

Contact: only the three foot spheres touch the floor (sliding friction ``mu``, condim 3);
the legs never collide with each other (the swing leg is filtered from the stance legs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from strider_jax.core.config import is_integer, is_real, plain_numbers
from strider_jax.core.design import Design
from strider_jax.crosscheck._common import DesignValues, design_values, num, tube_inertia, vec

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "InfeasibleStart",
    "TripodOptions",
    "TripodGeometry",
    "ACTUATORS",
    "LOCKED",
    "SENSOR_SITES",
    "stance_knee",
    "tripod_geometry",
    "tripod_mjcf",
    "tripod_model",
]

ACTUATORS: tuple[str, ...] = ("rotator_L", "rotator_R", "flexure_S", "knee_S")
"""Motors (unit gear) on the free hinges, in ``ctrl`` order."""
LOCKED: tuple[str, ...] = ("abductor_L", "flexure_L", "knee_L", "abductor_R", "flexure_R",
                           "knee_R", "abductor_S", "rotator_S")
"""Hinges held at their release angle by joint equality constraints."""
SENSOR_SITES: tuple[str, ...] = ("H", "P", "K", "F", "SL", "SR")
"""Sites: hip centre, swing flexure, swing knee, swing foot, stance feet (sphere centres)."""

_PART = {"pelvis": 0.1, "thigh": 0.2, "shank": 0.7}  # mass split of a locked stance leg
_HUB_PART = 0.9  # share of m2 on the hub; the rest on the locked swing hip link
_VIS = 0.022  # m, radius of the visual capsules


class InfeasibleStart(ValueError):
    """The design has no release pose (the planar ``infeasible_start``)."""


@dataclass(frozen=True)
class TripodOptions:
    """Static settings of the 3D model.

    Attributes:
        dt: MuJoCo timestep [s], in (0, 0.005].
        t_max: simulated window after release [s], in (0, 10].
        foot_radius: radius ``r`` of the foot spheres [m], in (0, 0.1].
        friction: sliding friction coefficient ``mu`` of foot-floor contact [-], (0, 5].
        stance_half_width: lateral offset ``w`` of each stance foot [m] (None: the
            equilateral foot triangle ``d / sqrt(3)``); must be in (0, 2].
        stance_offset: lateral shift ``e`` of both stance feet [m], in [-1, 1]: the feet
            sit at ``(0, e +- w, 0)`` while the swing leg stays in the plane ``y = 0``
            (a walk's later steps start from uneven landing triangles; 0 = symmetric).
        timeconst: time constant of contacts and joint locks (MuJoCo ``solref``) [s],
            at least ``2 dt``.
        mode: ``step`` (the step controller) or ``hold`` (the actuated joints locked too,
            motors off: the robot holding its tripod pose, as before a step).
        max_lean_deg: a touchdown with the stance legs leaning forward more than this
            (sagittal angle from the vertical) is a fall onto the swing foot, not a step
            (``fell``) [deg], in (0, 90]. The planar model's steps end near 0 deg.
        swing_contact: whether the swing foot touches the floor. False removes it from
            contact (the planar model's assumption: its dip is ignored), which reduces
            the 3D model to the planar one up to the compliance of locks and contacts.
        solver_iterations: MuJoCo constraint-solver iterations, in [1, 1000].
        stance_legs: ``rod`` (the two stance legs straight rods from ``A`` to ``S``, the
            single-step cross-check) or ``jointed`` (each with the swing leg's thigh
            ``l3`` and shank ``l4``, knee bent: the walk's ``legs = "identical"``, which
            needs ``l1`` set from the legs, ``jointed_design``).
        abductor_axis: ``vertical`` (every abductor turns its hip link about the hub's
            z axis: the stance hip links stay horizontal, the cross-check) or ``body``
            (about the normal ``n = e_2 x y`` of the hub's plane, the plane of the three
            hip links at release: a hip link pivots within it, so a stance leg's hip link
            can point down along its leg and the leg can take the swing role; the walk).
        all_motors: also put a motor (``ctrl`` 0 during the step, so no force) on each
            :data:`LOCKED` hinge, after :data:`ACTUATORS` in ``ctrl`` order: the walk's
            posture reset drives every hinge with the locks released.
    """

    dt: float = 5e-4
    t_max: float = 2.0
    foot_radius: float = 0.02
    friction: float = 1.0
    stance_half_width: float | None = None
    stance_offset: float = 0.0
    timeconst: float = 0.004
    mode: str = "step"
    max_lean_deg: float = 45.0
    swing_contact: bool = True
    solver_iterations: int = 50
    all_motors: bool = False
    stance_legs: str = "rod"
    abductor_axis: str = "vertical"

    def __post_init__(self) -> None:
        _check("dt", self.dt, 0.0, 0.005, "s")
        _check("t_max", self.t_max, 0.0, 10.0, "s")
        _check("foot_radius", self.foot_radius, 0.0, 0.1, "m")
        _check("friction", self.friction, 0.0, 5.0, "-")
        if self.stance_half_width is not None:
            _check("stance_half_width", self.stance_half_width, 0.0, 2.0, "m")
        if not (is_real(self.stance_offset)
                and abs(self.stance_offset) <= 1.0):
            raise ValueError(f"stance_offset = {self.stance_offset!r} is invalid; allowed "
                             "range [-1, 1] m")
        if not (is_real(self.timeconst) and 2.0 * self.dt <= self.timeconst <= 1.0):
            raise ValueError(f"timeconst = {self.timeconst!r} is invalid; allowed range "
                             f"[2 dt, 1] = [{2.0 * self.dt:g}, 1] s")
        if self.mode not in ("step", "hold"):
            raise ValueError(f"mode = {self.mode!r} is invalid; allowed: step|hold")
        _check("max_lean_deg", self.max_lean_deg, 0.0, 90.0, "deg")
        if not isinstance(self.swing_contact, bool):
            raise ValueError(f"swing_contact = {self.swing_contact!r} is invalid; allowed: "
                             "True|False")
        if self.stance_legs not in ("rod", "jointed"):
            raise ValueError(f"stance_legs = {self.stance_legs!r} is invalid; allowed: "
                             "rod|jointed")
        if self.abductor_axis not in ("vertical", "body"):
            raise ValueError(f"abductor_axis = {self.abductor_axis!r} is invalid; allowed: "
                             "vertical|body")
        if not isinstance(self.all_motors, bool):
            raise ValueError(f"all_motors = {self.all_motors!r} is invalid; allowed: "
                             "True|False")
        if not (is_integer(self.solver_iterations) and 1 <= self.solver_iterations <= 1000):
            raise ValueError(f"solver_iterations = {self.solver_iterations!r} is invalid; "
                             "allowed: int in [1, 1000]")
        plain_numbers(self)

    @property
    def n_steps(self) -> int:
        """The fewest MuJoCo steps that reach ``t_max`` (as ``Config.window_steps``)."""
        return max(1, math.ceil(self.t_max / self.dt - 1e-9))


def _check(name: str, value: object, low: float, high: float, unit: str) -> None:
    ok = is_real(value) and math.isfinite(value) and low < value <= high
    if not ok:
        raise ValueError(f"{name} = {value!r} is invalid; allowed range ({low:g}, {high:g}] {unit}")


@dataclass(frozen=True)
class TripodGeometry:
    """Release-pose points of the 3D robot, world frame [m], each (3,).

    Attributes:
        q: the planar release angles, (4,) [rad].
        H, P, K, F: hip centre, swing flexure, swing knee, swing foot centre.
        A: stance hip-link ends (flexure joints), (2, 3), rows L (+y) and R (-y).
        KS: stance knees, (2, 3).
        S: stance foot centres, (2, 3).
        G: stance-leg CGs, (2, 3).
        e: planar link directions in 3D, (4, 3).
        half_width: ``w`` [m].
    """

    q: np.ndarray
    H: np.ndarray
    P: np.ndarray
    K: np.ndarray
    F: np.ndarray
    A: np.ndarray
    KS: np.ndarray
    S: np.ndarray
    G: np.ndarray
    e: np.ndarray
    half_width: float


def tripod_geometry(v: DesignValues, q: np.ndarray, options: TripodOptions) -> TripodGeometry:
    """The release-pose points for design values ``v`` and planar release angles ``q``."""
    q = np.asarray(q, dtype=np.float64)
    e = np.stack([np.sin(q), np.zeros(4), -np.cos(q)], axis=-1)
    L = v.length
    H = L[0] * e[0]
    P = H + L[1] * e[1]
    K = P + L[2] * e[2]
    F = K + L[3] * e[3]
    w = options.stance_half_width
    if w is None:
        w = max(-F[0], 1e-3) / math.sqrt(3.0)
    side = np.array([1.0, -1.0])
    A = H[None, :] + np.outer(side, [0.0, L[1], 0.0])
    S = np.outer(side, [0.0, w, 0.0]) + np.array([0.0, options.stance_offset, 0.0])
    if options.stance_legs == "jointed":
        KS = np.stack([stance_knee(A[j], S[j], side[j] * np.array([0.0, 1.0, 0.0]), L[2], L[3])
                       for j in range(2)])
    else:
        KS = A + L[2] / (L[2] + L[3]) * (S - A)
    G = S + (v.cg[0] / L[0]) * (A - S)
    return TripodGeometry(q=q, H=H, P=P, K=K, F=F, A=A, KS=KS, S=S, G=G, e=e,
                          half_width=float(w))


def stance_knee(hip: np.ndarray, foot: np.ndarray, outward: np.ndarray, thigh: float,
                shank: float) -> np.ndarray:
    """Knee of a jointed stance leg from its flexure ``hip`` to its ``foot`` (3,) [m].

    ``K = A + a u + h p``: ``u`` the unit vector ``A -> S`` (length ``D``),
    ``a = (l3^2 - l4^2 + D^2) / (2 D)``, ``h = sqrt(l3^2 - a^2)``, ``p`` the unit part of the
    hip link's ``outward`` direction normal to ``u`` (the knee bends in the hip link's plane,
    towards its outward side).

    Raises:
        InfeasibleStart: the foot is out of reach, ``D > l3 + l4`` or ``D < |l3 - l4|``.
    """
    chord = foot - hip
    dist = float(np.linalg.norm(chord))
    if not abs(thigh - shank) < dist < thigh + shank:
        raise InfeasibleStart(
            f"infeasible_start: a jointed stance leg (l3 + l4 = {thigh + shank:.4f} m) cannot "
            f"reach its foot {dist:.4f} m from its flexure")
    u = chord / dist
    p = outward - np.dot(outward, u) * u
    p = p / np.linalg.norm(p)
    a = (thigh**2 - shank**2 + dist**2) / (2.0 * dist)
    return hip + a * u + math.sqrt(max(thigh**2 - a**2, 0.0)) * p


def _inertial(pos: np.ndarray, mass: float, tensor: np.ndarray) -> str:
    t = tensor
    full = vec([t[0, 0], t[1, 1], t[2, 2], t[0, 1], t[0, 2], t[1, 2]])
    return f'<inertial pos="{vec(pos)}" mass="{num(mass)}" fullinertia="{full}"/>'


def _capsule(a: np.ndarray, b: np.ndarray, rgba: str) -> str:
    return (f'<geom type="capsule" fromto="{vec(a)} {vec(b)}" size="{_VIS}" rgba="{rgba}" '
            'contype="0" conaffinity="0" group="1"/>')


def _foot(name: str, pos: np.ndarray, r: float, mu: float, solref: str, rgba: str,
          contact: bool = True) -> str:
    bits = 'contype="2" conaffinity="1"' if contact else 'contype="0" conaffinity="0"'
    return (f'<geom name="foot_{name}" type="sphere" pos="{vec(pos)}" size="{num(r)}" '
            f'{bits} condim="3" friction="{num(mu)} 0.005 0.0001" '
            f'solref="{solref}" rgba="{rgba}"/>'
            f'<site name="{name}" pos="{vec(pos)}" size="{num(1.5 * r)}" rgba="0 0 0 0"/>')


def _camera(name: str, pos: np.ndarray, target: np.ndarray, extra: str = "") -> str:
    """A camera at ``pos`` looking at ``target`` (world up stays up in the image)."""
    back = np.asarray(pos, float) - np.asarray(target, float)
    back = back / np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right = right / np.linalg.norm(right)
    up = np.cross(back, right)
    return (f'<camera name="{name}" pos="{vec(pos)}" xyaxes="{vec(np.round(right, 6))} '
            f'{vec(np.round(up, 6))}" {extra}/>')


def _hinge(name: str, axis: np.ndarray) -> str:
    return f'<joint name="{name}" type="hinge" pos="0 0 0" axis="{vec(axis)}"/>'


def tripod_mjcf(design: Design, options: TripodOptions | None = None,
                q0: np.ndarray | None = None) -> str:
    """The MJCF text of the 3D tripod for one design, posed at release.

    Args:
        design: a single design (validated here, before any MJCF is written).
        options: :class:`TripodOptions` (default settings if None).
        q0: planar release angles (4,) [rad] (default: the JAX model's start pose, f64).

    Raises:
        InfeasibleStart: the design has no release pose.
        ValueError: an invalid or batched design.
    """
    options = options or TripodOptions()
    v = design_values(design)
    if q0 is None:
        from strider_jax.crosscheck.planar import start_angles

        angles, feasible = start_angles(design)
        if not feasible[0]:
            raise InfeasibleStart(
                "infeasible_start: no release pose puts the swing foot on the ground with "
                "the CG at cg_offset, so there is no 3D model to build")
        q0 = angles[0]
    g = tripod_geometry(v, q0, options)
    m, c, inertia = v.mass, v.cg, v.inertia
    r, mu = options.foot_radius, options.friction
    solref = f"{num(options.timeconst)} 1"
    down = np.array([0.0, -1.0, 0.0])
    abduct = (np.cross(g.e[1], [0.0, 1.0, 0.0]) if options.abductor_axis == "body"
              else np.array([0.0, 0.0, 1.0]))

    def stance_leg(j: int, name: str) -> str:
        a, k, s, cg = g.A[j], g.KS[j], g.S[j], g.G[j]
        axis = (a - s) / np.linalg.norm(a - s)
        leg = tube_inertia(0.0, 0.5 * m[0], axis, lateral=0.5 * inertia[0])
        hinge_axis = np.cross([0.0, 1.0, 0.0], s - a)
        hinge_axis = hinge_axis / np.linalg.norm(hinge_axis)
        mass = 0.5 * m[0]
        return (
            f'<body name="pelvis_{name}" pos="0 0 0">'
            f'{_hinge("abductor_" + name, abduct)}{_hinge("rotator_" + name, down)}'
            f'{_inertial(cg - g.H, _PART["pelvis"] * mass, _PART["pelvis"] * leg)}'
            f'{_capsule(np.zeros(3), a - g.H, "0.5 0.5 0.55 1")}'
            f'<body name="thigh_{name}" pos="{vec(a - g.H)}">'
            f'{_hinge("flexure_" + name, hinge_axis)}'
            f'{_inertial(cg - a, _PART["thigh"] * mass, _PART["thigh"] * leg)}'
            f'{_capsule(np.zeros(3), k - a, "0.5 0.5 0.55 1")}'
            f'<body name="shank_{name}" pos="{vec(k - a)}">'
            f'{_hinge("knee_" + name, hinge_axis)}'
            f'{_inertial(cg - k, _PART["shank"] * mass, _PART["shank"] * leg)}'
            f'{_capsule(np.zeros(3), s - k, "0.5 0.5 0.55 1")}'
            f'{_foot("S" + name, s - k, r, mu, solref, "0.3 0.3 0.35 1")}'
            "</body></body></body>"
        )

    e = g.e
    hub_cg = c[1] * e[1]
    hub_tensor = tube_inertia(inertia[1], m[1], e[1])
    swing = (
        '<body name="pelvis_S" pos="0 0 0">'
        f'{_hinge("abductor_S", abduct)}{_hinge("rotator_S", e[1])}'
        f"{_inertial(hub_cg, (1 - _HUB_PART) * m[1], (1 - _HUB_PART) * hub_tensor)}"
        f'{_capsule(np.zeros(3), g.P - g.H, "0.85 0.45 0.1 1")}'
        f'<body name="thigh_S" pos="{vec(g.P - g.H)}">'
        f'{_hinge("flexure_S", down)}'
        f"{_inertial(c[2] * e[2], m[2], tube_inertia(inertia[2], m[2], e[2]))}"
        f'{_capsule(np.zeros(3), g.K - g.P, "0.85 0.45 0.1 1")}'
        '<site name="P" pos="0 0 0" size="0.015"/>'
        f'<body name="shank_S" pos="{vec(g.K - g.P)}">'
        f'{_hinge("knee_S", down)}'
        f"{_inertial(c[3] * e[3], m[3], tube_inertia(inertia[3], m[3], e[3]))}"
        f'{_capsule(np.zeros(3), g.F - g.K, "0.85 0.45 0.1 1")}'
        '<site name="K" pos="0 0 0" size="0.015"/>'
        f'{_foot("F", g.F - g.K, r, mu, solref, "0.9 0.3 0.1 1", options.swing_contact)}'
        "</body></body></body>"
    )
    track = _camera("track", np.array([0.0, -4.0, -0.3]), np.array([0.0, 0.0, -0.5]),
                    extra='mode="trackcom"')
    hub = (
        f'<body name="hub" pos="{vec(g.H)}">'
        '<freejoint name="hub"/>'
        f"{_inertial(hub_cg, _HUB_PART * m[1], _HUB_PART * hub_tensor)}"
        '<geom type="sphere" size="0.07" rgba="0.2 0.25 0.3 1" contype="0" conaffinity="0" '
        'group="1"/>'
        '<site name="H" pos="0 0 0" size="0.015"/>'
        f"{track}"
        f"{stance_leg(0, 'L')}{stance_leg(1, 'R')}{swing}"
        "</body>"
    )
    locked = LOCKED + (ACTUATORS if options.mode == "hold" else ())
    locks = "".join(
        f'<joint name="lock_{j}" joint1="{j}" polycoef="0 0 0 0 0" solref="{solref}"/>'
        for j in locked)
    driven = ACTUATORS + (LOCKED if options.all_motors else ())
    motors = "".join(f'<motor name="{a}" joint="{a}" gear="1"/>' for a in driven)
    sensors = "".join(
        [f'<framepos name="pos_{s}" objtype="site" objname="{s}"/>' for s in SENSOR_SITES]
        + [f'<framelinvel name="vel_{s}" objtype="site" objname="{s}"/>'
           for s in ("F", "SL", "SR")]
        + [f'<frameangvel name="angvel_{s}" objtype="site" objname="{s}"/>'
           for s in ("SL", "SR")]
        + ['<subtreecom name="cg" body="hub"/>']
        + [f'<touch name="touch_{s}" site="{s}"/>' for s in ("F", "SL", "SR")])
    return (
        '<mujoco model="strider_tripod">'
        '<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>'
        f'<option timestep="{num(options.dt)}" integrator="Euler" '
        f'gravity="0 0 {num(-v.scalar("g"))}" iterations="{options.solver_iterations}" '
        'ls_iterations="20" tolerance="1e-10"><flag autoreset="disable"/></option>'
        '<visual><headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>'
        '<global offwidth="1280" offheight="720"/></visual>'
        '<asset><texture type="skybox" builtin="gradient" rgb1="0.75 0.82 0.9" '
        'rgb2="0.98 0.98 1" width="256" height="256"/>'
        '<texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" '
        'rgb2="0.7 0.7 0.72" width="256" height="256"/>'
        '<material name="grid" texture="grid" texrepeat="16 16"/></asset>'
        "<worldbody>"
        '<light pos="0 -2 4" dir="0 0.4 -1" directional="true"/>'
        f'<geom name="floor" type="plane" pos="0 0 {num(-r)}" size="10 10 0.1" '
        f'material="grid" contype="1" conaffinity="2" condim="3" friction="{num(mu)} 0.005 '
        f'0.0001" solref="{solref}"/>'
        f'{_camera("side", np.array([0.0, -4.2, 1.0]), np.array([0.0, 0.0, 0.9]))}'
        f'{_camera("iso", np.array([2.6, -2.9, 1.9]), np.array([0.0, 0.0, 0.8]))}'
        f"{hub}</worldbody>"
        f"<equality>{locks}</equality>"
        f"<actuator>{motors}</actuator>"
        f"<sensor>{sensors}</sensor>"
        "</mujoco>"
    )


def tripod_model(design: Design, options: TripodOptions | None = None,
                 q0: np.ndarray | None = None) -> mujoco.MjModel:
    """The compiled ``mujoco.MjModel`` of :func:`tripod_mjcf`."""
    import mujoco

    return mujoco.MjModel.from_xml_string(tripod_mjcf(design, options, q0))
