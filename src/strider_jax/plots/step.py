"""One simulated step drawn as a stick-figure strobe (paper Fig. 7) and as a GIF.

The chain O (stance pin) -> H (hip) -> P (pelvis end) -> K (knee) -> F (swing foot) is
drawn from a :class:`~strider_jax.tables.kinematics.StepFrames` (host arrays; build one
with :func:`strider_jax.tables.kinematics.step_frames` from a solution simulated with
``Config(save_trajectory=True)``, or :func:`~strider_jax.tables.kinematics.simulate_frames`).
Host-only: nothing here computes with JAX.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.figure import Figure

from strider_jax.core.config import is_integer
from strider_jax.core.failure import Failure

if TYPE_CHECKING:
    from strider_jax.tables.kinematics import StepFrames

__all__ = ["step_figure", "step_animation"]

_LINK_LABELS = (
    "stance lean 180° − q1",
    "pelvis q2",
    "thigh q3",
    "shank q4 (θ_sh)",
)


def _title(frames: StepFrames) -> str:
    head = f"step time {frames.t[-1]:.3f} s, stride {frames.stride:.3f} m"
    if frames.failure is not Failure.OK:
        return f"FAILED ({frames.failure.label}) at t = {frames.t[-1]:.3f} s"
    tail = {True: ", valid step", False: ", not a valid step", None: ""}[frames.valid]
    return f"{head}, max clearance {frames.max_clearance * 100:.1f} cm{tail}"


def step_figure(frames: StepFrames, interval: float = 0.1) -> Figure:
    """Stick-figure strobe of one step beside its link angles and foot height (Fig. 7).

    Left: the chain O-H-P-K-F every ``interval`` seconds and at touchdown, coloured by
    time, with the CG path. Right: link angles from the vertical [deg] and swing-foot
    height ``y_F`` [m] against time [s], strobe instants marked.

    Args:
        frames: the step's samples.
        interval: strobe spacing [s], > 0.

    Returns:
        The figure (Agg; not shown). Artists carry ``gid`` tags for tests:
        ``"strobe-<i>"`` (chain at sample i), ``"angle-<j>"``, ``"foot-height"``.

    Raises:
        ValueError: ``interval <= 0``.
    """
    idx = frames.strobe_indices(interval)
    fig = Figure(figsize=(12, 5.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.25, 1))
    ax = fig.add_subplot(grid[:, 0])
    ax_q = fig.add_subplot(grid[0, 1])
    ax_y = fig.add_subplot(grid[1, 1], sharex=ax_q)
    cmap = matplotlib.colormaps["viridis"]
    t_end = max(float(frames.t[-1]), 1e-9)
    for i in idx:
        p = frames.points[i]
        colour = cmap(frames.t[i] / t_end)
        (line,) = ax.plot(p[:, 0], p[:, 1], "-o", color=colour, lw=2, ms=3.5,
                          label=f"t = {frames.t[i]:.2f} s")
        line.set_gid(f"strobe-{i}")
    ax.plot(frames.com[:, 0], frames.com[:, 1], ":", color="0.4", lw=1, label="robot CG path")
    ax.plot(frames.points[:, 4, 0], frames.points[:, 4, 1], "--", color="tab:red", lw=1,
            label="swing-foot path")
    xmin, xmax = frames.points[..., 0].min(), frames.points[..., 0].max()
    pad = 0.15 * (xmax - xmin + 0.1)
    ax.axhline(0.0, color="k", lw=1)
    ax.fill_between([xmin - pad, xmax + pad], -0.05, 0.0, color="0.85", zorder=0)
    ax.plot([0.0], [0.0], "^", color="k", ms=9, label="stance pin O")
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Stick figure every {interval:g} s")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=4)
    sm = matplotlib.cm.ScalarMappable(norm=matplotlib.colors.Normalize(0.0, t_end), cmap=cmap)
    fig.colorbar(sm, ax=ax, label="time [s]", shrink=0.7)

    angles = frames.link_angles_deg
    for j, label in enumerate(_LINK_LABELS):
        (line,) = ax_q.plot(frames.t, angles[:, j], label=label)
        line.set_gid(f"angle-{j}")
    ax_q.set_ylabel("link angle from vertical [deg]")
    ax_q.set_title("Link angles")
    ax_q.legend(fontsize=7)
    ax_q.grid(alpha=0.3)
    (line,) = ax_y.plot(frames.t, frames.foot_height, color="tab:red", label="foot height y_F")
    line.set_gid("foot-height")
    ax_y.plot(frames.t[idx], frames.foot_height[idx], "o", color="k", ms=3,
              label="strobe instants")
    peak = frames.clearance_peak_time
    ax_y.axvline(peak, color="0.5", ls="--", lw=1, label=f"clearance peak {peak:.3f} s")
    ax_y.axhline(0.0, color="k", lw=0.8)
    dip = frames.initial_penetration
    if dip > 1e-4:  # a visible dip (liftoff contact holds the foot within ~1e-6 m)
        ax_y.annotate(f"dip below ground before arming: {dip * 100:.1f} cm",
                      (frames.t[np.argmin(frames.foot_height)], -dip), fontsize=7,
                      xytext=(8, 4), textcoords="offset points", va="bottom")
    ax_y.set_xlabel("time [s]")
    ax_y.set_ylabel("foot height [m]")
    ax_y.set_title("Swing-foot height")
    ax_y.legend(fontsize=7)
    ax_y.grid(alpha=0.3)
    fig.suptitle(_title(frames))
    return fig


def step_animation(frames: StepFrames, path: str | Path, frame_dt: float = 0.02,
                   fps: int = 25) -> Path:
    """Write a GIF of the stick figure moving through the step.

    Args:
        frames: the step's samples.
        path: output file (``.gif``).
        frame_dt: simulated time between frames [s], > 0.
        fps: frames per second of the GIF, in [1, 100]; ``frame_dt * fps`` is the
            playback speed relative to real time.

    Returns:
        The written path.

    Raises:
        ValueError: bad ``frame_dt``/``fps``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    if not (is_integer(fps) and 1 <= fps <= 100):
        raise ValueError(f"fps = {fps!r} is invalid; allowed: int in [1, 100]")
    idx = frames.strobe_indices(frame_dt)
    path = Path(path)
    fig = Figure(figsize=(5, 6))
    ax = fig.add_subplot()
    pts = frames.points
    xmin, xmax = pts[..., 0].min(), pts[..., 0].max()
    pad = 0.15 * (xmax - xmin + 0.1)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(-0.05, pts[..., 1].max() + 0.1)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="k", lw=1)
    ax.plot([0.0], [0.0], "^", color="k", ms=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    (chain,) = ax.plot([], [], "-o", color="tab:blue", lw=3, ms=5)
    (trail,) = ax.plot([], [], "--", color="tab:red", lw=1)
    (cg,) = ax.plot([], [], "s", color="tab:orange", ms=6)
    title = ax.set_title("t = 0.000 s")
    fig.tight_layout()

    def draw(k: int) -> tuple:
        i = idx[k]
        chain.set_data(pts[i, :, 0], pts[i, :, 1])
        trail.set_data(pts[: i + 1, 4, 0], pts[: i + 1, 4, 1])
        cg.set_data([frames.com[i, 0]], [frames.com[i, 1]])
        title.set_text(f"t = {frames.t[i]:.3f} s")
        return chain, trail, cg, title

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    return path
