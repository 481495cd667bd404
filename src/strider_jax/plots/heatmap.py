"""Any metric over any two swept axes of a results table, the other axes reduced.

A results table has one row per design (``design_id``, every parameter, every metric,
``failure``). For axes ``x`` and ``y`` the rows are grouped into cells: one cell per swept
value where an axis has at most ``max_levels`` distinct values (a grid axis), otherwise
``bins`` equal-width bins (a sampled axis). Within each cell the other axes are reduced
over the successful designs only:

- ``min`` / ``max`` / ``mean`` / ``median``: of the metric over the cell's ok designs;
- ``best``: the metric of the cell's lowest-cost ok design;
- ``at:NAME=VALUE[,NAME=VALUE...]``: keep only the rows on that slice (VALUE must be one
  of NAME's swept values), then ``min`` over whatever axes remain.

A cell without any ok design is *failed*; it shows its most frequent failure code (grey
shade and hatch, with a legend) instead of a value. A cell holding no design at all (left
out of the sweep, e.g. as invalid) is white with a light cross-hatch. Where the table says
which steps are *valid* (a ``valid`` column, or every ``margin_*`` column), the cells
holding at least one valid design are outlined (the valid region), and the colour is
reduced over the **valid** designs only (``colour="valid"``, the default; ``"ok"``: over
every ok design as before): a cell whose steps are all invalid is light grey with dots
("steps, none valid"), so every coloured cell is a valid design. The best design
(lowest cost among the valid designs of the selection, else among the ok ones) is marked
with a star. A Sobol- or randomly-sampled sweep works the same: its axes are binned.
For the robustness columns of :mod:`strider_jax.analysis.robustness` use ``reduce="max"`` for
``p_valid`` (the most robust design of a cell) and ``"min"`` for ``robust_cost``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from strider_jax.core.failure import Failure
from strider_jax.core.settings import parse_number, split_assignment
from strider_jax.plots._common import (
    check_column,
    failure_codes,
    failure_legend,
    failure_style,
    label_of,
    ok_mask,
    swept_axes,
    valid_mask,
)

__all__ = [
    "REDUCERS",
    "AxisBins",
    "Best",
    "Grid",
    "axis_bins",
    "select",
    "reduce_grid",
    "valid_outline",
    "default_log",
    "draw_grid",
    "heatmap_figure",
]

EMPTY_STYLE = {"facecolor": "white", "edgecolor": "0.75", "hatch": "xxxx", "linewidth": 0.0}
"""Style of cells that hold no design (e.g. left out of the sweep as invalid)."""

INVALID_STYLE = {"facecolor": "0.9", "edgecolor": "0.6", "hatch": "..", "linewidth": 0.0}
"""Style of cells whose designs step but none validly (colour="valid")."""

REDUCERS: tuple[str, ...] = ("min", "max", "mean", "median", "best")
"""Reductions over the non-plotted axes (besides ``at:NAME=VALUE``)."""


@dataclass(frozen=True)
class AxisBins:
    """How one axis is divided into cells.

    Attributes:
        name: parameter name.
        centers: cell centres, (n,) [unit of the parameter].
        edges: cell edges, (n + 1,).
        levels: True if each cell is one swept value (grid axis), False for bins.
    """

    name: str
    centers: np.ndarray
    edges: np.ndarray
    levels: bool

    def index(self, values: np.ndarray) -> np.ndarray:
        """Cell index of each value, (B,) int."""
        values = np.asarray(values, dtype=float)
        if self.levels:
            return np.clip(np.searchsorted(self.centers, values), 0, len(self.centers) - 1)
        idx = np.searchsorted(self.edges, values, side="right") - 1
        return np.clip(idx, 0, len(self.centers) - 1)


def _edges_from_centers(c: np.ndarray) -> np.ndarray:
    if len(c) == 1:
        half = 0.05 * abs(c[0]) if c[0] != 0 else 0.5
        return np.array([c[0] - half, c[0] + half])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def axis_bins(values: np.ndarray, name: str, max_levels: int = 50, bins: int = 20) -> AxisBins:
    """Cells of one axis: its distinct values if at most ``max_levels``, else ``bins`` bins."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        raise ValueError(f"axis {name!r} has no finite values")
    unique = np.unique(values)
    if len(unique) <= max_levels:
        return AxisBins(name, unique, _edges_from_centers(unique), True)
    edges = np.linspace(unique[0], unique[-1], bins + 1)
    return AxisBins(name, 0.5 * (edges[1:] + edges[:-1]), edges, False)


def _parse_slices(reduce: str, frame: pd.DataFrame,
                  plotted: Sequence[str]) -> dict[str, float]:
    body = reduce[len("at:"):]
    slices: dict[str, float] = {}
    for item in body.split(","):
        name, text = split_assignment(item, f"reduce {reduce!r}:",
                                      "at:NAME=VALUE[,NAME=VALUE...]")
        check_column(frame, name, "slice parameter")
        if name in plotted:
            raise ValueError(f"reduce {reduce!r}: {name} is a plotted axis and cannot be sliced")
        slices[name] = parse_number(text, f"reduce {reduce!r}: {name}")
    return slices


def select(frame: pd.DataFrame, reduce: str, plotted: Sequence[str]) -> tuple[pd.DataFrame, str]:
    """Apply an ``at:`` slice (if any) and return the rows and the in-cell reducer.

    Raises:
        ValueError: an unknown reducer, a malformed slice, or a slice value that is not
            one of the parameter's swept values (the message lists them).
    """
    if not reduce.startswith("at:"):
        if reduce not in REDUCERS:
            raise ValueError(f"reduce = {reduce!r} is invalid; allowed: "
                             f"{'|'.join(REDUCERS)}|at:NAME=VALUE")
        return frame, reduce
    rows = frame
    for name, value in _parse_slices(reduce, frame, plotted).items():
        levels = np.unique(rows[name].to_numpy(dtype=float))
        nearest = levels[np.argmin(np.abs(levels - value))]
        if not np.isclose(nearest, value, rtol=1e-6, atol=1e-12):
            shown = ", ".join(f"{v:g}" for v in levels[:20]) + (" ..." if len(levels) > 20 else "")
            raise ValueError(f"{name} = {value:g} is not a swept value; swept values: {shown}")
        rows = rows[rows[name].to_numpy(dtype=float) == nearest]
    return rows, "min"


@dataclass(frozen=True)
class Best:
    """The lowest-cost successful design of a selection.

    Attributes:
        design_id: its id.
        x: its x-axis value.
        y: its y-axis value (None for a 1-D reduction).
        value: its metric value.
        cost: its cost [-].
        valid: whether its step is valid (None: the table cannot say).
    """

    design_id: int
    x: float
    y: float | None
    value: float
    cost: float
    valid: bool | None = None


@dataclass(frozen=True)
class Grid:
    """A metric reduced onto the cells of one or two axes.

    Attributes:
        metric: the metric name.
        reduce: the reduction as requested.
        x: cells of the horizontal axis.
        y: cells of the vertical axis, or None for a 1-D reduction.
        value: reduced metric over the ok designs of each cell, (ny, nx) or (nx,);
            NaN where the cell has no ok design.
        failure: most frequent failure code of each cell without ok designs, 0 elsewhere
            and where the cell is empty, same shape, int.
        n_ok: ok designs per cell, same shape, int.
        n_total: designs per cell, same shape, int.
        best: the lowest-cost valid design of the selection (else the lowest-cost ok
            one), or None if none succeeded.
        n_valid: valid designs per cell, same shape, int, or None where the table does
            not say which steps are valid.
        off_axis: selected designs left out because a plotted axis' value is not finite
            (a torque limit that is off, ``inf``): no cell holds them.
    """

    metric: str
    reduce: str
    x: AxisBins
    y: AxisBins | None
    value: np.ndarray
    failure: np.ndarray
    n_ok: np.ndarray
    n_total: np.ndarray
    best: Best | None
    n_valid: np.ndarray | None = None
    off_axis: int = 0

    @property
    def failed(self) -> np.ndarray:
        """Cells holding designs, none of them ok, same shape as ``value``, bool."""
        return (self.n_total > 0) & (self.n_ok == 0)


def reduce_grid(frame: pd.DataFrame, x: str, y: str | None, metric: str = "cost",
                reduce: str = "min", max_levels: int = 50, bins: int = 20,
                colour: str = "valid") -> Grid:
    """Reduce ``metric`` onto the cells of axes ``x`` (and ``y``); see the module doc.

    Args:
        frame: results table (one row per design).
        x: horizontal-axis parameter.
        y: vertical-axis parameter, or None for a profile along ``x``.
        metric: metric (or any numeric column) to show.
        reduce: one of :data:`REDUCERS` or ``at:NAME=VALUE[,...]``.
        max_levels: an axis with at most this many distinct values is a grid axis.
        bins: number of bins of a sampled axis.
        colour: ``"valid"``: reduce over the valid designs where the table says which;
            ``"ok"``: over every ok design.

    Returns:
        The :class:`Grid`.

    Raises:
        ValueError: an unknown column, ``x == y``, an axis with a single value, a bad
            reduction, or no rows selected.
    """
    for name, what in ((x, "x axis"), (metric, "metric")) + (((y, "y axis"),) if y else ()):
        check_column(frame, name, what)
    if y == x:
        raise ValueError(f"x and y are both {x!r}; pick two different axes")
    plotted = [x] if y is None else [x, y]
    for name in plotted:
        levels = frame[name].nunique(dropna=True)
        if levels < 2:
            raise ValueError(f"axis {name!r} is not swept: every design has {name} = "
                             f"{frame[name].iloc[0]:g}")
    rows, how = select(frame, reduce, plotted)
    if len(rows) == 0:
        raise ValueError(f"reduce {reduce!r} selects no designs")
    placed = np.all([np.isfinite(rows[name].to_numpy(dtype=float)) for name in plotted], axis=0)
    off_axis = int(np.sum(~placed))
    if off_axis == len(rows):
        raise ValueError(f"every selected design has a non-finite {' or '.join(plotted)} "
                         "(inf: a limit that is off), which no cell can hold")
    rows = rows[placed]
    xb = axis_bins(frame[x].to_numpy(), x, max_levels, bins)
    yb = axis_bins(frame[y].to_numpy(), y, max_levels, bins) if y else None
    shape = (len(xb.centers),) if yb is None else (len(yb.centers), len(xb.centers))
    ix = xb.index(rows[x].to_numpy())
    flat = ix if yb is None else yb.index(rows[y].to_numpy()) * shape[1] + ix
    if colour not in ("valid", "ok"):
        raise ValueError(f"colour = {colour!r} is invalid; allowed: valid | ok")
    ok = ok_mask(rows)
    valid = valid_mask(rows)
    shown = ok if colour == "ok" or valid is None else (ok & valid)
    codes = failure_codes(rows)
    vals = rows[metric].to_numpy(dtype=float)
    cost = rows["cost"].to_numpy(dtype=float) if "cost" in rows else vals
    size = int(np.prod(shape))
    n_total = np.bincount(flat, minlength=size)
    n_ok = np.bincount(flat[ok], minlength=size)
    value = np.full(size, np.nan)
    cells = pd.DataFrame({"cell": flat[shown], "v": vals[shown], "c": cost[shown]})
    if len(cells):
        if how == "best":
            pick = cells.loc[cells.groupby("cell")["c"].idxmin()]
            value[pick["cell"].to_numpy()] = pick["v"].to_numpy()
        else:
            red = cells.groupby("cell")["v"].agg(how)
            value[red.index.to_numpy()] = red.to_numpy()
    failure = np.zeros(size, dtype=np.int64)
    bad = pd.DataFrame({"cell": flat[~ok], "code": codes[~ok]})
    if len(bad):
        counts = bad.groupby(["cell", "code"]).size().reset_index(name="n")
        counts = counts.sort_values(["cell", "n", "code"], ascending=[True, False, True])
        mode = counts.drop_duplicates("cell")
        failure[mode["cell"].to_numpy()] = mode["code"].to_numpy()
    failure[n_ok > 0] = int(Failure.OK)
    n_valid = None
    if valid is not None:
        valid = valid & ok
        n_valid = np.bincount(flat[valid], minlength=size).reshape(shape)
    best = None
    pool = valid if valid is not None and valid.any() else ok
    if pool.any():
        i = int(np.flatnonzero(pool)[np.argmin(cost[pool])])
        best = Best(design_id=int(rows["design_id"].iloc[i]) if "design_id" in rows else i,
                    x=float(rows[x].iloc[i]), y=float(rows[y].iloc[i]) if y else None,
                    value=float(vals[i]), cost=float(cost[i]),
                    valid=None if valid is None else bool(valid[i]))
    return Grid(metric=metric, reduce=reduce, x=xb, y=yb, value=value.reshape(shape),
                failure=failure.reshape(shape), n_ok=n_ok.reshape(shape),
                n_total=n_total.reshape(shape), best=best, n_valid=n_valid,
                off_axis=off_axis)


def valid_outline(grid: Grid) -> np.ndarray:
    """Segments ``((x0, y0), (x1, y1))`` of the boundary of the cells holding a valid
    design, (K, 2, 2); empty without valid cells or validity information."""
    if grid.y is None or grid.n_valid is None:
        return np.zeros((0, 2, 2))
    inside = np.pad(grid.n_valid > 0, 1)
    xe, ye = grid.x.edges, grid.y.edges
    segments = []
    for j, i in zip(*np.nonzero(inside[1:-1, 1:-1]), strict=True):
        x0, x1, y0, y1 = xe[i], xe[i + 1], ye[j], ye[j + 1]
        if not inside[j, i + 1]:
            segments.append(((x0, y0), (x1, y0)))
        if not inside[j + 2, i + 1]:
            segments.append(((x0, y1), (x1, y1)))
        if not inside[j + 1, i]:
            segments.append(((x0, y0), (x0, y1)))
        if not inside[j + 1, i + 2]:
            segments.append(((x1, y0), (x1, y1)))
    return np.asarray(segments, dtype=float).reshape(-1, 2, 2)


def empty_patch() -> Patch:
    """Legend entry of cells without designs."""
    return Patch(label="no designs in cell", **EMPTY_STYLE)


def default_log(metric: str, values: np.ndarray) -> bool:
    """Log colour scale for cost columns whose shown values are all positive."""
    finite = values[np.isfinite(values)]
    return metric.startswith("cost") and finite.size > 0 and bool(np.all(finite > 0))


def make_norm(values: np.ndarray, log: bool) -> Normalize:
    """A colour norm spanning the finite values (log or linear)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return Normalize(0.0, 1.0)
    lo, hi = float(finite.min()), float(finite.max())
    if log:
        lo = float(finite[finite > 0].min())
        return LogNorm(lo, hi if hi > lo else lo * 10.0)
    return Normalize(lo, hi if hi > lo else lo + 1.0)


def reduce_label(grid: Grid, others: Sequence[str]) -> str:
    """Short description of the reduction, e.g. ``min over k, c4``."""
    if grid.reduce.startswith("at:"):
        sliced = {item.partition("=")[0].strip() for item in grid.reduce[3:].split(",")}
        others = [o for o in others if o not in sliced]
        rest = f", min over {', '.join(others)}" if others else ""
        return f"at {grid.reduce[3:]}{rest}"
    if not others:
        return "per cell"
    return f"{grid.reduce} over {', '.join(others)}"


def draw_grid(ax: Axes, grid: Grid, norm: Normalize, cmap: str = "viridis",
              mark_best: bool = True):
    """Draw a 2-D grid on ``ax``: values, hatched failed cells, the valid region's outline
    (``gid="valid-outline"``), best design.

    Returns:
        The value mesh (``gid="heatmap-values"``), for a colour bar.
    """
    if grid.y is None:
        raise ValueError("draw_grid needs a two-axis grid")
    masked = np.ma.masked_invalid(grid.value)
    mesh = ax.pcolormesh(grid.x.edges, grid.y.edges, masked, cmap=cmap, norm=norm,
                         shading="flat")
    mesh.set_gid("heatmap-values")
    for code in np.unique(grid.failure[grid.failed]):
        style = failure_style(Failure(int(code)))
        iy, ix = np.nonzero(grid.failed & (grid.failure == code))
        xe, ye = grid.x.edges, grid.y.edges
        rects = [Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j])
                 for j, i in zip(iy, ix, strict=True)]
        coll = PatchCollection(rects, facecolor=style["color"], edgecolor="0.25",
                               hatch=style["hatch"], linewidth=0.0)
        coll.set_gid(f"failed-{Failure(int(code)).label}")
        ax.add_collection(coll)
    iy, ix = np.nonzero(grid.n_total == 0)
    if len(ix):
        xe, ye = grid.x.edges, grid.y.edges
        rects = [Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j])
                 for j, i in zip(iy, ix, strict=True)]
        ax.add_collection(PatchCollection(rects, gid="empty-cells", **EMPTY_STYLE))
    if grid.n_valid is not None:
        iy, ix = np.nonzero((grid.n_ok > 0) & (grid.n_valid == 0) & np.isnan(grid.value))
        if len(ix):
            xe, ye = grid.x.edges, grid.y.edges
            rects = [Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j])
                     for j, i in zip(iy, ix, strict=True)]
            ax.add_collection(PatchCollection(rects, gid="invalid-steps", **INVALID_STYLE))
    outline = valid_outline(grid)
    if len(outline):
        ax.add_collection(LineCollection(outline, colors="red", linewidths=2.0,
                                         gid="valid-outline", zorder=3))
    if mark_best and grid.best is not None:
        ax.plot([grid.best.x], [grid.best.y], marker="*", ms=14, color="red", mec="white",
                mew=1.0, ls="none", gid="best-design")
    ax.set_xlim(grid.x.edges[0], grid.x.edges[-1])
    ax.set_ylim(grid.y.edges[0], grid.y.edges[-1])
    return mesh


def heatmap_figure(frame: pd.DataFrame, x: str, y: str, metric: str = "cost",
                   reduce: str = "min", log: bool | None = None,
                   others: Sequence[str] | None = None, max_levels: int = 50,
                   bins: int = 20, colour: str = "valid") -> Figure:
    """A metric over two axes, the others reduced; see the module doc.

    Args:
        frame: results table.
        x: horizontal-axis parameter.
        y: vertical-axis parameter.
        metric: the metric shown in colour.
        reduce: one of :data:`REDUCERS` or ``at:NAME=VALUE[,...]``.
        log: log colour scale; default: for cost columns with positive values.
        others: names of the reduced axes, for the title (default: every other
            varying parameter).
        max_levels: see :func:`reduce_grid`.
        bins: see :func:`reduce_grid`.
        colour: see :func:`reduce_grid`.

    Returns:
        The figure; the value mesh has ``gid="heatmap-values"``, failed cells are
        ``PatchCollection`` s with ``gid="failed-<label>"``, the valid region's outline a
        ``LineCollection`` with ``gid="valid-outline"``, the star ``gid="best-design"``.
    """
    grid = reduce_grid(frame, x, y, metric, reduce, max_levels, bins, colour)
    others = [o for o in (swept_axes(frame) if others is None else others) if o not in (x, y)]
    log = default_log(metric, grid.value) if log is None else log
    norm = make_norm(grid.value, log)
    fig = Figure(figsize=(7.5, 5.5), layout="constrained")
    ax = fig.add_subplot()
    mesh = draw_grid(ax, grid, norm)
    fig.colorbar(mesh, ax=ax, label=label_of(metric) + (" (log scale)" if log else ""))
    ax.set_xlabel(label_of(x) + ("" if grid.x.levels else " (binned)"))
    ax.set_ylabel(label_of(y) + ("" if grid.y.levels else " (binned)"))
    ax.set_title(f"{metric}, {reduce_label(grid, others)}")
    handles = failure_legend(grid.failure[grid.failed])
    if np.any(grid.n_total == 0):
        handles.append(empty_patch())
    if grid.n_valid is not None and np.any((grid.n_ok > 0) & (grid.n_valid == 0)
                                           & np.isnan(grid.value)):
        handles.append(Patch(label="steps, none valid", **INVALID_STYLE))
    if len(valid_outline(grid)):
        handles.append(Line2D([], [], color="red", lw=2.0,
                              label="valid region (cells with a valid step)"))
    elif grid.n_valid is not None:
        handles.append(Line2D([], [], color="none", label="no valid step in the selection"))
    if grid.best is not None:
        b = grid.best
        kind = {True: "best valid", False: "best (not valid)", None: "best"}[b.valid]
        handles.append(Line2D([], [], marker="*", ms=12, color="red", ls="none",
                              label=f"{kind}: {x}={b.x:.4g}, {y}={b.y:.4g}, cost={b.cost:.4g}"))
    if grid.off_axis:
        handles.append(Line2D([], [], color="none", label=f"{grid.off_axis} designs at inf "
                              "(a limit off): not shown"))
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12),
                  ncol=2, fontsize=8, frameon=False)
    return fig
