"""The release pose of the reference: the start angles from the lean that puts the robot's
CG ``cg_offset`` ahead of the stance pin, and the release margin (relative coordinates of
:mod:`.equations`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.optimize import brentq

from strider_jax.reference.equations import (
    foot_position,
    robot_cg,
)
from strider_jax.reference.model import FAILED_MARGIN

POSE_EPS = 1e-6
"""The pose exists while ``eps < cos(theta_2) < 1 - eps`` (docs/model.md, *Start pose*): a
pelvis not quite horizontal nor pointing straight down."""


def _pose_from_lean(p: Mapping[str, Any], lean: float) -> np.ndarray | None:
    """Absolute angles (4,) with the foot on the ground for stance lean ``lean`` (rad).

    Pelvis and thigh are collinear at ``theta_2 = theta_3 = -arccos(cos_a)`` (down and back),
    ``cos_a = (l1 cos(lean) - l4 cos(theta_sh0)) / (l2 + l3)`` so that ``y_F = 0``.
    """
    th4 = math.radians(p["shank_angle0_deg"])
    cos_a = (p["l1"] * math.cos(lean) - p["l4"] * math.cos(th4)) / (p["l2"] + p["l3"])
    if not POSE_EPS < cos_a < 1.0 - POSE_EPS:
        return None
    th2 = -math.acos(cos_a)
    return np.array([math.pi - lean, th2, th2, th4])


def initial_pose(p: Mapping[str, Any]) -> np.ndarray | None:
    """Solve the start pose: foot on the ground behind O and ``x_CG = cg_offset``.

    Unknowns are the stance lean ``lambda`` (``theta_1 = pi - lambda``) and the collinear
    pelvis/thigh angle; the latter follows from ``y_F = 0`` (:func:`_pose_from_lean`). The
    feasible leans form ``|lambda|`` in ``[a, b]`` with ``cos a = min(1, (l2 + l3 + l4 cos
    theta_sh0) / l1)`` and ``cos b = l4 cos theta_sh0 / l1``. ``x_CG(lambda) - cg_offset`` is
    scanned on a fine grid over that set and every sign change is refined with brentq; among
    roots with ``x_F < 0`` the one with the smallest ``|lambda|`` is returned.

    Args:
        p: Resolved parameters.

    Returns:
        Absolute angles (4,) rad, or None when no such pose exists.
    """
    th4 = math.radians(p["shank_angle0_deg"])
    lo_ratio = p["l4"] * math.cos(th4) / p["l1"]
    hi_ratio = (p["l2"] + p["l3"] + p["l4"] * math.cos(th4)) / p["l1"]
    if lo_ratio >= 1.0 or hi_ratio <= -1.0:
        return None
    lean_max = math.acos(max(lo_ratio, -1.0))
    lean_min = math.acos(min(hi_ratio, 1.0))
    lean_max = min(lean_max, math.pi / 2)
    if lean_min >= lean_max:
        return None

    len_pt = p["l2"] + p["l3"]
    shank_drop = p["l4"] * math.cos(th4)

    def residual(lean: np.ndarray | float) -> np.ndarray:
        cos_a = np.clip((p["l1"] * np.cos(lean) - shank_drop) / len_pt, 0.0, 1.0)
        th2 = -np.arccos(cos_a)
        lean = np.asarray(lean, dtype=float)
        pose = np.stack([np.pi - lean, th2, th2, np.full_like(lean, th4)], axis=-1)
        return robot_cg(p, pose)[..., 0] - p["cg_offset"]

    span = lean_max - lean_min
    inner = np.linspace(lean_min, lean_max - 1e-12 * max(span, 1.0), 4001)
    grids = [inner, -inner[::-1]] if lean_min > 0 else [np.concatenate([-inner[:0:-1], inner])]
    roots: list[float] = []
    for grid in grids:
        vals = residual(grid)
        roots.extend(float(x) for x in grid[vals == 0.0])
        for i in np.flatnonzero(vals[:-1] * vals[1:] < 0.0):
            roots.append(
                brentq(lambda x: float(residual(x)), grid[i], grid[i + 1], xtol=1e-15, rtol=1e-15)
            )
    best: np.ndarray | None = None
    for lean in sorted(roots, key=abs):
        pose = _pose_from_lean(p, lean)
        if pose is not None and foot_position(p, pose)[0] < 0.0:
            best = pose
            break
    return best


def release_margin(p: Mapping[str, Any], pose: np.ndarray | None = None) -> float:
    """Signed distance of the start-pose equation from infeasibility, m.

    With ``c = cos(theta_2)`` of the collinear pelvis and thigh, ``(l2 + l3) c = l1 cos(lean)
    - l4 cos(theta_sh0)`` is the drop from hip to knee; the pose exists for
    ``eps < c < 1 - eps`` (:data:`POSE_EPS`) with the swing foot behind ``O``, so the
    margin is ``min((l2 + l3) min(c - eps, 1 - eps - c), -x_F)`` at the start lean. Where
    no pose exists the lean is the root nearest 0 of ``x_CG = cg_offset`` with ``c``
    clipped into that range (the pelvis held at its limit), so the margin is continuous
    through the boundary, and it is at most ``-FAILED_MARGIN``.

    Args:
        p: Resolved parameters.
        pose: The start pose of :func:`initial_pose` (None: none exists).
    """
    th4 = math.radians(p["shank_angle0_deg"])
    len_pt = p["l2"] + p["l3"]
    shank_drop = p["l4"] * math.cos(th4)

    def cos_a(lean: float) -> float:
        return (p["l1"] * math.cos(lean) - shank_drop) / len_pt

    def behind(lean: float) -> float:  # the released swing foot's distance behind O
        th2 = -math.acos(min(max(cos_a(lean), POSE_EPS), 1.0 - POSE_EPS))
        return -float(foot_position(p, np.array([math.pi - lean, th2, th2, th4]))[0])

    if pose is not None:
        lean = math.pi - float(pose[0])
        c = cos_a(lean)
        return min(len_pt * min(c - POSE_EPS, 1.0 - POSE_EPS - c), behind(lean))

    def residual(lean: np.ndarray) -> np.ndarray:
        c = np.clip((p["l1"] * np.cos(lean) - shank_drop) / len_pt, POSE_EPS,
                    1.0 - POSE_EPS)
        th2 = -np.arccos(c)
        pose_ = np.stack([np.pi - lean, th2, th2, np.full_like(lean, th4)], axis=-1)
        return robot_cg(p, pose_)[..., 0] - p["cg_offset"]

    grid = np.linspace(-1.2, 1.2, 4801)
    vals = residual(grid)
    roots = [float(x) for x in grid[vals == 0.0]]
    for i in np.flatnonzero(vals[:-1] * vals[1:] < 0.0):
        roots.append(brentq(lambda x: float(residual(np.asarray(x))), grid[i], grid[i + 1],
                            xtol=1e-15, rtol=1e-15))
    if not roots:
        return -FAILED_MARGIN
    lean = min(roots, key=abs)
    c = cos_a(lean)
    return min(len_pt * min(c - POSE_EPS, 1.0 - POSE_EPS - c), behind(lean), -FAILED_MARGIN)
