"""The convergence figure of a refinement, from its convergence table (no JAX)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["convergence_figure"]


def convergence_figure(frame: Any, best: int | None = None, title: str = "refinement") -> Any:
    """Best objective and projected-gradient norm against step, one line per start.

    Args:
        frame: :func:`strider_jax.refine.convergence_frame` output.
        best: start to highlight.
        title: figure title.

    Returns:
        A matplotlib Figure (Agg; nothing is shown).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    ax_f, ax_g = fig.subplots(1, 2)
    for sid, rows in frame.groupby("start_id", sort=True):
        hl = best is not None and sid == best
        kw = {"color": "C3", "lw": 1.8, "zorder": 3} if hl else {"color": "0.55", "lw": 0.7}
        finite = np.isfinite(rows["best_value"].to_numpy())
        ax_f.plot(rows["step"][finite], rows["best_value"][finite], **kw)
        ax_g.plot(rows["step"], np.maximum(rows["pg_norm"], 1e-16), **kw)
    ax_f.set(xlabel="step", ylabel="best objective F", yscale="log", title=title)
    ax_g.set(xlabel="step", ylabel="projected-gradient norm", yscale="log",
             title="convergence (normalised box)")
    return fig
