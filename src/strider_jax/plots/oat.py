"""One-at-a-time parameter studies: the paper's Figs 8-13 for any parameter.

Top row: swing-foot height ``y_F`` (the clearance) and vertical velocity ``v_{F,y}``
against time for several values of the parameter (from stored trajectories). Bottom
row: end-of-step values (by default max clearance, time of the clearance peak, impact
vertical velocity, step time) against the parameter, failed designs marked by failure
code on the parameter axis.

The foot's vertical velocity is computed from the stored joint state,
$v_{F,y} = \\sum_i l_i \\dot q_i \\sin q_i$ [m/s], with each design's link lengths.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from strider_jax.core.failure import Failure
from strider_jax.plots._common import (
    check_column,
    failure_codes,
    failure_style,
    label_of,
    ok_mask,
    swept_axes,
)
from strider_jax.tables.frames import rank_order

__all__ = ["END_METRICS", "oat_rows", "foot_vertical_velocity", "curve_ids", "oat_figure"]

END_METRICS: tuple[str, ...] = ("max_clearance", "clearance_peak_time", "impact_vy", "step_time")
"""End-of-step values shown against the parameter by default."""


def oat_rows(frame: pd.DataFrame, param: str, at: Mapping[str, float] | None = None,
             axes: Sequence[str] | None = None) -> pd.DataFrame:
    """The rows of a one-at-a-time line along ``param``, sorted by it.

    Every other swept axis is held at the value given in ``at``, else at the value of the
    best design (:func:`~strider_jax.tables.frames.rank_order`: valid steps first, then the
    cost; else the first row).

    Raises:
        ValueError: an unknown column, an ``at`` name that is not another swept axis, an
            ``at`` value that is not a swept value, or fewer than two designs on the line
            (a sampled sweep, which has no grid to hold the other axes on).
    """
    check_column(frame, param, "parameter")
    at = dict(at or {})
    axes = [a for a in (swept_axes(frame) if axes is None else axes) if a != param]
    for name in at:
        if name not in axes:
            raise ValueError(f"{name} is not a swept axis of this study besides {param}; "
                             f"the others are: {', '.join(axes) or 'none'}")
    best = rank_order(frame)
    anchor = frame.iloc[best[0]] if len(best) else frame.iloc[0]
    rows = frame
    for name in axes:
        check_column(frame, name, "axis")
        levels = np.unique(frame[name].to_numpy(float))
        if len(levels) < 2:
            continue
        value = float(at.get(name, anchor[name]))
        nearest = levels[np.argmin(np.abs(levels - value))]
        if not np.isclose(nearest, value, rtol=1e-6, atol=1e-12):
            raise ValueError(f"{name} = {value:g} is not a swept value of the study")
        rows = rows[rows[name].to_numpy(float) == nearest]
    if len(rows) < 2:
        raise ValueError(f"{len(rows)} design of the study lies on the line of {param} "
                         f"through design {int(anchor['design_id'])}: a one-at-a-time study "
                         "needs a grid sweep ([axes]); a sampled one ([sample]) holds no two "
                         "designs alike but for one parameter (use plot heatmap or pairs)")
    return rows.sort_values(param, kind="stable").reset_index(drop=True)


def foot_vertical_velocity(traj: pd.DataFrame, lengths: np.ndarray) -> np.ndarray:
    """``v_{F,y} = sum_i l_i qd_i sin q_i`` for trajectory rows (N,), lengths (4,) [m]."""
    q = traj[["q1", "q2", "q3", "q4"]].to_numpy(float)
    qd = traj[["qd1", "qd2", "qd3", "qd4"]].to_numpy(float)
    return (lengths[None, :] * qd * np.sin(q)).sum(axis=1)


def curve_ids(rows: pd.DataFrame, trajectories: pd.DataFrame | None, n_curves: int) -> list[int]:
    """Up to ``n_curves`` design ids spread evenly along the line that have trajectories."""
    if trajectories is None or n_curves < 1:
        return []
    have = set(np.unique(trajectories["design_id"].to_numpy()))
    ids = [int(i) for i in rows["design_id"] if int(i) in have]
    if len(ids) <= n_curves:
        return ids
    pick = np.unique(np.round(np.linspace(0, len(ids) - 1, n_curves)).astype(int))
    return [ids[k] for k in pick]


def oat_figure(frame: pd.DataFrame, param: str, trajectories: pd.DataFrame | None = None,
               at: Mapping[str, float] | None = None, n_curves: int = 6,
               end_metrics: Sequence[str] = END_METRICS,
               axes: Sequence[str] | None = None) -> Figure:
    """The one-at-a-time study of ``param`` (paper Figs 8-13); see the module doc.

    Args:
        frame: results table.
        param: the varied parameter.
        trajectories: long-format trajectories (``design_id, t, q1..q4, qd1..qd4,
            foot_x, foot_y``), or None to draw only the end-of-step values.
        at: values of the other swept axes (default: those of the lowest-cost design).
        n_curves: number of time histories drawn.
        end_metrics: metrics drawn against the parameter.
        axes: the swept axes (default: every varying parameter).

    Returns:
        The figure. Curves have ``gid="clearance-<id>"`` / ``"velocity-<id>"``; the
        end-of-step lines ``gid="end-<metric>"`` (NaN at failed designs, so the line breaks
        there) and failure markers
        ``gid="failed-<metric>-<label>"``.
    """
    rows = oat_rows(frame, param, at, axes)
    for m in end_metrics:
        check_column(frame, m, "metric")
    ids = curve_ids(rows, trajectories, n_curves)
    m = max(len(end_metrics), 2)
    fig = Figure(figsize=(3.2 * m, 7.5), layout="constrained")
    grid = fig.add_gridspec(2, 2 * m)
    ax_y = fig.add_subplot(grid[0, :m])
    ax_v = fig.add_subplot(grid[0, m:], sharex=ax_y)
    ok = ok_mask(rows)
    pvals = rows[param].to_numpy(float)
    cmap = matplotlib.colormaps["plasma"]
    lo, hi = float(pvals.min()), float(pvals.max())
    by_id = rows.set_index("design_id")
    for did in ids:
        traj = trajectories[trajectories["design_id"] == did].sort_values("t")
        row = by_id.loc[did]
        colour = cmap(0.85 * (row[param] - lo) / (hi - lo) if hi > lo else 0.0)
        failed = str(row["failure"]) != Failure.OK.label
        style = {"ls": "--", "lw": 1.0} if failed else {"ls": "-", "lw": 1.6}
        label = f"{param} = {row[param]:.3g}" + (f" ({row['failure']})" if failed else "")
        t = traj["t"].to_numpy(float)
        (c,) = ax_y.plot(t, traj["foot_y"].to_numpy(float), color=colour, label=label, **style)
        c.set_gid(f"clearance-{did}")
        lengths = row[["l1", "l2", "l3", "l4"]].to_numpy(float)
        (v,) = ax_v.plot(t, foot_vertical_velocity(traj, lengths), color=colour, **style)
        v.set_gid(f"velocity-{did}")
    for ax, what in ((ax_y, "foot height y_F [m]"), (ax_v, "foot vertical velocity [m/s]")):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
        if not ids:
            ax.text(0.5, 0.5, "no trajectories stored for this study", ha="center",
                    va="center", transform=ax.transAxes, color="0.4")
    ax_y.set_title(f"Foot clearance for different {param} values")
    ax_v.set_title(f"Foot vertical velocity for different {param} values")
    if ids:
        ax_y.legend(fontsize=7)
    codes = failure_codes(rows)
    invalid = ok & ~rows["valid"].to_numpy(bool) if "valid" in rows else np.zeros_like(ok)
    span = 2 * m // len(end_metrics)
    present: set[int] = set()
    for k, metric in enumerate(end_metrics):
        ax = fig.add_subplot(grid[1, k * span:(k + 1) * span])
        shown = np.where(ok, rows[metric].to_numpy(float), np.nan)
        (line,) = ax.plot(pvals, shown, "-o", ms=3.5, color="tab:blue", label="ok")
        line.set_gid(f"end-{metric}")
        if invalid.any():  # ok steps that are not valid (a margin < 0): hollow markers
            ax.plot(pvals[invalid], shown[invalid], "o", ms=3.5, mfc="white", mec="tab:blue",
                    ls="none", gid=f"invalid-{metric}")
        for code in np.unique(codes[~ok]):
            f = Failure(int(code))
            sel = codes == code
            present.add(int(code))
            ax.plot(pvals[sel], np.zeros(sel.sum()), "X", ms=8, color=failure_style(f)["color"],
                    mec="k", ls="none", transform=ax.get_xaxis_transform(), clip_on=False,
                    gid=f"failed-{metric}-{f.label}")
        ax.set_xlabel(label_of(param))
        ax.set_ylabel(label_of(metric))
        ax.set_title(f"{metric} at end of step" if metric not in ("max_clearance",
                     "clearance_peak_time") else metric)
        ax.grid(alpha=0.3)
    valid_word = "valid step" if "valid" in rows else "successful step"
    handles = [Line2D([], [], marker="o", color="tab:blue", label=valid_word)]
    if invalid.any():
        handles.append(Line2D([], [], marker="o", ls="none", mfc="white", mec="tab:blue",
                              label="steps, not valid (a margin < 0)"))
    handles += [Line2D([], [], marker="X", ls="none", ms=8, mec="k",
                       color=failure_style(Failure(c))["color"],
                       label=f"failed: {Failure(c).label}") for c in sorted(present)]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    held = [a for a in (swept_axes(frame) if axes is None else axes) if a != param]
    held = [f"{a} = {rows[a].iloc[0]:.4g}" for a in held if len(rows)]
    fig.suptitle(f"One-at-a-time study of {param}" + (f" ({', '.join(held)})" if held else ""))
    return fig
