"""MJCF of the planar four-link chain, generated from any :class:`~strider_jax.Design`.

The chain of :mod:`strider_jax.physics.model` as MuJoCo bodies: link 1 (stance triangle) hinged to
the world at the stance pin O, links 2-4 (pelvis, thigh, shank) hinged in series, each
with its mass ``m_i`` at ``c_i`` along the link and its inertia ``I_i`` about the hinge
axis through the CG. No contacts, no passive forces, classical RK4 at the simulation
``dt``; the three controller torques enter through unit-gear motors.

Plane and angles: the model's x (forward) / y (up) plane is MuJoCo's x / z plane. Every
hinge turns about MuJoCo's ``-y`` axis, because a positive rotation about ``+y`` takes
``+z`` toward ``+x`` (clockwise in the model's plane) while the model's angles are
counter-clockwise positive. All bodies point down (``-z``) at ``qpos = 0``, so

$$\\mathrm{qpos}_1 = q_1,\\quad \\mathrm{qpos}_i = q_i - q_{i-1}\\ (i = 2..4),\\qquad
q = \\mathrm{cumsum}(\\mathrm{qpos}),$$

and the motor on joint ``i`` applies ``+u`` to link ``i`` and ``-u`` to link ``i-1``: the
generalised forces ``Q = (-tau_r, tau_r - tau_f, tau_f - tau_k, tau_k)`` of
:mod:`strider_jax.physics.control` with ``ctrl = (tau_r, tau_f, tau_k)``.

Inertias: each link is a thin tube along its axis (:func:`~._common.tube_inertia`);
only ``I_yy = I_i`` enters the planar motion.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from strider_jax.core.config import is_real
from strider_jax.core.design import Design
from strider_jax.crosscheck._common import design_values, num, tube_inertia, vec

if TYPE_CHECKING:
    import mujoco

__all__ = ["JOINTS", "SITES", "ACTUATORS", "planar_mjcf", "planar_model"]

JOINTS: tuple[str, ...] = ("stance", "rotator", "flexure", "knee")
"""Hinge names, in the order of the model's angles ``q_1..q_4``."""
SITES: tuple[str, ...] = ("O", "H", "P", "K", "F")
"""Sites at the stance pin, hip, pelvis end, knee and swing foot."""
ACTUATORS: tuple[str, ...] = ("rotator", "flexure", "knee")
"""Motors, ``ctrl = (tau_r, tau_f, tau_k)`` [N m]."""

_LINKS = ("stance", "pelvis", "thigh", "shank")
_DISABLE = ("contact", "constraint", "equality", "frictionloss", "limit", "spring",
            "damper", "clampctrl", "warmstart", "filterparent", "sensor", "autoreset")
_GEOM_RADIUS = 0.015  # m, visual capsules only (no contacts)


def _fullinertia(tensor: np.ndarray) -> str:
    t = tensor
    return vec([t[0, 0], t[1, 1], t[2, 2], t[0, 1], t[0, 2], t[1, 2]])


def planar_mjcf(design: Design, dt: float = 1e-3) -> str:
    """The MJCF text of the pinned planar chain for one design.

    Args:
        design: a single :class:`~strider_jax.Design` (validated here).
        dt: timestep of MuJoCo's RK4 [s], the simulation ``Config.dt``.

    Returns:
        MJCF (XML) text; every number is written with float64 round-trip precision.

    Raises:
        ValueError: an invalid or batched design, or ``dt`` not in (0, 0.02] s, before
            anything is generated.
    """
    if not (is_real(dt) and 0.0 < dt <= 0.02):
        raise ValueError(f"dt = {dt!r} is invalid; allowed range (0, 0.02] s")
    v = design_values(design)
    gravity = v.scalar("g")
    inner = f'<site name="F" pos="0 0 {num(-v.length[3])}" size="0.02"/>'
    for i in reversed(range(4)):
        pos = "0 0 0" if i == 0 else f"0 0 {num(-v.length[i - 1])}"
        tensor = tube_inertia(v.inertia[i], v.mass[i], np.array([0.0, 0.0, -1.0]))
        inner = (
            f'<body name="{_LINKS[i]}" pos="{pos}">'
            f'<joint name="{JOINTS[i]}" type="hinge" axis="0 -1 0" pos="0 0 0"/>'
            f'<inertial pos="0 0 {num(-v.cg[i])}" mass="{num(v.mass[i])}" '
            f'fullinertia="{_fullinertia(tensor)}"/>'
            f'<geom type="capsule" fromto="0 0 0 0 0 {num(-v.length[i])}" '
            f'size="{_GEOM_RADIUS}" contype="0" conaffinity="0"/>'
            f'<site name="{SITES[i]}" pos="0 0 0" size="0.02"/>'
            f"{inner}</body>"
        )
    flags = " ".join(f'{name}="disable"' for name in _DISABLE)
    motors = "".join(f'<motor name="{a}" joint="{a}" gear="1"/>' for a in ACTUATORS)
    return (
        '<mujoco model="strider_planar">'
        '<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>'
        f'<option timestep="{num(dt)}" integrator="RK4" gravity="0 0 {num(-gravity)}">'
        f"<flag {flags}/></option>"
        f"<worldbody>{inner}</worldbody>"
        f"<actuator>{motors}</actuator>"
        "</mujoco>"
    )


def planar_model(design: Design, dt: float = 1e-3) -> mujoco.MjModel:
    """The compiled ``mujoco.MjModel`` of :func:`planar_mjcf`."""
    import mujoco

    return mujoco.MjModel.from_xml_string(planar_mjcf(design, dt))
