"""The names of a step's outputs, with no JAX on import: the table columns and readers
(:mod:`strider_jax.tables`, :mod:`strider_jax.sweep.results`) and the plots use them
without loading the model; and the rule for the ``design_id`` column (:func:`design_ids`).

:class:`strider_jax.core.types.StepResult` holds exactly these fields between ``failure``
and ``valid``, in this order (checked when that module is imported).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["METRIC_NAMES", "MARGIN_NAMES", "NONNEGATIVE_METRICS", "metric_range_error",
           "design_ids"]

METRIC_NAMES: tuple[str, ...] = (
    "step_time",
    "stride",
    "step_speed",
    "max_clearance",
    "clearance_peak_time",
    "impact_vx",
    "impact_vy",
    "cg_height_change",
    "start_lean_deg",
    "end_lean_deg",
    "start_spacing",
    "end_spacing",
    "start_ratio",
    "end_ratio",
    "max_rpm_stance",
    "max_rpm_rotator",
    "max_rpm_flexure",
    "max_rpm_knee",
    "max_torque_rotator",
    "max_torque_flexure",
    "initial_penetration",
    "cost",
    "cost_ratio",
    "cost_velocity",
    "cost_cg",
    "cost_stride",
    "liftoff_time",
    "slide_distance",
    "stability_margin",
    "margin_release",
    "margin_floor",
    "margin_clearance",
    "margin_ahead",
    "margin_upright",
    "margin_fall",
    "margin_time",
)
"""Every (float) :class:`~strider_jax.core.types.StepResult` field but ``failure`` and
``valid``, in declaration order (units in its docstring)."""

MARGIN_NAMES: tuple[str, ...] = tuple(n for n in METRIC_NAMES if n.startswith("margin_"))
"""The signed step-quality margins; ``valid == all(margin > 0)`` (docs/model.md, Valid step)."""

NONNEGATIVE_METRICS: tuple[str, ...] = (
    "step_time", "clearance_peak_time", "liftoff_time", "slide_distance",
    "max_rpm_stance", "max_rpm_rotator", "max_rpm_flexure", "max_rpm_knee",
    "max_torque_rotator", "max_torque_flexure", "initial_penetration",
    "cost", "cost_ratio", "cost_velocity", "cost_cg", "cost_stride",
)
"""Metrics that are >= 0 by their definition (times, peaks of absolute values, a path
length, a depth, sums of squares); ``step_time``, the touchdown time, is > 0."""


def metric_range_error(name: str, value: float) -> str | None:
    """Why ``value`` cannot be the metric ``name`` (:data:`NONNEGATIVE_METRICS`), or None."""
    if name == "step_time" and not value > 0:
        return f"{name} = {value:g} is impossible; allowed: > 0 (the touchdown time, s)"
    if name in NONNEGATIVE_METRICS and not value >= 0:
        return f"{name} = {value:g} is impossible; allowed: >= 0 (by its definition)"
    return None


def design_ids(design_id: Any, n: int) -> np.ndarray:
    """The ids of a batch's ``n`` designs as int64 (n,): ``design_id``, or ``0..n-1`` where
    it is None.

    Raises:
        ValueError: ``design_id`` of another shape than (n,) (a single id would label
            every design, a longer list be cut short), or not integers.
    """
    if design_id is None:
        return np.arange(n, dtype=np.int64)
    ids = np.asarray(design_id)
    if ids.shape != (n,):
        raise ValueError(f"design_id has shape {ids.shape}; expected ({n},), one id a design")
    if ids.size and not (np.issubdtype(ids.dtype, np.integer) or (
            np.issubdtype(ids.dtype, np.floating) and np.all(ids == np.round(ids)))):
        raise ValueError(f"design_id must hold integers; got {ids[:3]!r}...")
    return ids.astype(np.int64)
