"""One simulated step drawn as a stick-figure strobe (paper Fig. 7) and as a GIF.

The chain O (stance pin) -> H (hip) -> P (pelvis end) -> K (knee) -> F (swing foot) is
drawn from :func:`strider_jax.model.joint_positions` at the saved RK4 samples of a
:class:`~strider_jax.Solution` simulated with ``Config(save_trajectory=True)``.

This is the one plotting module that uses JAX (the model's kinematics); it never
enables 64-bit mode and computes in the trajectory's own dtype.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import jax
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from strider_jax.design import Design
from strider_jax.failure import Failure
from strider_jax.model import com_position, joint_positions
from strider_jax.simulate import Solution

__all__ = ["StepFrames", "step_frames", "step_figure", "step_animation", "trajectory_frame"]

_JOINTS = ("O", "H", "P", "K", "F")
_LINK_LABELS = (
    "stance lean 180° − q1",
    "pelvis q2",
    "thigh q3",
    "shank q4 (θ_sh)",
)


@dataclass(frozen=True)
class StepFrames:
    """The valid part of a saved trajectory, in host NumPy arrays.

    Attributes:
        t: sample times up to and including touchdown, (N,) [s].
        q: absolute link angles, (N, 4) [rad].
        points: joints O, H, P, K, F at each sample, (N, 5, 2) [m].
        com: whole-robot centre of gravity at each sample, (N, 2) [m].
        failure: the step's :class:`Failure`.
    """

    t: np.ndarray
    q: np.ndarray
    points: np.ndarray
    com: np.ndarray
    failure: Failure

    @property
    def foot_height(self) -> np.ndarray:
        """Swing-foot height ``y_F``, (N,) [m]."""
        return self.points[:, 4, 1]

    @property
    def link_angles_deg(self) -> np.ndarray:
        """Link angles from the vertical: stance lean ``180 - q1``, then ``q2..q4``, (N, 4)
        [deg]."""
        deg = np.rad2deg(self.q)
        return np.column_stack([180.0 - deg[:, 0], deg[:, 1:]])

    def strobe_indices(self, interval: float) -> np.ndarray:
        """Sample indices nearest to ``0, interval, 2 interval, ...`` plus the last sample."""
        if not interval > 0.0:
            raise ValueError(f"interval = {interval!r} is invalid; allowed range (0, inf) s")
        targets = np.arange(0.0, self.t[-1], interval)
        idx = np.clip(np.searchsorted(self.t, targets - 1e-9), 0, len(self.t) - 1)
        return np.unique(np.append(idx, len(self.t) - 1))


def step_frames(design: Design, solution: Solution) -> StepFrames:
    """Extract the valid samples of one step and the joint positions along them.

    Args:
        design: the single (unbatched) design that was simulated.
        solution: its :class:`~strider_jax.Solution`, simulated with ``save_trajectory``.

    Returns:
        The :class:`StepFrames` of the step.

    Raises:
        ValueError: no saved trajectory, or a batched design/solution.
    """
    traj = solution.trajectory
    if traj is None:
        raise ValueError(
            "solution has no trajectory: simulate with Config(save_trajectory=True) "
            "to draw the step"
        )
    if design.batch_shape or np.ndim(traj.t) != 1:
        shape = design.batch_shape or np.shape(traj.t)[:-1]
        raise ValueError(
            f"step plots take one design; got batch shape {shape} "
            "(index the design and solution first)"
        )
    valid = np.asarray(traj.valid)
    n = max(int(valid.sum()), 1)
    q = np.asarray(traj.q)[:n]
    design = design.astype(q.dtype)
    points = np.asarray(jax.vmap(joint_positions, in_axes=(None, 0))(design, q))
    com = np.asarray(jax.vmap(com_position, in_axes=(None, 0))(design, q))
    return StepFrames(t=np.asarray(traj.t)[:n], q=q, points=points, com=com,
                      failure=Failure(int(solution.result.failure)))


def _title(frames: StepFrames, solution: Solution) -> str:
    r = solution.result
    head = f"step time {frames.t[-1]:.3f} s, stride {float(r.stride):.3f} m"
    if frames.failure is not Failure.OK:
        return f"FAILED ({frames.failure.label}) at t = {frames.t[-1]:.3f} s"
    return f"{head}, max clearance {float(r.max_clearance) * 100:.1f} cm"


def step_figure(design: Design, solution: Solution, interval: float = 0.1) -> Figure:
    """Stick-figure strobe of one step beside its link angles and foot height (Fig. 7).

    Left: the chain O-H-P-K-F every ``interval`` seconds and at touchdown, coloured by
    time, with the CG path. Right: link angles from the vertical [deg] and swing-foot
    height ``y_F`` [m] against time [s], strobe instants marked.

    Args:
        design: the single design simulated.
        solution: its solution with a saved trajectory.
        interval: strobe spacing [s], > 0.

    Returns:
        The figure (Agg; not shown). Artists carry ``gid`` tags for tests:
        ``"strobe-<i>"`` (chain at sample i), ``"angle-<j>"``, ``"foot-height"``.

    Raises:
        ValueError: see :func:`step_frames`, or ``interval <= 0``.
    """
    frames = step_frames(design, solution)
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
    peak = float(solution.result.clearance_peak_time)
    ax_y.axvline(peak, color="0.5", ls="--", lw=1, label=f"clearance peak {peak:.3f} s")
    ax_y.axhline(0.0, color="k", lw=0.8)
    dip = float(solution.result.initial_penetration)
    if dip > 0.0:
        ax_y.annotate(f"dip below ground before arming: {dip * 100:.1f} cm",
                      (frames.t[np.argmin(frames.foot_height)], -dip), fontsize=7,
                      xytext=(8, 4), textcoords="offset points", va="bottom")
    ax_y.set_xlabel("time [s]")
    ax_y.set_ylabel("foot height [m]")
    ax_y.set_title("Swing-foot height")
    ax_y.legend(fontsize=7)
    ax_y.grid(alpha=0.3)
    fig.suptitle(_title(frames, solution))
    return fig


def step_animation(design: Design, solution: Solution, path: str | Path,
                   frame_dt: float = 0.02, fps: int = 25) -> Path:
    """Write a GIF of the stick figure moving through the step.

    Args:
        design: the single design simulated.
        solution: its solution with a saved trajectory.
        path: output file (``.gif``).
        frame_dt: simulated time between frames [s], > 0.
        fps: frames per second of the GIF, in [1, 100]; ``frame_dt * fps`` is the
            playback speed relative to real time.

    Returns:
        The written path.

    Raises:
        ValueError: see :func:`step_frames`, or bad ``frame_dt``/``fps``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    if not (isinstance(fps, int) and 1 <= fps <= 100):
        raise ValueError(f"fps = {fps!r} is invalid; allowed: int in [1, 100]")
    frames = step_frames(design, solution)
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


def trajectory_frame(design: Design, solution: Solution,
                     design_id: Any | None = None) -> pd.DataFrame:
    """Long-format trajectories of a batch, valid samples only (the sweep's layout).

    Args:
        design: batched design, fields (B, ...).
        solution: its solution with a saved trajectory, (B, N) samples.
        design_id: ids (B,), default ``arange(B)``.

    Returns:
        Columns ``design_id, t [s], q1..q4 [rad], qd1..qd4 [rad/s], foot_x, foot_y [m]``,
        with ``foot = sum_i l_i (sin q_i, -cos q_i)``.

    Raises:
        ValueError: no saved trajectory, or an unbatched design.
    """
    traj = solution.trajectory
    if traj is None:
        raise ValueError("solution has no trajectory: simulate with "
                         "Config(save_trajectory=True)")
    if len(design.batch_shape) != 1:
        raise ValueError(f"trajectory_frame takes a batch (B,); got {design.batch_shape}")
    t, q, qd = np.asarray(traj.t), np.asarray(traj.q), np.asarray(traj.qd)
    valid = np.asarray(traj.valid)
    n = q.shape[0]
    ids = np.arange(n) if design_id is None else np.asarray(design_id)
    lengths = np.asarray(design.length, dtype=float)
    foot_x = np.einsum("bi,bni->bn", lengths, np.sin(q))
    foot_y = -np.einsum("bi,bni->bn", lengths, np.cos(q))
    data = {"design_id": np.broadcast_to(ids[:, None], valid.shape)[valid].astype(np.int64),
            "t": t[valid]}
    for i in range(4):
        data[f"q{i + 1}"] = q[..., i][valid]
    for i in range(4):
        data[f"qd{i + 1}"] = qd[..., i][valid]
    data["foot_x"] = foot_x[valid]
    data["foot_y"] = foot_y[valid]
    return pd.DataFrame(data)
