"""Every pair of swept axes in one corner figure.

For ``n`` swept axes the figure is an ``n x n`` lower triangle: panel ``(i, j)`` with
``i > j`` is the heatmap of the metric over ``(x = axes[j], y = axes[i])``, every other axis
reduced (:mod:`strider_jax.plots.heatmap`); diagonal panel ``i`` is the 1-D profile of the
metric along ``axes[i]`` with the others reduced, failed values marked at the bottom. All
heatmaps share one colour scale.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from strider_jax.core.failure import Failure
from strider_jax.plots._common import failure_legend, failure_style, label_of, swept_axes
from strider_jax.plots.heatmap import (
    Grid,
    default_log,
    draw_grid,
    empty_patch,
    make_norm,
    reduce_grid,
    reduce_label,
)

__all__ = ["pair_grids", "pairs_figure"]


def pair_grids(frame: pd.DataFrame, axes: Sequence[str], metric: str = "cost",
               reduce: str = "min", max_levels: int = 50,
               bins: int = 20) -> dict[tuple[str, str | None], Grid]:
    """The reductions drawn by :func:`pairs_figure`.

    Returns:
        ``{(x, y): Grid}`` for every pair (``x = axes[j]``, ``y = axes[i]``, ``i > j``) and
        ``{(x, None): Grid}`` for every axis's profile.
    """
    out: dict[tuple[str, str | None], Grid] = {}
    for i, yname in enumerate(axes):
        out[(yname, None)] = reduce_grid(frame, yname, None, metric, reduce, max_levels, bins)
        for xname in axes[:i]:
            out[(xname, yname)] = reduce_grid(frame, xname, yname, metric, reduce,
                                              max_levels, bins)
    return out


def pairs_figure(frame: pd.DataFrame, axes: Sequence[str] | None = None,
                 metric: str = "cost", reduce: str = "min", log: bool | None = None,
                 max_levels: int = 50, bins: int = 20) -> Figure:
    """Corner figure of ``metric`` over every pair of ``axes`` (see the module doc).

    Args:
        frame: results table.
        axes: swept parameters (default: every varying parameter of the table).
        metric: metric shown.
        reduce: reduction of the non-plotted axes (see :func:`~.heatmap.reduce_grid`).
        log: log colour scale (default: for cost columns with positive values).
        max_levels: see :func:`~.heatmap.reduce_grid`.
        bins: see :func:`~.heatmap.reduce_grid`.

    Returns:
        The figure; panel ``(i, j)`` is ``fig.axes[i * n + j]`` (hidden above the
        diagonal), heatmap meshes have ``gid="heatmap-values"`` and profiles
        ``gid="profile-<axis>"``.

    Raises:
        ValueError: fewer than one axis, an unknown axis or metric, a bad reduction.
    """
    axes = list(swept_axes(frame) if axes is None else axes)
    if not axes:
        raise ValueError("pairs: the table has no swept axes (no parameter varies)")
    grids = pair_grids(frame, axes, metric, reduce, max_levels, bins)
    values = np.concatenate([g.value.ravel() for g in grids.values()])
    log = default_log(metric, values) if log is None else log
    norm = make_norm(values, log)
    n = len(axes)
    size = max(2.6 * n, 4.5)
    fig = Figure(figsize=(size + 1.2, size), layout="constrained")
    panels = fig.subplots(n, n, squeeze=False)
    mesh = None
    codes: list[int] = []
    empty = False
    for i, yname in enumerate(axes):
        for j, xname in enumerate(axes):
            ax = panels[i, j]
            if j > i:
                ax.set_axis_off()
                continue
            if i == j:
                grid = grids[(xname, None)]
                _draw_profile(ax, grid, log)
                ax.set_ylabel(label_of(metric), fontsize=8)
            else:
                grid = grids[(xname, yname)]
                mesh = draw_grid(ax, grid, norm)
                empty = empty or bool(np.any(grid.n_total == 0))
                if j == 0:
                    ax.set_ylabel(label_of(yname))
            codes.extend(grid.failure[grid.failed].tolist())
            if i == n - 1:
                ax.set_xlabel(label_of(xname))
            ax.tick_params(labelsize=7)
    if mesh is not None:
        fig.colorbar(mesh, ax=panels[:, -1].tolist(), shrink=0.6,
                     label=label_of(metric) + (" (log scale)" if log else ""))
    others = grids[(axes[0], None)]
    fig.suptitle(f"{metric} over every pair of swept axes ({reduce_label(others, ['the rest'])})")
    handles = failure_legend(codes)
    if empty:
        handles.append(empty_patch())
    if any(g.best is not None for (_, y), g in grids.items() if y is not None):  # a star
        handles.append(Line2D([], [], marker="*", ms=10, color="red", ls="none",
                              label="lowest-cost design"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    return fig


def _draw_profile(ax, grid: Grid, log: bool) -> None:
    """1-D profile of a grid along its x axis, failed cells marked at the bottom."""
    x = grid.x.centers
    (line,) = ax.plot(x, grid.value, "-o", ms=3, color="tab:blue")
    line.set_gid(f"profile-{grid.x.name}")
    if log and np.any(np.isfinite(grid.value)) and np.nanmin(grid.value) > 0:
        ax.set_yscale("log")
    for code in np.unique(grid.failure[grid.failed]):
        f = Failure(int(code))
        sel = grid.failed & (grid.failure == code)
        ax.plot(x[sel], np.zeros(sel.sum()), "X", color=failure_style(f)["color"], mec="k",
                transform=ax.get_xaxis_transform(), clip_on=False, ms=7,
                gid=f"profile-failed-{f.label}")
    if grid.best is not None:
        ax.axvline(grid.best.x, color="red", lw=0.8, ls="--")
    ax.set_xlim(grid.x.edges[0], grid.x.edges[-1])
