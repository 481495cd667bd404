"""Shared pieces of the table-based figures: units, axis labels, failure styles, axes.

Host-only (NumPy, pandas, matplotlib); nothing here computes with JAX.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
from matplotlib.patches import Patch

from strider_jax.core.failure import Failure
from strider_jax.core.params import PARAM_NAMES, PARAMS, rod_inertia
from strider_jax.tables.masks import ok_mask
from strider_jax.tables.masks import valid_mask as table_valid_mask

__all__ = [
    "METRIC_UNITS",
    "FAILURE_STYLE",
    "failure_style",
    "unit_of",
    "label_of",
    "check_column",
    "ok_mask",
    "valid_mask",
    "failure_codes",
    "failure_legend",
    "swept_axes",
]

METRIC_UNITS: dict[str, str] = {
    "step_time": "s",
    "stride": "m",
    "step_speed": "m/s",
    "max_clearance": "m",
    "clearance_peak_time": "s",
    "impact_vx": "m/s",
    "impact_vy": "m/s",
    "cg_height_change": "m",
    "start_lean_deg": "deg",
    "end_lean_deg": "deg",
    "start_spacing": "m",
    "end_spacing": "m",
    "start_ratio": "-",
    "end_ratio": "-",
    "max_rpm_stance": "RPM",
    "max_rpm_rotator": "RPM",
    "max_rpm_flexure": "RPM",
    "max_rpm_knee": "RPM",
    "max_torque_rotator": "N m",
    "max_torque_flexure": "N m",
    "initial_penetration": "m",
    "cost": "-",
    "cost_ratio": "-",
    "cost_velocity": "-",
    "cost_cg": "-",
    "cost_stride": "-",
    "liftoff_time": "s",
    "slide_distance": "m",
    "stability_margin": "m",
    "p_valid": "-",
    "robust_cost": "-",
    "mean_cost": "-",
    "penalty": "-",
    "margin_release": "m",
    "margin_floor": "m",
    "margin_clearance": "m",
    "margin_ahead": "m",
    "margin_upright": "deg",
    "margin_fall": "m",
    "margin_time": "s",
}
"""SI unit of every metric of :data:`strider_jax.METRIC_NAMES` and of the robustness
columns of :mod:`strider_jax.analysis.robustness` (``-``: dimensionless)."""

FAILURE_STYLE: dict[Failure, dict[str, Any]] = {
    Failure.INFEASIBLE_START: {"color": "0.55", "hatch": "xx"},
    Failure.IMMEDIATE_CONTACT: {"color": "0.70", "hatch": "\\\\"},
    Failure.NO_TOUCHDOWN: {"color": "0.80", "hatch": ".."},
    Failure.FELL: {"color": "0.45", "hatch": "//"},
    Failure.LANDED_BEHIND: {"color": "0.90", "hatch": "--"},
    Failure.DIVERGED: {"color": "0.30", "hatch": "++"},
    Failure.NO_LIFTOFF: {"color": "0.85", "hatch": "||"},
}
"""Grey shade and hatch of each failure code in maps and marker colours in line plots
(codes not listed use :data:`OTHER_FAILURE_STYLE`; see :func:`failure_style`)."""

OTHER_FAILURE_STYLE: dict[str, Any] = {"color": "0.62", "hatch": "oo"}


def failure_style(failure: Failure) -> dict[str, Any]:
    """Grey shade and hatch of a failure code."""
    return FAILURE_STYLE.get(failure, OTHER_FAILURE_STYLE)


def unit_of(name: str) -> str:
    """The SI unit of a parameter or metric name (``"-"`` for dimensionless)."""
    if name in PARAMS:
        return PARAMS[name].unit
    if name in METRIC_UNITS:
        return METRIC_UNITS[name]
    if name == "failed":
        return "-"
    raise ValueError(f"unknown parameter or metric {name!r}")


def label_of(name: str) -> str:
    """Axis label ``name [unit]``."""
    return f"{name} [{unit_of(name)}]"


def _plottable(column: pd.Series) -> bool:
    """A numeric column a figure can put on an axis or in colour (not True/False)."""
    return (pd.api.types.is_numeric_dtype(column)
            and not pd.api.types.is_bool_dtype(column))


def check_column(frame: pd.DataFrame, name: str, what: str) -> None:
    """Raise a clear ValueError if ``name`` is not a numeric column of the results table
    (``failure`` and ``valid`` are categories: the figures show them as hatching and the
    valid region's outline)."""
    if name not in frame.columns or name == "design_id" or not _plottable(frame[name]):
        known = [c for c in frame.columns if c != "design_id" and _plottable(frame[c])]
        raise ValueError(f"{what} {name!r} is not a numeric column of the results; "
                         f"known: {', '.join(known)}")


def valid_mask(frame: pd.DataFrame) -> np.ndarray | None:
    """:func:`strider_jax.tables.masks.valid_mask` (True where the step is valid, (B,) bool), or
    None where the table has neither a ``valid`` column nor every ``margin_*`` column (a
    sweep written before the margins existed), so a figure can say it does not know."""
    margins = [m for m in METRIC_UNITS if m.startswith("margin_")]
    if "valid" not in frame.columns and not all(m in frame.columns for m in margins):
        return None
    return table_valid_mask(frame)


def failure_codes(frame: pd.DataFrame) -> np.ndarray:
    """Integer :class:`Failure` codes of every row, (B,) int."""
    labels = frame["failure"].astype(str).to_numpy()
    lookup = {m.label: int(m) for m in Failure}
    try:
        return np.array([lookup[s] for s in labels], dtype=np.int64)
    except KeyError as err:
        raise ValueError(f"unknown failure label {err.args[0]!r} in the results") from None


def failure_legend(codes: Sequence[int]) -> list[Patch]:
    """Legend patches for the failure codes present (OK excluded)."""
    patches = []
    for code in sorted(set(int(c) for c in codes)):
        f = Failure(code)
        if f is Failure.OK:
            continue
        style = failure_style(f)
        patches.append(Patch(facecolor=style["color"], hatch=style["hatch"], edgecolor="k",
                             label=f"failed: {f.label}"))
    return patches


def swept_axes(frame: pd.DataFrame, manifest: Mapping[str, Any] | None = None) -> list[str]:
    """The swept parameter names that vary in ``frame``: the manifest's ``axes`` (less those
    with one value here: a one-value axis, or one whose other values were all skipped as
    invalid), else every varying parameter.

    Raises:
        ValueError: a manifest axis that is not a column of the table.
    """
    if manifest is not None and manifest.get("axes"):
        axes = list(manifest["axes"])
        for name in axes:
            check_column(frame, name, "swept axis")
        return [name for name in axes if frame[name].nunique(dropna=True) > 1]
    varying = [name for name in PARAM_NAMES
               if name in frame.columns and frame[name].nunique(dropna=True) > 1]
    return [name for name in varying if not _rod_inertia(frame, name)]


def _rod_inertia(frame: pd.DataFrame, name: str) -> bool:
    """True if column ``I<n>`` only follows the rod formula ``s m_n l_n^2 / 12``
    (:func:`strider_jax.core.params.rod_inertia`)."""
    if not (name.startswith("I") and name[1:].isdigit()):
        return False
    n = name[1:]
    needed = ("inertia_scale", f"m{n}", f"l{n}")
    if any(c not in frame.columns for c in needed):
        return False
    rod = rod_inertia(frame[f"m{n}"], frame[f"l{n}"], frame["inertia_scale"])
    return bool(np.allclose(frame[name].to_numpy(float), rod.to_numpy(float), rtol=1e-6))
